"""Shared machinery of the real-dataset loaders (one subclass of :class:`StereoDataset` per published layout).

Here: image and disparity-PNG reading with one-line errors, pairing of left/right files by name, the
paper's real-data protocol (``synth_right``: the right view synthesised from the left image and its
disparity by :func:`stereocalib.synth.warp.synthesize_right`), and the sample's reference pixel.

Every loader yields the sample dict of :mod:`stereocalib.datasets.sample`: ``left``/``right`` float (3, H, W) in
[0, 1], ``disparity`` (H, W) px (NaN invalid) or None, ``rig`` (a :class:`StereoRig` at the image's own
resolution, NaN where the dataset does not know a value) and ``meta`` (``dataset``, ``id``, ``frame``,
``split``, the source paths ``left``, ``right``, ``disparity``, ``calib``, ``synth_right``, and per-layout keys).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError
from torch.utils.data import Dataset

from stereocalib.core.camera import StereoRig
from stereocalib.core.images import decode_disparity, read_rgb
from stereocalib.datasets.sample import make_sample
from stereocalib.errors import StereocalibError

NAN = float("nan")

#: Height band |Z| [m] around the ground plane within which a pixel counts as ground for the reference pixel.
GROUND_TOLERANCE = 0.15


@dataclass(frozen=True)
class Frame:
    """One stereo pair on disk: its files, the calibration file its rig comes from, and plain metadata."""

    id: str
    left: Path
    right: Path | None
    disparity: Path | None
    calib: Path
    meta: dict[str, Any] = field(default_factory=dict)


def require_dir(path: Path, what: str) -> Path:
    """``path`` if it is a folder, else a StereocalibError naming it and ``what`` should be there."""
    if not path.is_dir():
        raise StereocalibError(f"{path}: missing folder ({what})")
    return path


def load_image(path: Path) -> torch.Tensor:
    """An image file as float32 (3, H, W) in [0, 1], decoded by :func:`stereocalib.core.images.read_rgb`."""
    return torch.from_numpy(read_rgb(path).copy()).permute(2, 0, 1).float().div(255.0).contiguous()


def read_disparity_png(path: Path, offset: float) -> np.ndarray:
    """A 16-bit disparity PNG as float32 px: d = (p - offset) / 256, p = 0 invalid (NaN).

    ``offset`` is 1 for Cityscapes and Tsinghua-Daimler, 0 for KITTI.
    """
    try:
        with Image.open(path) as im:
            im.load()
            mode, p = im.mode, np.asarray(im)
    except FileNotFoundError:
        raise StereocalibError(f"{path}: disparity file not found; restore it") from None
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise StereocalibError(f"{path}: cannot read the disparity PNG ({e}); re-extract the file") from None
    if mode not in ("I;16", "I;16B", "I;16L", "I") or p.ndim != 2:
        raise StereocalibError(f"{path}: expected a single-channel 16-bit disparity PNG, got mode {mode}")
    return decode_disparity(p, offset)


def index_files(folder: Path, suffix: str, prefix: str = "") -> dict[str, Path]:
    """Files ``<prefix><key><suffix>`` of ``folder``, keyed by ``key``."""
    return {
        p.name[len(prefix) : len(p.name) - len(suffix)]: p
        for p in folder.iterdir()
        if p.name.startswith(prefix) and p.name.endswith(suffix) and p.is_file()
    }


def pair_files(
    left: dict[str, Path], right: dict[str, Path], left_dir: Path, right_dir: Path, what: str = "right image"
) -> list[tuple[str, Path, Path]]:
    """Match left and right files by key (sorted); any unmatched file is a one-line error naming both folders."""
    if set(left) != set(right):
        lonely = sorted(set(left) ^ set(right))[0]
        side = "left" if lonely in left else what
        raise StereocalibError(
            f"{left_dir}: {len(left)} left images but {right_dir}: {len(right)} {what}s "
            f"(first unmatched: {side} '{lonely}'); restore the missing files or remove the extras"
        )
    return [(key, left[key], right[key]) for key in sorted(left)]


def reference_pixel(rig: StereoRig, disparity: np.ndarray | None) -> tuple[float, float, float]:
    """The sample's reference pixel (u_ref, v_ref) [px] and its disparity [px]; NaN without disparity.

    The valid pixel nearest to the image point (centre column, three quarters down). When the rig's mount
    (pitch, height tz) is known, only ground pixels count, i.e. pixels that back-project to |Z| below
    :data:`GROUND_TOLERANCE` with the dataset's own calibration (the synthetic engine's reference pixel
    is on the ground too); if none is, any valid pixel.
    """
    if disparity is None:
        return NAN, NAN, NAN
    h, w = disparity.shape
    v, u = np.arange(h, dtype=np.float64)[:, None], np.arange(w, dtype=np.float64)[None, :]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(disparity) & (disparity > 0)
    if not valid.any():
        return NAN, NAN, NAN
    if all(math.isfinite(x) for x in (rig.fx, rig.fy, rig.u0, rig.v0, rig.baseline, rig.tz, rig.pitch)):
        # Height of each pixel's point in the vehicle frame (NaN where the disparity is invalid).
        z = rig.pixel_to_vehicle(*np.broadcast_arrays(u, v), disparity)[2]
        with np.errstate(invalid="ignore"):
            ground = valid & (np.abs(z) < GROUND_TOLERANCE)
        if ground.any():
            valid = ground
    distance = np.where(valid, (u - (w - 1) / 2.0) ** 2 + (v - 0.75 * (h - 1)) ** 2, np.inf)
    vi, ui = np.unravel_index(int(np.argmin(distance)), distance.shape)
    return float(ui), float(vi), float(disparity[vi, ui])


def synthesize(left: torch.Tensor, disparity: np.ndarray) -> torch.Tensor:
    """The paper's real-data protocol: the right view warped from the left image and its disparity."""
    from stereocalib.synth.warp import synthesize_right

    right, _valid = synthesize_right(left, torch.from_numpy(np.ascontiguousarray(disparity, dtype=np.float32)))
    return torch.as_tensor(right, dtype=torch.float32)


