"""Cityscapes: ``leftImg8bit/``, ``rightImg8bit/``, ``disparity/``, ``camera/`` by split and city.

Layout (as downloaded from cityscapes-dataset.com, packages ``leftImg8bit_trainvaltest``,
``rightImg8bit_trainvaltest``, ``disparity_trainvaltest``, ``camera_trainvaltest``)::

    <root>/leftImg8bit/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png
    <root>/rightImg8bit/<split>/<city>/<city>_<seq>_<frame>_rightImg8bit.png
    <root>/disparity/<split>/<city>/<city>_<seq>_<frame>_disparity.png   uint16, d = (p - 1) / 256, 0 invalid
    <root>/camera/<split>/<city>/<city>_<seq>_<frame>_camera.json        the project's native camera JSON

The camera JSON gives every StereoRig field in our frames (docs/design.md section 1). ``camera/`` is required;
``rightImg8bit/`` may be absent only with ``synth_right=True`` (the paper's protocol); ``disparity/`` is
optional (then ``disparity`` is None). Where a modality's ``<split>`` folder exists, every left image must
have its file there.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.datasets.base import Frame, StereoDataset, index_files, pair_files, read_disparity_png, require_dir
from stereocalib.io import cityscapes


class Cityscapes(StereoDataset):
    """Cityscapes stereo; ``split`` in train, val, test, train_extra (None: every split present)."""

    kind = "cityscapes"
    splits = ("train", "val", "test", "train_extra")
    layout = "leftImg8bit/<split>/<city>/*_leftImg8bit.png with rightImg8bit/, disparity/ and camera/ beside it"
    #: Package names to suggest when a modality folder is missing.
    packages = {"camera": "camera_trainvaltest.zip", "leftImg8bit": "leftImg8bit_trainvaltest.zip"}

    def _splits(self) -> list[str]:
        left = require_dir(self.root / "leftImg8bit", f"left images; download {self.packages['leftImg8bit']}")
        if self.split is not None:
            return [self.split]
        return [s for s in self.splits if (left / s).is_dir()]

    def _modality(self, name: str, split: str, group: str) -> dict[str, Path] | None:
        """``<name>/<split>/<group>`` files keyed by stem; None when ``<name>/<split>`` does not exist."""
        top = self.root / name / split
        if not top.is_dir():
            return None
        folder = top / group
        return index_files(folder, f"_{name}.{'json' if name == 'camera' else 'png'}") if folder.is_dir() else {}

    def _index(self) -> Iterable[Frame]:
        for split in self._splits():
            left_top = require_dir(self.root / "leftImg8bit" / split, f"left images of split {split}")
            require_dir(self.root / "camera" / split, f"camera JSON files; download {self.packages['camera']}")
            for group_dir in sorted(p for p in left_top.iterdir() if p.is_dir()):
                group = group_dir.name
                lefts = index_files(group_dir, "_leftImg8bit.png")
                where = {m: self.root / m / split / group for m in ("rightImg8bit", "disparity", "camera")}
                found = {m: self._modality(m, split, group) for m in where}
                for m, files in found.items():
                    if files is not None:
                        pair_files(lefts, files, group_dir, where[m], what=f"{m} file")
                for stem in sorted(lefts):
                    seq_frame = stem[len(group) + 1 :] if stem.startswith(group + "_") else stem
                    sequence, _, number = seq_frame.rpartition("_")
                    yield Frame(
                        id=f"{split}/{group}/{stem}",
                        left=lefts[stem],
                        right=None if found["rightImg8bit"] is None else found["rightImg8bit"][stem],
                        disparity=None if found["disparity"] is None else found["disparity"][stem],
                        calib=found["camera"][stem],
                        meta={"split": split, "city": group, "sequence": sequence, "frame": number},
                    )

    def _parse_calib(self, path: Path) -> StereoRig:
        return cityscapes.read(path)

    def _read_disparity(self, path: Path) -> np.ndarray:
        return read_disparity_png(path, offset=1.0)
