"""Calibration networks (MN, SN), their backbones and target parameterisation.

The names below load on first use (PEP 562), so ``stereocalib.models.config`` imports without PyTorch.
"""

from importlib import import_module

#: Public name -> the module that defines it.
_WHERE = {
    "ARCHS": "networks",
    "CalibrationNet": "networks",
    "BACKBONES": "backbones",
    "build_backbone": "backbones",
    "TargetCodec": "targets",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_WHERE[name]}"), name)
