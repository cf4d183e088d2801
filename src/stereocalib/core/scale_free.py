"""The scale-free quantities the networks regress, for numpy arrays and torch tensors alike (docs/design.md 2.2).

One implementation for both: a numpy array (or a number) is computed with numpy, a torch tensor with torch (so
training keeps its gradients), and this module imports no torch itself. For an image of W x H px: fx, fy and the
disparity map through log(value / side), u0 and v0 through (value + 0.5) / side, the rest (m, rad) unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: Outputs mapped through log(value / image side): name -> image axis (0 = width, 1 = height).
LOG_RATIO = {"fx": 0, "fy": 1, "disparity": 0}
#: Outputs mapped through (value + 0.5) / image side.
CENTRE_RATIO = {"u0": 0, "v0": 1}
#: Bound on log(value / side) when decoding (exp(30) ~ 1e13: finite in float32, never zero).
LOG_LIMIT = 30.0


def _namespace(x: Any):
    """torch for a torch tensor, else numpy."""
    if type(x).__module__.startswith("torch"):
        import torch

        return torch
    return np


def to_scale_free(name: str, value, size):
    """Real units -> the network quantity; ``size`` (..., 2) = (W, H) in px. A value <= 0 of a log ratio is NaN."""
    xp = _namespace(value)
    value, size = (value, size) if xp is not np else (np.asarray(value, float), np.asarray(size, float))
    if name in LOG_RATIO:
        ratio = value / size[..., LOG_RATIO[name]]
        return xp.where(ratio > 0, xp.log(xp.clip(ratio, 1e-30, None)), float("nan"))
    if name in CENTRE_RATIO:
        return (value + 0.5) / size[..., CENTRE_RATIO[name]]
    return value


def from_scale_free(name: str, value, size):
    """Inverse of :func:`to_scale_free` (differentiable for tensors); log ratios clamped to +-:data:`LOG_LIMIT`, so a
    wild prediction decodes to a finite, non-zero focal length or disparity."""
    xp = _namespace(value)
    value, size = (value, size) if xp is not np else (np.asarray(value, float), np.asarray(size, float))
    if name in LOG_RATIO:
        return xp.exp(xp.clip(value, -LOG_LIMIT, LOG_LIMIT)) * size[..., LOG_RATIO[name]]
    if name in CENTRE_RATIO:
        return value * size[..., CENTRE_RATIO[name]] - 0.5
    return value


def decode(names: Sequence[str], z, mean, std, size):
    """Standardised network outputs ``z`` (B, n), columns ``names`` -> real units (B, n) (px, m, rad) for images of
    ``size`` (B, 2) = (W, H) px: q = z * std + mean, then :func:`from_scale_free` per column."""
    xp = _namespace(z)
    q = z * std + mean
    return xp.stack([from_scale_free(n, q[:, i], size) for i, n in enumerate(names)], -1)
