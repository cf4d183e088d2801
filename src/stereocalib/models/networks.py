"""The paper's calibration networks: MN (multi-net) and SN (single-net) with one Dense 120-84-1 head per output.

- MN: one backbone per image (unshared; ``shared=True`` gives a Siamese variant), features concatenated.
- SN: the two images stacked as 6 channels into one backbone.
- single: the left image only (the paper's Deep-Calib comparison: a SingleNet).
- average: no image input; always predicts the training-set mean of every output (the Average-FoV comparison).
Hard parameter sharing: the backbone features feed one small regressor head per output. The network outputs
standardised targets (:mod:`stereocalib.models.targets`); :meth:`CalibrationNet.predict` decodes them to real
units at any image size, and :meth:`CalibrationNet.loss` applies the model's own loss
(:mod:`stereocalib.models.losses`).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from stereocalib.core.params import OUTPUTS, POINT
from stereocalib.models.backbones import build_backbone, fold_batchnorm
from stereocalib.models.config import ARCHS, HEADS
from stereocalib.models.losses import CalibrationLoss
from stereocalib.models.targets import TargetCodec

__all__ = ["ARCHS", "HEADS", "CalibrationNet", "inference_copy"]
#: Smallest per-axis normaliser of the CPL's 3D errors, metres.
MIN_POINT_SCALE = 0.1


class Head(nn.Module):
    """One output's regressor: Dense 120-84-1 with ReLU (the paper's)."""

    def __init__(self, features: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(features, 120), nn.ReLU(), nn.Linear(120, 84), nn.ReLU(), nn.Linear(84, 1))

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(x).squeeze(-1)


class StackedHeads(nn.Module):
    """The per-output :class:`Head` s evaluated together, for inference: one matrix product for all first layers
    and batched products for the others (3 operations instead of 3 per output; same outputs to float rounding).
    A copy of the heads' weights at construction: features (B, F) -> outputs (B, n)."""

    def __init__(self, heads: Sequence[Head]) -> None:
        super().__init__()
        first, second, third = ([h.mlp[i] for h in heads] for i in (0, 2, 4))
        with torch.no_grad():
            self.register_buffer("w1", torch.cat([d.weight for d in first]))  # (n * 120, F)
            self.register_buffer("b1", torch.cat([d.bias for d in first]))
            for k, dense in ((2, second), (3, third)):
                self.register_buffer(f"w{k}", torch.stack([d.weight.T for d in dense]))  # (n, in, out)
                self.register_buffer(f"b{k}", torch.stack([d.bias for d in dense])[:, None])  # (n, 1, out)

    def forward(self, x: Tensor) -> Tensor:
        n = self.w2.shape[0]
        h = torch.relu(nn.functional.linear(x, self.w1, self.b1)).view(x.shape[0], n, -1).transpose(0, 1)
        h = torch.relu(torch.baddbmm(self.b2, h, self.w2))
        return torch.baddbmm(self.b3, h, self.w3).squeeze(-1).T


