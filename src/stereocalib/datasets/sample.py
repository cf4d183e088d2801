"""The one sample dictionary every dataset yields (synthetic and real), and its batch collation.

Keys of a sample:
- ``left``, ``right``: float32 tensors (3, H, W) in [0, 1].
- ``disparity``: float32 tensor (H, W) in px, NaN where invalid, or None when the dataset has none.
- ``rig``: a :class:`stereocalib.StereoRig` at the sample's own resolution (NaN where unknown).
- ``target``: float32 tensor (len(OUTPUTS),) in :data:`stereocalib.core.params.OUTPUTS` order: the rig fields and
  the disparity at the reference pixel, then the reference pixel's vehicle-frame point X, Y, Z; real units
  (px, m, rad); NaN where unknown.
- ``ref``: float32 tensor (2,) = (u_ref, v_ref) in px (NaN if the dataset has no reference pixel).
- ``meta``: dict of plain values (id, source paths, episode, frame, split, ...).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch.utils.data import default_collate

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import OUTPUTS

NAN = float("nan")


def target_vector(rig: StereoRig, u_ref: float = NAN, v_ref: float = NAN, d_ref: float = NAN) -> torch.Tensor:
    """The OUTPUTS-ordered label vector of a rig and its reference pixel (X, Y, Z derived, NaN if unknown)."""
    values = rig.to_dict()
    values["disparity"] = d_ref
    if all(math.isfinite(x) for x in (u_ref, v_ref, d_ref)) and d_ref > 0:
        X, Y, Z = (float(a) for a in rig.pixel_to_vehicle(u_ref, v_ref, d_ref))
    else:
        X = Y = Z = NAN
    values.update(X=X, Y=Y, Z=Z)
    return torch.tensor([values[k] for k in OUTPUTS], dtype=torch.float32)


def make_sample(
    left: torch.Tensor | np.ndarray,
    right: torch.Tensor | np.ndarray,
    rig: StereoRig,
    disparity: torch.Tensor | np.ndarray | None = None,
    u_ref: float = NAN,
    v_ref: float = NAN,
    d_ref: float = NAN,
    meta: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Build a sample dict; uint8 HxWx3 arrays become float (3, H, W) in [0, 1]."""

    def image(x) -> torch.Tensor:
        if isinstance(x, np.ndarray):
            x = torch.from_numpy(np.ascontiguousarray(x))
            if x.dtype == torch.uint8:
                x = x.float() / 255.0
            if x.dim() == 3 and x.shape[-1] in (1, 3):
                x = x.permute(2, 0, 1)
        return x.float().contiguous()

    disp = None
    if disparity is not None:
        disp = torch.as_tensor(np.asarray(disparity, dtype=np.float32)).clone()
        disp[~torch.isfinite(disp) | (disp <= 0)] = NAN
    return {
        "left": image(left),
        "right": image(right),
        "disparity": disp,
        "rig": rig,
        "target": target_vector(rig, u_ref, v_ref, d_ref),
        "ref": torch.tensor([u_ref, v_ref], dtype=torch.float32),
        "meta": dict(meta or {}),
    }


def truth(sample: dict[str, Any]) -> dict[str, float]:
    """A sample's true values by output name (real units; NaN where unknown), from its ``target``."""
    return {name: float(v) for name, v in zip(OUTPUTS, sample["target"])}


def as_uint8(image: torch.Tensor) -> np.ndarray:
    """A sample's float (3, H, W) image in [0, 1] -> (H, W, 3) uint8, the 8-bit image it was decoded from."""
    return image.mul(255.0).round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy()


def collate(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack tensors; keep ``rig`` and ``meta`` as lists; ``disparity`` stacked, or None if any is None."""
    out: dict[str, Any] = {}
    for key in batch[0]:
        values = [b[key] for b in batch]
        if key in ("rig", "meta"):
            out[key] = values
        elif key == "disparity":
            out[key] = None if any(v is None for v in values) else torch.stack(values)
        else:
            out[key] = default_collate(values)
    return out
