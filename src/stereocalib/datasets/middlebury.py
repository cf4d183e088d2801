"""Middlebury stereo 2014 and 2021: ``<scene>/im0.png``, ``im1.png``, ``calib.txt``, optional ``disp0.pfm``.

Also MiddEval3 (``trainingQ/<scene>/``, ground truth named ``disp0GT.pfm``).

``calib.txt`` lines ``cam0=[f 0 cx0; 0 f cy; 0 0 1]``, ``cam1=[f 0 cx1; ...]``, ``doffs`` (= cx1 - cx0, px),
``baseline`` (mm), ``width``, ``height``, ``ndisp``, ... (parsed by :mod:`stereocalib.io.middlebury`, which
``--calib`` uses too). The rig is the left camera ``cam0``: fx, fy, u0, v0 from its matrix (u0 may lie outside the
image: the 2021 images are crops), baseline converted to metres; no mount pose (tx .. roll NaN). ``root`` is one
scene folder or a folder of scene folders.

Disparity convention: Middlebury's ``disp0.pfm`` holds d with x_right = x_left - d, and depth = f b / (d +
doffs). Our disparity is d + doffs, so that depth = fx * baseline / disparity holds as everywhere in the
project (docs/design.md section 1); ``meta['doffs']`` keeps doffs. The images themselves are as published: the
right image's principal point is u0 + doffs.

PFM: header ``Pf`` (grey) or ``PF`` (colour), ``W H``, scale (negative: little-endian, positive:
big-endian), then float32 rows from the bottom of the image to the top; inf marks unknown disparity.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stereocalib.core.camera import StereoRig
from stereocalib.datasets.base import Frame, StereoDataset, reference_pixel, synthesize
from stereocalib.datasets.sample import make_sample
from stereocalib.errors import StereocalibError
from stereocalib.io.middlebury import MiddleburyCalib, read_calib

_PFM_HEADER = re.compile(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s")
#: Ground-truth disparity of im0: 2014/2021 scenes, then MiddEval3.
DISPARITY_NAMES = ("disp0.pfm", "disp0GT.pfm")

#: ``skimage.data.stereo_motorcycle()``: Middlebury 2014 Motorcycle at quarter size, from its docstring.
MOTORCYCLE = {"fx": 994.978, "u0": 311.193, "v0": 254.877, "doffs": 31.086, "baseline_mm": 193.001}


def read_pfm(path: Path) -> np.ndarray:
    """A PFM file as float32, rows top to bottom: (H, W) for ``Pf``, (H, W, 3) for ``PF``."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise StereocalibError(f"{path}: PFM file not found") from None
    m = _PFM_HEADER.match(raw)
    if m is None:
        raise StereocalibError(f"{path}: not a PFM file (expected a 'Pf' or 'PF' header); re-extract it")
    channels = 3 if m.group(1) == b"PF" else 1
    width, height, scale = int(m.group(2)), int(m.group(3)), float(m.group(4))
    count = width * height * channels
    data = np.frombuffer(raw, dtype="<f4" if scale < 0 else ">f4", count=-1, offset=m.end())
    if data.size < count:
        raise StereocalibError(f"{path}: PFM data truncated ({data.size} of {count} values); re-extract it")
    image = data[:count].reshape(height, width, channels)[::-1].astype(np.float32)
    return image[..., 0] if channels == 1 else image


def read_disparity(path: Path, doffs: float) -> np.ndarray:
    """``disp0.pfm`` in our convention: d + doffs [px], NaN where unknown (inf in the file)."""
    d = read_pfm(path)
    if d.ndim != 2:
        raise StereocalibError(f"{path}: expected a grey ('Pf') disparity PFM, got 3 channels")
    return np.where(np.isfinite(d), d + np.float32(doffs), np.nan).astype(np.float32)


class Middlebury(StereoDataset):
    """Middlebury 2014/2021/MiddEval3 scenes (no splits); ``disparity`` from ``disp0.pfm`` (or MiddEval3's
    ``disp0GT.pfm``) when present, else None."""

    kind = "middlebury"
    layout = "<scene>/im0.png, im1.png and calib.txt (root = one scene or a folder of scenes)"

    def _index(self) -> Iterable[Frame]:
        scenes = (
            [self.root]
            if (self.root / "calib.txt").is_file()
            else sorted(p for p in self.root.iterdir() if (p / "calib.txt").is_file())
        )
        for scene in scenes:
            calib = scene / "calib.txt"
            self.calibration(calib)  # a broken calib.txt fails now
            left, right = scene / "im0.png", scene / "im1.png"
            disp = next((p for p in (scene / n for n in DISPARITY_NAMES) if p.is_file()), None)
            for image in (left, right):
                if not image.is_file():
                    raise StereocalibError(f"{image}: missing (a Middlebury scene needs im0.png and im1.png)")
            yield Frame(
                id=scene.name,
                left=left,
                right=right,
                disparity=disp,
                calib=calib,
                meta={"scene": scene.name, "doffs": self.calibration(calib).doffs},
            )

    def _parse_calib(self, path: Path) -> MiddleburyCalib:
        return read_calib(path)

    def _rig(self, calib: MiddleburyCalib, frame: Frame, size: tuple[int, int]) -> StereoRig:
        if size != (calib.width, calib.height):
            raise StereocalibError(
                f"{frame.calib}: describes {calib.width}x{calib.height} images but {frame.left.name} is "
                f"{size[0]}x{size[1]}; use the calib.txt that came with these images"
            )
        return calib.rig

    def _read_disparity(self, path: Path) -> np.ndarray:
        return read_disparity(path, self.calibration(path.parent / "calib.txt").doffs)


def middlebury_motorcycle(synth_right: bool = False) -> dict[str, Any]:
    """The Middlebury 2014 Motorcycle pair bundled in scikit-image (741x500), as one sample dict.

    Calibration from the ``skimage.data.stereo_motorcycle`` docstring (valid for its quarter-size images):
    fx = fy = 994.978 px, u0 = 311.193, v0 = 254.877 px, doffs = 31.086 px, baseline 193.001 mm. skimage
    returns Middlebury's raw disparity (x_right = x_left - d; unknown = inf, not NaN as its docstring says);
    the sample's disparity is d + doffs (module docstring), NaN where unknown. Needs scikit-image.
    """
    try:
        from skimage.data import stereo_motorcycle
    except ImportError:
        raise StereocalibError("middlebury_motorcycle needs scikit-image: pip install scikit-image") from None
    left, right, raw = stereo_motorcycle()
    c = MOTORCYCLE
    rig = StereoRig(fx=c["fx"], fy=c["fx"], u0=c["u0"], v0=c["v0"], baseline=c["baseline_mm"] / 1000.0)
    disparity = np.where(np.isfinite(raw), raw + np.float32(c["doffs"]), np.nan).astype(np.float32)
    left_t = torch.from_numpy(left).permute(2, 0, 1).float() / 255.0
    right_t = synthesize(left_t, disparity) if synth_right else right
    meta = {
        "dataset": "middlebury-motorcycle",
        "id": "Motorcycle",
        "frame": "Motorcycle",
        "split": None,
        "left": "skimage.data.stereo_motorcycle",
        "right": None if synth_right else "skimage.data.stereo_motorcycle",
        "disparity": "skimage.data.stereo_motorcycle",
        "calib": "skimage.data.stereo_motorcycle docstring",
        "synth_right": synth_right,
        "scene": "Motorcycle",
        "doffs": c["doffs"],
    }
    return make_sample(left_t, right_t, rig, disparity, *reference_pixel(rig, disparity), meta=meta)
