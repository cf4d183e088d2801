"""Training data: the DataModule over a dataset folder, and the label statistics the targets are fitted on.

Sample preparation (resizing, dense CPL points, the mirror augmentation) is :mod:`stereocalib.training.transforms`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import OUTPUTS, RIG_FIELDS
from stereocalib.datasets.sample import collate, target_vector
from stereocalib.errors import StereocalibError
from stereocalib.training.config import TrainConfig
from stereocalib.training.transforms import PrepareSample


def open_dataset(
    root: str | os.PathLike,
    split: str | None,
    transform=None,
    cache: bool = False,
    towns=None,
    synth_right: bool = False,
):
    """A dataset folder (the synthetic format of :mod:`stereocalib.synth.writer`) as a Dataset; ``towns`` keeps
    only those town styles, ``synth_right`` synthesises the right views from the left ones."""
    from stereocalib.datasets.synthetic import SyntheticDataset

    return SyntheticDataset(root, split=split, cache=cache, transform=transform, towns=towns, synth_right=synth_right)


def label_targets(dataset) -> tuple[torch.Tensor, torch.Tensor]:
    """Label vectors (N, len(OUTPUTS)) and image sizes (N, 2) of a synthetic dataset, from labels.csv only."""
    W, H = dataset.meta["size"]
    rows = dataset.labels.to_dict("records")
    targets = [
        target_vector(
            StereoRig(**{k: r[k] for k in RIG_FIELDS}), float(r["u_ref"]), float(r["v_ref"]), float(r["disparity"])
        )
        for r in rows
    ]
    stacked = torch.stack(targets) if targets else torch.empty(0, len(OUTPUTS))
    return stacked, torch.tensor([[float(W), float(H)]]).expand(len(rows), 2)


def check_split_protocol(root: str | os.PathLike, protocol: str | None) -> str:
    """The dataset's split protocol (meta.json); an error if ``protocol`` is given and differs."""
    from stereocalib.synth.writer import read_meta

    actual = read_meta(root).get("split", {}).get("protocol")
    if protocol is not None and protocol != actual:
        raise StereocalibError(
            f"{root}: generated with the {actual!r} split protocol, not {protocol!r}; the split is fixed when the "
            f"dataset is generated: regenerate it with `stereocalib generate --split {protocol}` or drop --split"
        )
    return actual


def seed_of(*parts: int) -> int:
    """A 63-bit seed from integers (seed, epoch, index, ...): SplitMix64 mixing, so neighbours do not correlate."""
    x = 0x9E3779B97F4A7C15
    for part in parts:
        x = (x ^ (int(part) & 0xFFFFFFFFFFFFFFFF)) * 0xBF58476D1CE4E5B9 & 0xFFFFFFFFFFFFFFFF
        x = (x ^ (x >> 31)) * 0x94D049BB133111EB & 0xFFFFFFFFFFFFFFFF
    return x & 0x7FFFFFFFFFFFFFFF


class EpochSampler(Sampler):
    """The training order: a permutation drawn from (seed, epoch) alone, so a resumed run sees the same order as
    an uninterrupted one (Lightning calls :meth:`set_epoch` at the start of every epoch). It yields *virtual*
    indices epoch * n + i, which :class:`EpochSeeded` maps back, seeding each sample's augmentation from them.
    Under DDP each rank takes its shard of that one permutation (the trainer turns Lightning's own distributed
    sampler off, which would not pass the epoch on)."""

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.seed, self.epoch = int(n), int(seed), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    @staticmethod
    def _shard() -> tuple[int, int]:
        """(rank, world size) of a distributed (DDP) run, else (0, 1): each rank takes every world-th sample."""
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized():
            return dist.get_rank(), dist.get_world_size()
        return 0, 1

    def __len__(self) -> int:
        return self.n // self._shard()[1]

    def __iter__(self):
        rank, world = self._shard()
        order = torch.randperm(self.n, generator=torch.Generator().manual_seed(seed_of(self.seed, self.epoch)))
        order = order[rank : (self.n // world) * world : world]  # equal shards of one permutation
        return iter((self.epoch * self.n + order).tolist())


class EpochSeeded(Dataset):
    """A dataset whose transform draws from a generator seeded by (seed, epoch, index): the augmentation of every
    sample in every epoch is fixed by the run's seed, whatever the workers, the batch size or a resume."""

    def __init__(self, base, transform, seed: int) -> None:
        self.base, self.transform, self.seed = base, transform, int(seed)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, virtual: int):
        epoch, index = divmod(int(virtual), len(self.base))
        generator = torch.Generator().manual_seed(seed_of(self.seed, epoch, index))
        return self.transform(self.base[index], generator)


class StereoDataModule(L.LightningDataModule):
    """Train and validation loaders of a dataset folder (the test split is never touched here)."""

    def __init__(self, root: str | os.PathLike, config: TrainConfig) -> None:
        super().__init__()
        self.root = Path(root)
        self.config = config
        size = tuple(config.input_size)
        self.train_set = open_dataset(self.root, "train", None, cache=config.cache, towns=config.towns)
        self.train_prepare = PrepareSample(size, config.points, config.mirror, config.augment, config.hide)
        self.val_set = open_dataset(
            self.root, "val", PrepareSample(size, config.points, False), cache=config.cache, towns=config.towns
        )
        for name, ds in (("train", self.train_set), ("val", self.val_set)):
            if len(ds) == 0:
                raise StereocalibError(f"{self.root}: the {name} split is empty; generate more pairs")
        if len(self.train_set) < config.batch_size:
            raise StereocalibError(
                f"{self.root}: {len(self.train_set)} training pairs, fewer than the batch size "
                f"{config.batch_size}; lower --batch-size or generate more pairs"
            )

    def _loader(self, dataset, sampler=None, drop_last: bool = False) -> DataLoader:
        workers = self.config.num_workers
        return DataLoader(
            dataset,
            batch_size=self.config.batch_size,
            sampler=sampler,
            drop_last=drop_last,
            num_workers=workers,
            collate_fn=collate,
            persistent_workers=workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        """Shuffled by :class:`EpochSampler`, augmented by :class:`EpochSeeded`: exact on resume."""
        dataset = EpochSeeded(self.train_set, self.train_prepare, self.config.seed)
        return self._loader(dataset, EpochSampler(len(self.train_set), self.config.seed), drop_last=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set)

    def bn_dataloader(self) -> DataLoader:
        """Training pairs in a fixed order without augmentation, for re-estimating BatchNorm statistics."""
        size = tuple(self.config.input_size)
        plain = open_dataset(
            self.root, "train", PrepareSample(size, 1, False), cache=self.config.cache, towns=self.config.towns
        )
        return self._loader(plain)

    def steps_per_epoch(self) -> int:
        return max(1, math.floor(len(self.train_set) / self.config.batch_size))
