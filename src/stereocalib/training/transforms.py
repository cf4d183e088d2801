"""Sample transforms shared by training, evaluation and prediction: resizing, dense CPL points, mirroring, and
(training only) the augmentations of :mod:`stereocalib.training.augment`.


Mirror augmentation. Flipping both images left-right and swapping them is again a rectified pair: it is what the
mirror image of the rig sees in the mirror image of the world (vehicle frame reflected by M = diag(1, -1, 1)).
The new left camera is the mirror of the old *right* camera, so for an image of width W:

- fx, fy, v0, baseline, pitch unchanged; u0 -> W - 1 - u0 (pixel centres at integer u);
- R' = M R M, i.e. yaw -> -yaw, roll -> -roll;
- position t' = M (t + R (0, -b, 0)) = M t + b R' (0, 1, 0): with yaw = roll = 0 that is ty -> b - ty
  (not just -ty), tx and tz unchanged;
- a left-image pixel (u, v) with disparity d lies at u - d in the old right image, hence at (W - 1 - u + d, v)
  in the new left image, with the same disparity d; its 3D point (X, Y, Z) becomes (X, -Y, Z).
The sample's reference pixel and the dense CPL points move that way; the label vector is recomputed from the new
rig (so X, Y, Z follow exactly).
"""

from __future__ import annotations

from typing import Any

import torch

from stereocalib.core.images import resize
from stereocalib.core.params import OUTPUTS
from stereocalib.datasets.sample import target_vector
from stereocalib.training import augment

#: ``augment`` settings: none; ``photometric`` (camera and sensor); ``full`` (photometric and the centred zoom).
AUGMENTS = ("none", "photometric", "full")


def mirror_pixels(u: torch.Tensor, d: torch.Tensor, width: int) -> torch.Tensor:
    """New left-image column of left-image pixels at column u with disparity d after mirroring (px)."""
    return width - 1 - u + d


def sample_points(disparity: torch.Tensor | None, count: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``count`` random valid pixels (u, v, d) of a disparity map (H, W) (NaN rows if too few or no map)."""
    points = torch.full((count, 3), float("nan"))
    if disparity is None or count == 0:
        return points
    valid = torch.nonzero(torch.isfinite(disparity) & (disparity > 0))
    if len(valid) == 0:
        return points
    pick = valid[torch.randint(len(valid), (count,), generator=generator)]
    v, u = pick[:, 0], pick[:, 1]
    return torch.stack([u.float(), v.float(), disparity[v, u]], -1)


class PrepareSample:
    """A dataset transform: the sample dict -> the training dict (left, right, target, ref, size, points, meta).

    ``size`` is the label resolution (W, H) of the original images; the images are resized to ``input_size``.
    ``points`` - 1 extra CPL pixels are drawn from the true disparity map; ``mirror``: with probability 1/2 the
    pair is mirrored and swapped (training only); ``augment`` (one of :data:`AUGMENTS`, training only) zooms first
    and randomises the camera last; ``hide``: the probability of :func:`~stereocalib.training.augment.hide` (training
    only), applied before the camera randomisation. Random draws use ``generator`` (training: one seeded per sample
    and epoch by :class:`~stereocalib.training.loaders.EpochSeeded`), else torch's global generator.
    """

    def __init__(
        self,
        input_size: tuple[int, int],
        points: int = 1,
        mirror: bool = False,
        augment: str = "none",
        hide: float = 0.0,
    ) -> None:
        if augment not in AUGMENTS:
            raise ValueError(f"augment must be one of {AUGMENTS}, got {augment!r}")
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.points = int(points)
        self.mirror = mirror
        self.augment = augment
        self.hide = float(hide)

    def __call__(self, sample: dict[str, Any], generator: torch.Generator | None = None) -> dict[str, Any]:
        left, right, rig = sample["left"], sample["right"], sample["rig"]
        target, ref, disparity = sample["target"], sample["ref"], sample.get("disparity")
        if self.augment == "full":
            d_ref = float(target[OUTPUTS.index("disparity")])
            (left, right), disparity, rig, (u_ref, v_ref, d_ref) = augment.zoom(
                (left, right), disparity, rig, (float(ref[0]), float(ref[1]), d_ref), generator
            )
            ref = torch.tensor([u_ref, v_ref])
            target = target_vector(rig, u_ref, v_ref, d_ref)
        H, W = left.shape[-2:]
        extra = sample_points(disparity, self.points - 1, generator)
        if self.mirror and bool(torch.rand((), generator=generator) < 0.5):
            left, right = right.flip(-1), left.flip(-1)
            d_ref = float(target[OUTPUTS.index("disparity")])
            u_ref = float(mirror_pixels(ref[0], torch.tensor(d_ref), W))
            rig = rig.mirrored(W)
            ref = torch.tensor([u_ref, float(ref[1])])
            target = target_vector(rig, u_ref, float(ref[1]), d_ref)
            extra = torch.stack([mirror_pixels(extra[:, 0], extra[:, 2], W), extra[:, 1], extra[:, 2]], -1)
        if self.hide > 0 and bool(torch.rand((), generator=generator) < self.hide):
            left, right = augment.hide(left, right, generator)
        if self.augment != "none":
            left, right = augment.photometric(left, right, generator)
        out = {
            "left": resize(left, self.input_size),
            "right": resize(right, self.input_size),
            "target": target,
            "ref": ref,
            "size": torch.tensor([float(W), float(H)]),
            "meta": sample["meta"],
        }
        if self.points > 1:
            out["points"] = extra
        return out
