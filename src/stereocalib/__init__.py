"""stereocalib: targetless stereo rig calibration (Camera Projection Loss networks plus stereo geometry)."""

from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError

__version__ = "0.1.0"
__all__ = ["StereoRig", "StereocalibError", "Calibrator", "__version__"]


def __getattr__(name: str):
    # Calibrator pulls in torch models; load it lazily so `import stereocalib` stays light.
    if name == "Calibrator":
        from stereocalib.inference.calibrator import Calibrator

        return Calibrator
    raise AttributeError(f"module 'stereocalib' has no attribute {name!r}")
