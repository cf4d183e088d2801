"""The synthetic dataset folder (written by :mod:`stereocalib.synth.writer`) as a torch Dataset.

The on-disk format (docs/design.md section 3) is owned by the writer module: this reader uses its
:func:`~stereocalib.synth.writer.read_meta`, :func:`~stereocalib.synth.writer.read_labels`, pair paths and
disparity decoding, so the two cannot drift apart.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import RIG_FIELDS
from stereocalib.datasets.sample import make_sample
from stereocalib.errors import StereocalibError
from stereocalib.synth.splits import SPLITS
from stereocalib.synth.writer import decode_disparity, pair_kinds, pair_paths, read_labels, read_meta, read_png


class SyntheticDataset(Dataset):
    """A synthetic dataset folder as a torch Dataset of :func:`stereocalib.datasets.sample.make_sample` dicts.

    ``split``: "train", "val", "test" or None (all pairs). Labels come from labels.csv (the rig at the stored
    image size), images and the disparity map from the PNGs (invalid disparity -> NaN). ``meta`` of a sample: id,
    index, episode, frame, town, split, preset and the file paths (a raw preset's ``truth`` too). ``cache=True``
    keeps decoded samples in memory (per process, so per DataLoader worker); ``transform`` is applied to a shallow
    copy of the cached dict on every access, so it must not modify the tensors in place. ``towns``: keep only
    pairs of these town styles (the cross-town protocol). ``synth_right``: replace each right view by one
    synthesised from the left image and its exact disparity (:func:`stereocalib.synth.warp.synthesize_right`, the
    paper's real-data protocol).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: str | None = None,
        cache: bool = False,
        transform: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        towns: Sequence[int] | None = None,
        synth_right: bool = False,
    ) -> None:
        self.root = Path(root)
        self.meta = read_meta(self.root)
        labels = read_labels(self.root)
        if split is not None:
            if split not in SPLITS:
                raise StereocalibError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)} or None")
            labels = labels[labels["split"] == split]
        if towns:
            labels = labels[labels["town"].isin([int(t) for t in towns])]
        self.split = split
        self.synth_right = synth_right
        self.labels = labels.reset_index(drop=True)
        self._rows = self.labels.to_dict("records")
        self._cache: dict[int, dict[str, Any]] | None = {} if cache else None
        self.transform = transform

    def __len__(self) -> int:
        return len(self._rows)

    def load(self, i: int) -> dict[str, Any]:
        """Decode sample ``i`` from disk (no cache, no transform)."""
        row = self._rows[i]
        paths = pair_paths(self.root, row["id"])
        rig = StereoRig(**{k: row[k] for k in RIG_FIELDS})
        meta = {
            "id": row["id"],
            "index": int(row["id"]),
            "episode": int(row["episode"]),
            "frame": int(row["frame"]),
            "town": int(row["town"]),
            "split": row["split"],
            "preset": self.meta["preset"],
            **{k: str(paths[k]) for k in pair_kinds(self.meta["preset"])},
        }
        left, disparity = read_png(paths["left"]), decode_disparity(read_png(paths["disparity"]))
        if self.synth_right:
            from stereocalib.synth.warp import synthesize_right

            right, meta["synth_right"] = synthesize_right(left, disparity)[0], True
        else:
            right = read_png(paths["right"])
        return make_sample(
            left,
            right,
            rig,
            disparity=disparity,
            u_ref=float(row["u_ref"]),
            v_ref=float(row["v_ref"]),
            d_ref=float(row["disparity"]),
            meta=meta,
        )

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range for {len(self)} samples")
        i %= len(self)
        if self._cache is None:
            sample = self.load(i)
        else:
            if i not in self._cache:
                self._cache[i] = self.load(i)
            sample = dict(self._cache[i])
        return self.transform(sample) if self.transform is not None else sample
