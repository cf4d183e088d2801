"""Calibration files: Cityscapes camera JSON (native), KITTI calib text, OpenCV YAML, COLMAP cameras.txt.

Each format module offers ``read(path, **kw) -> StereoRig``, ``dumps(rig, **kw) -> str`` and
``write(rig, path, **kw)`` (atomic). This package adds a registry over them that guesses a file's format
from its content, then its extension. Values a format does not hold come back as NaN. The image size, when
a file holds it, travels in ``StereoRig.extra["image_width"]`` / ``["image_height"]`` (pixels).
Format modules load lazily, so ``import stereocalib.io`` does not pull in OpenCV.
"""

from __future__ import annotations

import importlib
import os
import re
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from stereocalib.errors import StereocalibError

if TYPE_CHECKING:  # the CLI reads FORMATS without loading numpy
    from stereocalib.core.camera import StereoRig

FORMATS: tuple[str, ...] = ("cityscapes", "kitti", "opencv", "colmap")

_EXTENSIONS = {".json": "cityscapes", ".yml": "opencv", ".yaml": "opencv", ".xml": "opencv"}
_KITTI_LINE = re.compile(r"^\s*(P[0-3]|P_rect_0[0-3])\s*:", re.MULTILINE)
_COLMAP_LINE = re.compile(r"^\s*\d+\s+[A-Z_]+\s+\d+\s+\d+(\s+\S+)+\s*$", re.MULTILINE)


def read_text(path: str | os.PathLike) -> str:
    """A calibration file's text; a missing or unreadable file is a one-line StereocalibError."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StereocalibError(f"{path}: no such calibration file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise StereocalibError(f"{path}: cannot read calibration file ({e})") from None


def parse_numbers(tokens: list[str], source: str, field: str, count: int | None = None) -> list[float]:
    """Parse the numbers of one field; a bad token or a wrong count is an error naming file and field."""
    try:
        values = [float(t) for t in tokens]
    except ValueError as e:
        raise StereocalibError(f"{source}: field '{field}' holds a non-number ({e})") from None
    if count is not None and len(values) != count:
        raise StereocalibError(f"{source}: field '{field}' must hold {count} numbers, got {len(values)}")
    return values


def image_size(rig: StereoRig, width: int | None, height: int | None) -> tuple[int | None, int | None]:
    """(width, height) in px: the arguments where given, else ``rig.extra``'s, else None."""
    width = rig.extra.get("image_width") if width is None else width
    height = rig.extra.get("image_height") if height is None else height
    return (None if width is None else int(width)), (None if height is None else int(height))


def _module(format: str) -> ModuleType:
    if format not in FORMATS:
        raise StereocalibError(f"unknown calibration format {format!r}; valid formats: {', '.join(FORMATS)}")
    return importlib.import_module(f"stereocalib.io.{format}")


def guess_format(path: str | os.PathLike, text: str | None = None) -> str:
    """The format of a calibration file, from its content first, then its extension."""
    text = read_text(path) if text is None else text
    head = text.lstrip()
    if head.startswith("%YAML") or head.startswith("<?xml") or (head.startswith("{") and "opencv-matrix" in text):
        return "opencv"  # YAML, XML or JSON FileStorage
    if head.startswith("{"):
        return "cityscapes"
    if _KITTI_LINE.search(text):
        return "kitti"
    if "# Camera list" in text or _COLMAP_LINE.search(text):
        return "colmap"
    suffix = Path(path).suffix.lower()
    if suffix in _EXTENSIONS:
        return _EXTENSIONS[suffix]
    raise StereocalibError(f"{path}: cannot tell the calibration format; pass one of: {', '.join(FORMATS)}")


def read_calibration(path: str | os.PathLike, format: str | None = None, **kw) -> StereoRig:
    """Read a calibration file of ``format`` (one of FORMATS; guessed when None) into a StereoRig."""
    if format is None:
        format = guess_format(path)
    return _module(format).read(path, **kw)


def _size_kw(format: str, width: int | None, height: int | None) -> dict:
    # Cityscapes camera JSON has no image-size field; every other format stores it.
    return {} if format == "cityscapes" else {"width": width, "height": height}


def dumps_calibration(rig: StereoRig, format: str, *, width: int | None = None, height: int | None = None, **kw) -> str:
    """The text of ``rig`` as a ``format`` calibration file.

    ``width``/``height`` (px; default ``rig.extra["image_width"/"image_height"]``) are stored by the formats
    that hold an image size (KITTI raw, OpenCV, COLMAP, which requires it); other keyword options go to the
    format module's ``dumps`` (e.g. KITTI ``style``, ``cameras``).
    """
    return _module(format).dumps(rig, **_size_kw(format, width, height), **kw)


def write_calibration(
    rig: StereoRig, path: str | os.PathLike, format: str, *, width: int | None = None, height: int | None = None, **kw
) -> None:
    """Write ``rig`` atomically to ``path`` as a ``format`` calibration file (options as dumps_calibration)."""
    _module(format).write(rig, path, **_size_kw(format, width, height), **kw)
