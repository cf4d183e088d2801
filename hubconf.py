"""torch.hub entry points: ``torch.hub.load("<this checkout>", "calibrator", source="local")`` (offline).

Returns :class:`stereocalib.Calibrator` with the shipped model (or ``path=`` a checkpoint / shipped folder).
"""

import sys
from pathlib import Path

dependencies = ["torch", "numpy", "PIL", "cv2", "safetensors"]

_SRC = Path(__file__).resolve().parent / "src"
if _SRC.is_dir() and str(_SRC) not in sys.path:  # a plain checkout: the package is not installed
    sys.path.insert(0, str(_SRC))


def calibrator(path=None, tta: bool = True, device: str = "cpu"):
    """The stereocalib estimator: ``.predict(left, right, refine=True, known={...})`` -> a Calibration."""
    from stereocalib.inference.calibrator import Calibrator

    return Calibrator.load(path, tta=tta, device=device)
