"""The paper's training losses: Baseline (MAE), Camera Projection Loss with uniform (CPL-U) or adaptive (CPL-A)
weights, and its dense variant.

Baseline: the mean over outputs of the MAE between standardised predictions and targets (see
:mod:`stereocalib.models.targets`).

Camera Projection Loss, separated per parameter (paper Eq. 7): for each predicted camera-model parameter p
(fx, fy, u0, v0, baseline, disparity, tx, ty, tz, pitch, yaw, roll) the term L_p back-projects the sample's
points through the camera model (paper Eq. 4a-5c, :func:`stereocalib.core.geometry.pixel_to_vehicle`) with *only p*
taken from the prediction and every other parameter from the ground truth, and compares the 3D points with the
ground-truth ones. The point terms L_X, L_Y, L_Z compare the predicted reference point directly.

- Points: the reference pixel (u_ref, v_ref) at the predicted/true ``disparity``, plus, for dense CPL, K pixels
  drawn from the ground-truth disparity map (their disparity is ground truth, so L_disparity uses the reference
  pixel alone).
- Commensurate metres: each coordinate's error is divided by the training-set standard deviation of that
  coordinate of the reference point (``point_scale`` = the X, Y, Z standardisation of the target codec, at
  least 0.1 m), so X (depth, tens of metres) does not swamp Y and Z; L_p is the mean over the three
  coordinates and the points.
  L_X, L_Y, L_Z are then exactly the standardised MAE of those outputs, on the same scale.
- CPL-U: L = mean_p L_p (Eq. 7). CPL-A: L = sum_p exp(-s_p) L_p + s_p with learned s_p (homoscedastic
  uncertainty, Laplace likelihood); the optimum exp(-s_p) = 1 / L_p never collapses to zero, unlike the reference
  code's sigmoid weights.
- Unknown labels (NaN) are masked: a sample missing any camera-model label gives no CPL terms, a missing point
  label none for that point; an unknown yaw or roll (the paper's model has neither) counts as 0 in the other
  terms and gives no term of its own. Masked entries are replaced by finite dummies *before* the arithmetic, so no NaN
  reaches a gradient; disparities are clamped to ``min_disparity`` (px) before dividing.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from stereocalib.core.geometry import pixel_to_vehicle
from stereocalib.core.params import ALL_PARAMS, OUTPUTS, POINT
from stereocalib.models.config import LOSSES

#: Inputs of the camera model, in the order the CPL layers take them (OUTPUTS order).
CAMERA_PARAMS: tuple[str, ...] = ALL_PARAMS
#: Camera-model inputs that may be unknown in a label and then count as 0 (the paper's model has neither).
ZERO_IF_UNKNOWN = ("yaw", "roll")


def masked_mean(x: Tensor, mask: Tensor, dim=None) -> Tensor:
    """Mean of ``x`` over ``mask`` (0 where nothing is valid); masked entries never touch the gradient."""
    x = torch.where(mask, x, torch.zeros_like(x))
    if dim is None:
        return x.sum() / mask.sum().clamp(min=1)
    return x.sum(dim) / mask.sum(dim).clamp(min=1)


def baseline_terms(z_pred: Tensor, z_true: Tensor) -> Tensor:
    """Per-output MAE (n,) between standardised predictions and targets (B, n), NaN targets masked."""
    valid = torch.isfinite(z_true)
    return masked_mean((z_pred - torch.where(valid, z_true, z_pred.detach())).abs(), valid, dim=0)


def back_project(params: Tensor, u: Tensor, v: Tensor, d: Tensor, min_disparity: float) -> Tensor:
    """The CPL layer: camera-model parameters (..., 12) in :data:`CAMERA_PARAMS` order (``disparity`` unused)
    and pixels (u, v) with disparity d (..., K) -> vehicle-frame points (..., K, 3) in metres."""
    p = {name: params[..., i : i + 1] for i, name in enumerate(CAMERA_PARAMS)}
    X, Y, Z = pixel_to_vehicle(
        u,
        v,
        d,
        p["fx"],
        p["fy"],
        p["u0"],
        p["v0"],
        p["baseline"],
        p["tx"],
        p["ty"],
        p["tz"],
        p["pitch"],
        p["yaw"],
        p["roll"],
        min_disparity=min_disparity,
    )
    return torch.stack([X, Y, Z], -1)


def cpl_terms(
    pred: Tensor,
    names: Sequence[str],
    target: Tensor,
    ref: Tensor,
    point_scale: Tensor,
    points: Tensor | None = None,
    min_disparity: float = 1e-3,
) -> Tensor:
    """Separated camera projection loss terms (len(names),), in ``names`` order.

    pred: (B, n) predictions in real units for ``names`` (a subset of OUTPUTS, in that order); target:
    (B, len(OUTPUTS)) real labels, NaN unknown; ref: (B, 2) reference pixel (u, v) px; point_scale: (3,) metres
    dividing the X, Y, Z errors; points: optional (B, K, 3) extra (u, v, d) pixels with true disparity (NaN rows
    ignored); min_disparity: px, the guard before dividing by a disparity.
    """
    B = pred.shape[0]
    target, ref = target.to(pred.dtype), ref.to(pred.dtype)
    column = {name: i for i, name in enumerate(names)}
    truth = target[:, [OUTPUTS.index(n) for n in CAMERA_PARAMS]]
    unknown = {name: ~torch.isfinite(truth[:, CAMERA_PARAMS.index(name)]) for name in ZERO_IF_UNKNOWN}
    for name in ZERO_IF_UNKNOWN:
        k = CAMERA_PARAMS.index(name)
        truth[:, k] = torch.nan_to_num(truth[:, k], nan=0.0)
    sample_ok = torch.isfinite(truth).all(1) & torch.isfinite(target[:, OUTPUTS.index("disparity")])
    truth = torch.where(sample_ok[:, None], truth, torch.ones_like(truth))

    # Pixels: the reference pixel first, then the dense points; dummies where unknown.
    d_ref = truth[:, CAMERA_PARAMS.index("disparity")]
    pix = torch.cat([ref, d_ref[:, None]], 1)[:, None, :]
    if points is not None:
        pix = torch.cat([pix, points.to(pix.dtype)], 1)
    point_ok = torch.isfinite(pix).all(-1) & (pix[..., 2] > 0) & sample_ok[:, None]
    pix = torch.where(point_ok[..., None], pix, torch.ones_like(pix))
    u, v, d = pix.unbind(-1)
    scale = point_scale.to(pred.dtype)
    P_true = back_project(truth, u, v, d, min_disparity)  # (B, 1+K, 3)

    # One parameter set per predicted camera parameter: the ground truth with that one entry predicted.
    swapped = [n for n in names if n in CAMERA_PARAMS]
    one_hot = torch.tensor([[c == n for c in CAMERA_PARAMS] for n in swapped], device=pred.device)
    predicted = torch.stack([pred[:, column[n]] for n in swapped])  # (T, B)
    sets = torch.where(one_hot[:, None, :], predicted[..., None], truth[None])  # (T, B, 12)
    d_dense = d[None, :, 1:].expand(len(swapped), B, -1)
    d_sets = torch.cat([sets[..., CAMERA_PARAMS.index("disparity"), None], d_dense], -1)
    P = back_project(sets, u[None], v[None], d_sets, min_disparity)  # (T, B, 1+K, 3)
    err = ((P - P_true[None]).abs() / scale).mean(-1)  # (T, B, 1+K)
    mask = point_ok[None].expand_as(err).clone()
    if "disparity" in swapped:  # the dense points' own disparities are ground truth: only the reference pixel
        mask[swapped.index("disparity"), :, 1:] = False
    for name, missing in unknown.items():  # an unknown yaw/roll counts as 0 elsewhere, but is no target itself
        if name in swapped:
            mask[swapped.index(name)] &= ~missing[:, None]
    geo = {n: masked_mean(err[t], mask[t]) for t, n in enumerate(swapped)}

    # The point terms: the predicted reference point against the true one, in the same units.
    xyz_true = target[:, [OUTPUTS.index(n) for n in POINT]]
    for k, n in enumerate(POINT):
        if n in column:
            ok = torch.isfinite(xyz_true[:, k])
            diff = pred[:, column[n]] - torch.where(ok, xyz_true[:, k], pred[:, column[n]].detach())
            geo[n] = masked_mean(diff.abs() / scale[k], ok)
    return torch.stack([geo[n] for n in names])


class AdaptiveWeights(nn.Module):
    """CPL-A's learned homoscedastic-uncertainty weights: L = sum_p exp(-s_p) L_p + s_p (s_p initialised to 0)."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.log_scale = nn.Parameter(torch.zeros(n))

    def forward(self, terms: Tensor) -> Tensor:
        return (torch.exp(-self.log_scale) * terms + self.log_scale).sum()

    def weights(self) -> Tensor:
        """The current weights exp(-s_p) (n,)."""
        return torch.exp(-self.log_scale.detach())


