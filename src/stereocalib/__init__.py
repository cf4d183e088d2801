"""stereocalib: targetless stereo rig calibration (Camera Projection Loss networks plus stereo geometry)."""

from stereocalib.errors import StereocalibError
from stereocalib.rig import StereoRig

__version__ = "0.1.0"
__all__ = ["StereoRig", "StereocalibError", "Calibrator", "__version__"]


def __getattr__(name: str):
    # Calibrator pulls in torch models; load it lazily so `import stereocalib` stays light.
    if name == "Calibrator":
        from stereocalib.calibrator import Calibrator

        return Calibrator
    raise AttributeError(f"module 'stereocalib' has no attribute {name!r}")
