"""Training data: sample preparation (dense CPL points, mirror augmentation, resizing) and the DataModule.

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

import math
import os
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from stereocalib.data.sample import collate, target_vector
from stereocalib.errors import StereocalibError
from stereocalib.params import OUTPUTS, RIG_FIELDS
from stereocalib.rig import StereoRig
from stereocalib.training.config import TrainConfig


def mirror_rig(rig: StereoRig, width: int) -> StereoRig:
    """The rig of the mirrored-and-swapped pair of images of ``width`` px (see the module docstring)."""
    mirrored = rig.replace(u0=width - 1 - rig.u0, yaw=-rig.yaw, roll=-rig.roll)
    y_axis = mirrored.rotation()[:, 1]  # the new left camera's y_cam (left) axis in the vehicle frame
    t = np.array([rig.tx, -rig.ty, rig.tz]) + rig.baseline * y_axis
    return mirrored.replace(tx=float(t[0]), ty=float(t[1]), tz=float(t[2]))


def mirror_pixels(u: torch.Tensor, d: torch.Tensor, width: int) -> torch.Tensor:
    """New left-image column of left-image pixels at column u with disparity d after mirroring (px)."""
    return width - 1 - u + d


def sample_points(disparity: torch.Tensor | None, count: int) -> torch.Tensor:
    """``count`` random valid pixels (u, v, d) of a disparity map (H, W) (NaN rows if too few or no map)."""
    points = torch.full((count, 3), float("nan"))
    if disparity is None or count == 0:
        return points
    valid = torch.nonzero(torch.isfinite(disparity) & (disparity > 0))
    if len(valid) == 0:
        return points
    pick = valid[torch.randint(len(valid), (count,))]
    v, u = pick[:, 0], pick[:, 1]
    return torch.stack([u.float(), v.float(), disparity[v, u]], -1)


def resize(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(3, H, W) image -> (3, size[1], size[0]) (bilinear, antialiased)."""
    if image.shape[-1] == size[0] and image.shape[-2] == size[1]:
        return image
    return F.interpolate(image[None], size=(size[1], size[0]), mode="bilinear", antialias=True,
                         align_corners=False)[0]


class PrepareSample:
    """A dataset transform: the sample dict -> the training dict (left, right, target, ref, size, points, meta).

    ``size`` is the label resolution (W, H) of the original images; the images are resized to ``input_size``.
    ``points`` - 1 extra CPL pixels are drawn from the true disparity map; ``mirror``: with probability 1/2 the
    pair is mirrored and swapped (training only). Random draws use torch's global generator (seeded by Lightning
    per worker, so runs are reproducible).
    """

    def __init__(self, input_size: tuple[int, int], points: int = 1, mirror: bool = False) -> None:
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.points = int(points)
        self.mirror = mirror

    def __call__(self, sample: dict[str, Any]) -> dict[str, Any]:
        left, right, rig = sample["left"], sample["right"], sample["rig"]
        H, W = left.shape[-2:]
        target, ref = sample["target"], sample["ref"]
        extra = sample_points(sample.get("disparity"), self.points - 1)
        if self.mirror and bool(torch.rand(()) < 0.5):
            left, right = right.flip(-1), left.flip(-1)
            d_ref = float(target[OUTPUTS.index("disparity")])
            u_ref = float(mirror_pixels(ref[0], torch.tensor(d_ref), W))
            rig = mirror_rig(rig, W)
            ref = torch.tensor([u_ref, float(ref[1])])
            target = target_vector(rig, u_ref, float(ref[1]), d_ref)
            extra = torch.stack([mirror_pixels(extra[:, 0], extra[:, 2], W), extra[:, 1], extra[:, 2]], -1)
        out = {
            "left": resize(left, self.input_size), "right": resize(right, self.input_size),
            "target": target, "ref": ref, "size": torch.tensor([float(W), float(H)]),
            "meta": sample["meta"],
        }
        if self.points > 1:
            out["points"] = extra
        return out


def open_dataset(root: str | os.PathLike, split: str | None, transform=None, cache: bool = False, towns=None,
                 synth_right: bool = False):
    """A dataset folder (the synthetic format of :mod:`stereocalib.synth.dataset`) as a Dataset; ``towns`` keeps
    only those town styles, ``synth_right`` synthesises the right views from the left ones."""
    from stereocalib.synth.dataset import SyntheticDataset

    return SyntheticDataset(root, split=split, cache=cache, transform=transform, towns=towns, synth_right=synth_right)


def label_targets(dataset) -> tuple[torch.Tensor, torch.Tensor]:
    """Label vectors (N, len(OUTPUTS)) and image sizes (N, 2) of a synthetic dataset, from labels.csv only."""
    W, H = dataset.meta["size"]
    rows = dataset.labels.to_dict("records")
    targets = [target_vector(StereoRig(**{k: r[k] for k in RIG_FIELDS}), float(r["u_ref"]), float(r["v_ref"]),
                             float(r["disparity"])) for r in rows]
    stacked = torch.stack(targets) if targets else torch.empty(0, len(OUTPUTS))
    return stacked, torch.tensor([[float(W), float(H)]]).expand(len(rows), 2)


def check_split_protocol(root: str | os.PathLike, protocol: str | None) -> str:
    """The dataset's split protocol (meta.json); an error if ``protocol`` is given and differs."""
    from stereocalib.synth.dataset import read_meta

    actual = read_meta(root).get("split", {}).get("protocol")
    if protocol is not None and protocol != actual:
        raise StereocalibError(
            f"{root}: generated with the {actual!r} split protocol, not {protocol!r}; the split is fixed when the "
            f"dataset is generated: regenerate it with `stereocalib generate --split {protocol}` or drop --split"
        )
    return actual


class StereoDataModule(L.LightningDataModule):
    """Train and validation loaders of a dataset folder (the test split is never touched here)."""

    def __init__(self, root: str | os.PathLike, config: TrainConfig) -> None:
        super().__init__()
        self.root = Path(root)
        self.config = config
        size = tuple(config.input_size)
        self.train_set = open_dataset(self.root, "train", PrepareSample(size, config.points, config.mirror),
                                      cache=config.cache, towns=config.towns)
        self.val_set = open_dataset(self.root, "val", PrepareSample(size, config.points, False), cache=config.cache,
                                    towns=config.towns)
        for name, ds in (("train", self.train_set), ("val", self.val_set)):
            if len(ds) == 0:
                raise StereocalibError(f"{self.root}: the {name} split is empty; generate more pairs")
        if len(self.train_set) < config.batch_size:
            raise StereocalibError(f"{self.root}: {len(self.train_set)} training pairs, fewer than the batch size "
                                   f"{config.batch_size}; lower --batch-size or generate more pairs")

    def _loader(self, dataset, shuffle: bool, drop_last: bool = False) -> DataLoader:
        workers = self.config.num_workers
        return DataLoader(dataset, batch_size=self.config.batch_size, shuffle=shuffle, drop_last=drop_last,
                          num_workers=workers, collate_fn=collate, persistent_workers=workers > 0)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True, drop_last=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def bn_dataloader(self) -> DataLoader:
        """Training pairs in a fixed order without augmentation, for re-estimating BatchNorm statistics."""
        size = tuple(self.config.input_size)
        plain = open_dataset(self.root, "train", PrepareSample(size, 1, False), cache=self.config.cache,
                             towns=self.config.towns)
        return self._loader(plain, shuffle=False)

    def steps_per_epoch(self) -> int:
        return max(1, math.floor(len(self.train_set) / self.config.batch_size))
