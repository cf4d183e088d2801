"""What the network regresses: scale-free, standardised versions of the calibration outputs.

Each output is first mapped to a quantity that does not change when the image is resized, then standardised
with the training set's mean and standard deviation (stored in the checkpoint, so predictions decode back to
real units at the caller's resolution). For an image of W x H pixels:

======================  ===============================  =====================================================
output                  network quantity                 why
======================  ===============================  =====================================================
fx                      log(fx / W)                      resize-invariant; log makes HFoV errors symmetric
fy                      log(fy / H)                      same, vertical
u0                      (u0 + 0.5) / W                   resize-invariant with pixel centres at integers
v0                      (v0 + 0.5) / H                   same, vertical
disparity               log(d / W)                       resize-invariant, always > 0 when decoded, so the
                                                         depth fx b / d of the CPL layers stays finite
baseline, tx, ty, tz,   unchanged (m, rad)               metric and angular quantities do not scale
pitch, yaw, roll,
X, Y, Z
======================  ===============================  =====================================================

A NaN label (unknown, or a disparity <= 0) stays NaN after encoding; the losses mask it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from stereocalib.core.params import OUTPUTS
from stereocalib.core.scale_free import CENTRE_RATIO, LOG_RATIO, decode, from_scale_free, to_scale_free

__all__ = ["TargetCodec", "from_scale_free", "to_scale_free"]

#: A label whose training-set standard deviation is below this is constant (e.g. yaw = roll = 0 in the cvgl
#: preset): it is standardised with std 1 instead, so a tiny prediction error is not blown up into a huge loss.
MIN_STD = 1e-6


class TargetCodec(nn.Module):
    """Encode real-unit labels to standardised network targets and decode network outputs back.

    ``names`` are the predicted outputs (a subset of :data:`OUTPUTS`, in OUTPUTS order). Labels come as
    full OUTPUTS-ordered vectors (the sample's ``target``); network vectors have one entry per name.
    ``mean`` and ``std`` are buffers, so they travel inside every checkpoint.
    """

    def __init__(self, names: Sequence[str], mean: Tensor | None = None, std: Tensor | None = None) -> None:
        super().__init__()
        unknown = [n for n in names if n not in OUTPUTS]
        if unknown:
            raise ValueError(f"unknown outputs {unknown}; choose from {OUTPUTS}")
        self.names: tuple[str, ...] = tuple(n for n in OUTPUTS if n in names)
        self.columns = [OUTPUTS.index(n) for n in self.names]
        n = len(self.names)
        self.register_buffer("mean", torch.zeros(n) if mean is None else torch.as_tensor(mean).float())
        self.register_buffer("std", torch.ones(n) if std is None else torch.as_tensor(std).float())

    def index(self, name: str) -> int:
        return self.names.index(name)

    def scale_free(self, target: Tensor, size: Tensor) -> Tensor:
        """(B, len(OUTPUTS)) real labels, (B, 2) sizes -> (B, n) scale-free quantities (not standardised)."""
        size = size.to(target.dtype)
        return torch.stack([to_scale_free(n, target[:, c], size) for n, c in zip(self.names, self.columns)], -1)

    @torch.no_grad()
    def fit(self, targets: Tensor, sizes: Tensor) -> TargetCodec:
        """Set mean/std from training labels (N, len(OUTPUTS)) and image sizes (N, 2), ignoring NaN."""
        q = self.scale_free(targets.double(), sizes.double())
        finite = torch.isfinite(q)
        count = finite.sum(0).clamp(min=1)
        mean = torch.where(finite, q, 0.0).sum(0) / count
        var = torch.where(finite, (q - mean) ** 2, 0.0).sum(0) / count
        self.mean.copy_(mean.float())
        std = var.sqrt()
        self.std.copy_(torch.where(std < MIN_STD, torch.ones_like(std), std).float())
        return self

    @torch.no_grad()
    def arithmetic_mean_z(self, targets: Tensor, sizes: Tensor) -> Tensor:
        """Standardised outputs (n,) that decode to the arithmetic mean of the labels (N, len(OUTPUTS)), taken
        per image side for the size-dependent outputs (mean of fx / W, not of log(fx / W)); NaN ignored."""
        targets, sizes = targets.double(), sizes.double()
        q = []
        for n, c in zip(self.names, self.columns):
            value = targets[:, c]
            if n in LOG_RATIO:
                value = value / sizes[:, LOG_RATIO[n]]
            elif n in CENTRE_RATIO:
                value = (value + 0.5) / sizes[:, CENTRE_RATIO[n]]
            mean = value[torch.isfinite(value)].mean() if torch.isfinite(value).any() else torch.tensor(0.0)
            q.append(torch.log(mean.clamp(min=1e-30)) if n in LOG_RATIO else mean)
        return ((torch.stack(q) - self.mean.double()) / self.std.double()).float()

    def encode(self, target: Tensor, size: Tensor) -> Tensor:
        """Real labels (B, len(OUTPUTS)) -> standardised targets (B, n); NaN stays NaN."""
        return (self.scale_free(target, size) - self.mean.to(target.dtype)) / self.std.to(target.dtype)

    def decode(self, z: Tensor, size: Tensor) -> Tensor:
        """Standardised network outputs (B, n) -> real units (B, n) (px, m, rad) at image size (B, 2)."""
        return decode(self.names, z, self.mean.to(z.dtype), self.std.to(z.dtype), size.to(z.dtype))

    def extra_repr(self) -> str:
        return f"names={self.names}"