class CalibrationNet(nn.Module):
    """MN or SN calibration network with its target codec and loss.

    arch: one of :data:`ARCHS`; backbone: a name of :data:`stereocalib.models.backbones.BACKBONES`; shared: MN
    with one backbone for both images; outputs: predicted names (subset of OUTPUTS); loss: ``baseline`` |
    ``cpl-u`` | ``cpl-a``; min_disparity: px guard of the CPL layers; head: one of :data:`HEADS`; probes: outputs
    whose heads see the features through a stop-gradient, so their loss terms train the head but not the backbone.
    For ``average`` the buffer ``constant`` holds the standardised training mean (set by :meth:`fit_average`).
    """

    def __init__(
        self,
        arch: str = "mn",
        backbone: str = "small",
        *,
        pretrained: bool = False,
        shared: bool = False,
        outputs: Sequence[str] = OUTPUTS,
        loss: str = "cpl-a",
        min_disparity: float = 1e-3,
        head: str = "mlp",
        probes: Sequence[str] = (),
    ) -> None:
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"unknown arch {arch!r}; choose one of {ARCHS}")
        missing = [n for n in POINT if n not in outputs]
        if missing and loss != "baseline":
            raise ValueError(f"loss {loss!r} needs the 3D point {POINT} among the outputs (missing {missing})")
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; choose one of {HEADS}")
        self.arch = arch
        self.codec = TargetCodec(outputs)
        if set(probes) - set(self.codec.names):
            raise ValueError(f"probes {sorted(set(probes) - set(self.codec.names))} are not among the outputs")
        self.probes = tuple(n in probes for n in self.codec.names)
        n = len(self.codec.names)
        self.register_buffer("constant", torch.zeros(n) if arch == "average" else None)
        if arch == "average":
            self.backbones, self.heads = nn.ModuleList(), nn.ModuleList()
        else:
            if arch == "sn":
                self.backbones = nn.ModuleList([build_backbone(backbone, 6, pretrained)])
                features = self.backbones[0].features
            elif arch == "single":
                self.backbones = nn.ModuleList([build_backbone(backbone, 3, pretrained)])
                features = self.backbones[0].features
            else:
                count = 1 if shared else 2
                self.backbones = nn.ModuleList([build_backbone(backbone, 3, pretrained) for _ in range(count)])
                features = 2 * self.backbones[0].features
            self.heads = nn.ModuleList(
                [Head(features) for _ in self.codec.names] if head == "mlp" else [nn.Linear(features, n)]
            )
        self.criterion = CalibrationLoss(loss, self.codec.names, min_disparity)

    @property
    def names(self) -> tuple[str, ...]:
        return self.codec.names

    def features(self, left: Tensor, right: Tensor) -> Tensor:
        """Images (B, 3, H, W) in [0, 1] -> shared features (B, F)."""
        if self.arch == "single":
            return self.backbones[0](left)
        if self.arch == "sn":
            return self.backbones[0](torch.cat([left, right], 1))
        if len(self.backbones) == 1:
            f = self.backbones[0](torch.cat([left, right], 0))
            return torch.cat(f.chunk(2, 0), 1)
        return torch.cat([self.backbones[0](left), self.backbones[1](right)], 1)

    def forward(self, left: Tensor, right: Tensor) -> Tensor:
        """Standardised predictions (B, n) in :attr:`names` order."""
        if self.arch == "average":
            return self.constant.to(left.dtype).expand(left.shape[0], -1)
        f = self.features(left, right)
        if isinstance(self.heads, StackedHeads):
            return self.heads(f)
        probed = f.detach() if any(self.probes) else f
        if len(self.heads) == 1 and isinstance(self.heads[0], nn.Linear):
            z = self.heads[0](f)
            return (
                torch.where(torch.tensor(self.probes, device=z.device), self.heads[0](probed), z)
                if any(self.probes)
                else z
            )
        return torch.stack([head(probed if p else f) for head, p in zip(self.heads, self.probes)], -1)

    @torch.no_grad()
    def fit_average(self, targets: Tensor, sizes: Tensor) -> None:
        """``average`` arch: set the constant prediction to the arithmetic training-set mean of every output
        (of fx / W, fy / H, (u0 + 0.5) / W, (v0 + 0.5) / H and disparity / W for the image-size-dependent ones,
        so it holds at any resolution). Fit the codec first."""
        self.constant.copy_(self.codec.arithmetic_mean_z(targets, sizes))

    def predict(self, left: Tensor, right: Tensor, size: Tensor) -> Tensor:
        """Predictions in real units (B, n) (px, m, rad) for images of ``size`` (B, 2) = (W, H) px.

        ``size`` is the resolution the labels refer to (the caller's images), whatever size ``left`` and
        ``right`` were resized to for the network: the scale-free targets make this exact.
        """
        return self.codec.decode(self(left, right), size)

    def point_scale(self) -> Tensor:
        """Metres dividing the CPL's X, Y, Z errors: the training-set std of each coordinate of the reference
        point, at least :data:`MIN_POINT_SCALE` (a coordinate that barely varies, e.g. Z of ground points only,
        must not blow its errors up)."""
        if not set(POINT) <= set(self.names):  # the baseline loss without the point does not use it
            return torch.ones(3)
        return self.codec.std[[self.codec.index(n) for n in POINT]].clamp(min=MIN_POINT_SCALE)

    def loss(self, z_pred: Tensor, batch: dict) -> tuple[Tensor, Tensor]:
        """The model's loss on a batch (``target``, ``size``, ``ref``, optional ``points``): (total, terms)."""
        size = batch["size"].to(z_pred.dtype)
        z_true = self.codec.encode(batch["target"].to(z_pred.dtype), size)
        pred = self.codec.decode(z_pred, size)
        return self.criterion(z_pred, z_true, pred, batch, self.point_scale())


def inference_copy(model: CalibrationNet) -> CalibrationNet:
    """What prediction runs: a copy of ``model`` in eval mode with BatchNorm folded into the convolutions
    (:func:`~stereocalib.models.backbones.fold_batchnorm`), the per-output heads stacked (:class:`StackedHeads`)
    and channels-last memory. Same outputs to float rounding, about 1.5x faster on the CPU; ``model`` (whose state
    dict ships) is left unchanged, and later changes to its weights do not reach the copy."""
    copy = fold_batchnorm(model)
    if len(copy.heads) and all(isinstance(h, Head) for h in copy.heads):
        copy.heads = StackedHeads(list(copy.heads))
    return copy.to(memory_format=torch.channels_last)
