"""Middlebury stereo 2014/2021 (and MiddEval3) ``calib.txt``: read only (``--calib``; not one of FORMATS).

Lines ``NAME=VALUE``: ``cam0=[f 0 cx0; 0 f cy; 0 0 1]``, ``cam1=[f 0 cx1; 0 f cy; 0 0 1]``, ``doffs`` (= cx1 - cx0,
px), ``baseline`` (mm), ``width``, ``height`` (px), optional ``ndisp``; other lines (``vmin``, ``isint``, ...) are
ignored. The rig is the left camera ``cam0``: fx, fy, u0, v0 from its matrix (Middlebury, like us, puts pixel
centres at integer coordinates; u0 may lie outside the image: the 2021 images are crops), the baseline converted
to metres, no mount pose (NaN).

The right camera's principal point is offset by ``doffs`` px: Middlebury's depth is f b / (d + doffs). The rig has
no field for it, so it travels in ``extra["doffs_px"]`` (with ``image_width``, ``image_height`` and ``ndisp``);
``stereocalib predict --calib calib.txt`` applies it (:func:`stereocalib.core.images.equalised_principal_points`).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError
from stereocalib.io import read_text

_MATRIX = re.compile(r"\[([^\]]*)\]")
REQUIRED = ("cam0", "cam1", "doffs", "baseline", "width", "height")


@dataclass(frozen=True)
class MiddleburyCalib:
    """One ``calib.txt``: the left camera's rig, doffs [px], the image size it describes [px], and ndisp."""

    rig: StereoRig
    doffs: float
    width: int
    height: int
    ndisp: int | None


def _matrix(text: str, source: str, key: str) -> np.ndarray:
    m = _MATRIX.search(text)
    try:
        values = [float(x) for x in m.group(1).replace(";", " ").split()] if m else []
    except ValueError:
        values = []
    if len(values) != 9 or not all(math.isfinite(v) for v in values):
        raise StereocalibError(f"{source}: '{key}' is not a 3x3 matrix '[f 0 cx; 0 f cy; 0 0 1]'")
    k = np.array(values).reshape(3, 3)
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise StereocalibError(f"{source}: '{key}' has a focal length <= 0; expected '[f 0 cx; 0 f cy; 0 0 1]'")
    return k


def _number(value: str, source: str, key: str, count: bool = False) -> float:
    """A field's finite number; with ``count``, a whole number of pixels (1 to 1,000,000). One-line errors."""
    kind = "a whole number" if count else "a number"
    try:
        x = int(value) if count else float(value)
    except ValueError:
        raise StereocalibError(f"{source}: field '{key}' must be {kind}, got {value[:20]!r}") from None
    if not math.isfinite(x):
        raise StereocalibError(f"{source}: field '{key}' must be a finite number, got {value[:20]!r}")
    if count and not 0 < x <= 1_000_000:
        raise StereocalibError(f"{source}: field '{key}' must be a positive number of pixels, got {x}")
    return x


def loads_calib(text: str, source: str = "calib.txt") -> MiddleburyCalib:
    """Parse the text of a Middlebury ``calib.txt`` (module doc)."""
    fields = {}
    for line in text.splitlines():
        key, sep, value = line.partition("=")
        if sep:
            fields[key.strip()] = value.strip()
    missing = [k for k in REQUIRED if k not in fields]
    if missing:
        raise StereocalibError(f"{source}: missing {', '.join(missing)} (not a Middlebury 2014/2021 calib.txt?)")
    cam0 = _matrix(fields["cam0"], source, "cam0")
    _matrix(fields["cam1"], source, "cam1")
    doffs = _number(fields["doffs"], source, "doffs")
    baseline_mm = _number(fields["baseline"], source, "baseline")
    if baseline_mm <= 0:
        raise StereocalibError(f"{source}: field 'baseline' must be > 0 (mm), got {fields['baseline']}")
    width, height = (int(_number(fields[k], source, k, count=True)) for k in ("width", "height"))
    ndisp = int(_number(fields["ndisp"], source, "ndisp", count=True)) if "ndisp" in fields else None
    extra = {"image_width": width, "image_height": height, "doffs_px": doffs}
    if ndisp is not None:
        extra["ndisp"] = ndisp
    rig = StereoRig(
        fx=cam0[0, 0], fy=cam0[1, 1], u0=cam0[0, 2], v0=cam0[1, 2], baseline=baseline_mm / 1000.0, extra=extra
    )
    return MiddleburyCalib(rig=rig, doffs=doffs, width=width, height=height, ndisp=ndisp)


def read_calib(path: str | os.PathLike) -> MiddleburyCalib:
    """Read a Middlebury ``calib.txt`` file (module doc)."""
    return loads_calib(read_text(path), str(path))


def loads(text: str, source: str = "calib.txt") -> StereoRig:
    """The rig of a calib.txt text (doffs and the image size in ``extra``)."""
    return loads_calib(text, source).rig


def read(path: str | os.PathLike) -> StereoRig:
    """The rig of a Middlebury ``calib.txt`` (or of a scene folder holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "calib.txt"
    return read_calib(path).rig
