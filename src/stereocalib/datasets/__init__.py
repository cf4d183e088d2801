"""Datasets in their published on-disk layouts, one class per layout, all yielding the same sample dict.

``open(kind, root, split=None, **options)`` is the one entry point (used by ``stereocalib evaluate --dataset
KIND --root DIR`` and the trainer). Items are the dicts of :mod:`stereocalib.datasets.sample`: ``left``,
``right`` float (3, H, W) in [0, 1], ``disparity`` (H, W) px with NaN invalid or None, ``rig`` (a
:class:`stereocalib.StereoRig` at the image's resolution, NaN where the dataset does not know a value),
``target``, ``ref`` and ``meta`` (source paths, frame id, split, ...). Collate batches with
:func:`stereocalib.datasets.sample.collate`.

Kinds, their classes, splits (``split=None``: every split present) and whether they carry disparity:

- ``synthetic``: :class:`stereocalib.datasets.synthetic.SyntheticDataset`; train, val, test; disparity.
- ``cvgl``: :class:`.cvgl.CVGL`; Town1, Town2; no disparity.
- ``cityscapes``: :class:`.cityscapes.Cityscapes`; train, val, test, train_extra; disparity.
- ``tsinghua-daimler``: :class:`.tsinghua_daimler.TsinghuaDaimler`; train, valid, test, NonVRU; disparity.
- ``kitti-raw``: :class:`.kitti.KittiRaw`; no splits; no disparity.
- ``kitti-2015``: :class:`.kitti.Kitti2015`; training (disparity), testing (none).
- ``kitti-odometry``: :class:`.kitti.KittiOdometry`; no splits; no disparity.
- ``middlebury``: :class:`.middlebury.Middlebury` (2014, 2021, MiddEval3); no splits; disparity if shipped.

Options (keyword arguments of the classes): ``synth_right=True`` on any loader with disparity replaces the
right image by one synthesised from the left image and its disparity (the paper's real-data protocol;
Tsinghua-Daimler publishes no right images, so it defaults to True there); ``cameras=(0, 1)`` selects KITTI
raw/odometry's grey pair; ``cache=True`` keeps decoded synthetic samples in memory.

Disparity always satisfies depth = fx * baseline / disparity (for Middlebury that is the file's d + doffs).
The reference pixel of a real sample (``ref``, and the ``disparity`` entry of ``target``) is chosen by
:func:`stereocalib.datasets.base.reference_pixel`: on the ground when the mount is known, NaN without
disparity. Each layout module's docstring states its file names, encodings and label mapping.
:func:`middlebury_motorcycle` returns the real Middlebury pair bundled with scikit-image as one sample.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

from torch.utils.data import Dataset

from stereocalib.datasets.middlebury import middlebury_motorcycle
from stereocalib.errors import StereocalibError

#: kind -> (module, class); imported on first use (the synthetic engine pulls in the renderer).
_CLASSES = {
    "synthetic": ("stereocalib.datasets.synthetic", "SyntheticDataset"),
    "cvgl": ("stereocalib.datasets.cvgl", "CVGL"),
    "cityscapes": ("stereocalib.datasets.cityscapes", "Cityscapes"),
    "tsinghua-daimler": ("stereocalib.datasets.tsinghua_daimler", "TsinghuaDaimler"),
    "kitti-raw": ("stereocalib.datasets.kitti", "KittiRaw"),
    "kitti-2015": ("stereocalib.datasets.kitti", "Kitti2015"),
    "kitti-odometry": ("stereocalib.datasets.kitti", "KittiOdometry"),
    "middlebury": ("stereocalib.datasets.middlebury", "Middlebury"),
}

#: The dataset kinds :func:`open` accepts.
KINDS: tuple[str, ...] = tuple(_CLASSES)


def dataset_class(kind: str) -> type[Dataset]:
    """The Dataset class of ``kind`` (one of :data:`KINDS`)."""
    if kind not in _CLASSES:
        raise StereocalibError(f"unknown dataset kind {kind!r}; choose one of {', '.join(KINDS)}")
    module, name = _CLASSES[kind]
    return getattr(importlib.import_module(module), name)


def open(kind: str, root: str | Path, split: str | None = None, **options) -> Dataset:
    """The dataset of ``kind`` at ``root`` as a torch Dataset of sample dicts (module docstring).

    Unknown kinds, options, splits, a wrong root or a broken file raise a one-line StereocalibError.
    """
    cls = dataset_class(kind)
    params = inspect.signature(cls).parameters
    unknown = sorted(set(options) - set(params))
    if unknown:
        valid = ", ".join(p for p in params if p not in ("root", "split")) or "none"
        raise StereocalibError(f"dataset kind {kind!r}: unknown option(s) {', '.join(unknown)}; valid: {valid}")
    if not Path(root).expanduser().is_dir():
        raise StereocalibError(f"{root}: no such folder; give the root of a {kind} dataset")
    return cls(root, split=split, **options)


__all__ = ["KINDS", "dataset_class", "middlebury_motorcycle", "open"]