class CalibrationLoss(nn.Module):
    """One of :data:`LOSSES` over the outputs ``names``; returns the total and the per-output terms."""

    def __init__(self, kind: str, names: Sequence[str], min_disparity: float = 1e-3) -> None:
        super().__init__()
        if kind not in LOSSES:
            raise ValueError(f"unknown loss {kind!r}; choose one of {LOSSES}")
        self.kind = kind
        self.names = tuple(names)
        self.min_disparity = float(min_disparity)
        self.adaptive = AdaptiveWeights(len(self.names)) if kind == "cpl-a" else None

    def forward(
        self,
        z_pred: Tensor,
        z_true: Tensor,
        pred: Tensor,
        batch: dict,
        point_scale: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """z_pred/z_true: standardised (B, n); pred: the same predictions in real units; batch: ``target``,
        ``ref`` and optionally ``points``; point_scale: (3,) m. Returns (total, terms (n,))."""
        if self.kind == "baseline":
            terms = baseline_terms(z_pred, z_true)
            return terms.mean(), terms
        terms = cpl_terms(
            pred, self.names, batch["target"], batch["ref"], point_scale, batch.get("points"), self.min_disparity
        )
        total = self.adaptive(terms) if self.adaptive is not None else terms.mean()
        return total, terms

    def weights(self) -> Tensor | None:
        """CPL-A's current exp(-s_p) per output (None for the other losses)."""
        return None if self.adaptive is None else self.adaptive.weights()