class StereoDataset(Dataset):
    """A torch Dataset over one published on-disk layout; items are sample dicts (module docstring).

    Subclasses set :attr:`kind` and :attr:`splits` and implement :meth:`_index` (the frames, in a fixed
    sorted order), :meth:`_parse_calib` (one calibration file -> any parsed value, cached per file) and
    :meth:`_rig` (a frame's parsed calibration and image size -> StereoRig). ``synth_right=True`` replaces
    every right image by one synthesised from the left image and its disparity (the layout must have
    disparity).
    """

    kind: ClassVar[str] = ""
    #: Valid ``split`` values; empty when the layout has no splits (``split`` must then be None).
    splits: ClassVar[tuple[str, ...]] = ()
    #: What to tell a user whose root holds nothing of this layout.
    layout: ClassVar[str] = ""

    def __init__(self, root: str | Path, split: str | None = None, synth_right: bool = False) -> None:
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise StereocalibError(f"{self.root}: no such folder; give the root of a {self.kind} dataset")
        if split is not None and split not in self.splits:
            valid = ", ".join(self.splits) if self.splits else "none (leave split unset)"
            raise StereocalibError(f"{self.kind}: unknown split {split!r}; valid splits: {valid}")
        self.split = split
        self.synth_right = bool(synth_right)
        self._calib_cache: dict[Path, Any] = {}
        self.frames: list[Frame] = list(self._index())
        if not self.frames:
            raise StereocalibError(f"{self.root}: no {self.kind} image pairs found; expected {self.layout}")
        if self.synth_right:
            missing = next((f for f in self.frames if f.disparity is None), None)
            if missing is not None:
                raise StereocalibError(
                    f"{missing.left}: no disparity for this frame, so synth_right=True cannot synthesise "
                    "its right view; use a split with disparity or synth_right=False"
                )
        for f in self.frames:
            if f.right is None and not self.synth_right:
                raise StereocalibError(f"{f.left}: no right image; pass synth_right=True to synthesise it")

    # --- per-layout hooks --------------------------------------------------------------------------------
    def _index(self) -> Iterable[Frame]:
        raise NotImplementedError

    def _parse_calib(self, path: Path) -> Any:
        raise NotImplementedError

    def _rig(self, calib: Any, frame: Frame, size: tuple[int, int]) -> StereoRig:
        """The rig from the parsed calibration; ``size`` = (W, H) of the left image."""
        return calib

    def _read_disparity(self, path: Path) -> np.ndarray:
        raise NotImplementedError

    # --- shared ------------------------------------------------------------------------------------------
    def calibration(self, path: Path) -> Any:
        """The parsed calibration file ``path`` (parsed once per dataset object)."""
        if path not in self._calib_cache:
            self._calib_cache[path] = self._parse_calib(path)
        return self._calib_cache[path]

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> dict[str, Any]:
        frame = self.frames[index]
        left = load_image(frame.left)
        h, w = left.shape[1:]
        disparity = None
        if frame.disparity is not None:
            disparity = self._read_disparity(frame.disparity)
            if disparity.shape != (h, w):
                raise StereocalibError(
                    f"{frame.disparity}: disparity is {disparity.shape[1]}x{disparity.shape[0]} but the left "
                    f"image {frame.left.name} is {w}x{h}; use the files of the same release"
                )
        if self.synth_right:
            right = synthesize(left, disparity)
        else:
            right = load_image(frame.right)
            if right.shape != left.shape:
                raise StereocalibError(
                    f"{frame.right}: right image is {right.shape[2]}x{right.shape[1]} but the left image is "
                    f"{w}x{h}; the pair must be rectified at one size"
                )
        rig = self._rig(self.calibration(frame.calib), frame, (w, h))
        u_ref, v_ref, d_ref = reference_pixel(rig, disparity)
        meta = {
            "dataset": self.kind,
            "id": frame.id,
            "frame": frame.id.rsplit("/", 1)[-1],
            "split": self.split,
            "left": str(frame.left),
            "right": None if self.synth_right or frame.right is None else str(frame.right),
            "disparity": None if frame.disparity is None else str(frame.disparity),
            "calib": str(frame.calib),
            "synth_right": self.synth_right,
            **frame.meta,
        }
        return make_sample(left, right, rig, disparity, u_ref, v_ref, d_ref, meta)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(root={str(self.root)!r}, split={self.split!r}, n={len(self)})"
