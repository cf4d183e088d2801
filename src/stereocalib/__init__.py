"""stereocalib: targetless stereo rig calibration (Camera Projection Loss networks plus stereo geometry).

The public names load lazily, so ``import stereocalib`` (and ``stereocalib --help``) stays instant.
"""

from stereocalib._version import __version__
from stereocalib.errors import StereocalibError

__all__ = ["Calibration", "Calibrator", "StereoRig", "StereocalibError", "__version__"]

_LAZY = {
    "StereoRig": "stereocalib.core.camera",
    "Calibration": "stereocalib.inference.calibration",
    "Calibrator": "stereocalib.inference.calibrator",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'stereocalib' has no attribute {name!r}")
