"""Calibration files: Cityscapes camera JSON (native), KITTI calib text (odometry and raw layouts), OpenCV
FileStorage YAML, COLMAP cameras.txt (with an optional rig_config.json), ROS camera_info YAML and Kalibr
camchain.yaml; Middlebury 2014/2021 ``calib.txt`` is read too (``middlebury``, read only: :data:`READ_FORMATS`).

Each format module offers ``read(path, **kw) -> StereoRig``, ``dumps(rig, **kw) -> str`` and
``write(rig, path, **kw)`` (atomic). This package adds a registry over them that guesses a file's format
from its content, then its extension. Values a format does not hold come back as NaN. The image size, when
a file holds it, travels in ``StereoRig.extra["image_width"]`` / ``["image_height"]`` (pixels).
Format modules load lazily, so ``import stereocalib.io`` does not pull in OpenCV.

Format names (:data:`FORMATS`) map to modules; ``kitti-raw`` is the ``kitti`` module with ``style="raw"``
(``calib_cam_to_cam.txt``). Two formats may be folders: ``ros`` (``left.yaml`` and ``right.yaml``) and
``colmap`` (``cameras.txt`` and ``rig_config.json``); :func:`guess_format` recognises those folders too.
Writing problems (a folder where a file is wanted, a parent that is a file, an unwritable place) are one-line
StereocalibErrors.
"""

from __future__ import annotations

import importlib
import math
import os
import re
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from stereocalib.errors import StereocalibError

if TYPE_CHECKING:  # the CLI reads FORMATS without loading numpy
    from stereocalib.core.camera import StereoRig

FORMATS: tuple[str, ...] = ("cityscapes", "kitti", "opencv", "colmap", "kitti-raw", "ros", "kalibr")
#: Formats :func:`read_calibration` reads: FORMATS and the read-only ones (Middlebury calib.txt).
READ_FORMATS: tuple[str, ...] = (*FORMATS, "middlebury")

#: Format name -> (module name, keyword options its ``dumps``/``write`` get); names not listed are modules.
_ALIASES: dict[str, tuple[str, dict]] = {"kitti-raw": ("kitti", {"style": "raw"})}
_EXTENSIONS = {".json": "cityscapes", ".yml": "opencv", ".yaml": "opencv", ".xml": "opencv"}
_KITTI_ODOMETRY_LINE = re.compile(r"^\s*P[0-3]\s*:", re.MULTILINE)
_KITTI_RAW_LINE = re.compile(r"^\s*P_rect_0[0-3]\s*:", re.MULTILINE)
_ROS_KEYS = (re.compile(r"^camera_matrix\s*:", re.MULTILINE), re.compile(r"^projection_matrix\s*:", re.MULTILINE))
_KALIBR_KEYS = (re.compile(r"^cam0\s*:", re.MULTILINE), re.compile(r"^\s+intrinsics\s*:", re.MULTILINE))
_MIDDLEBURY_KEYS = (re.compile(r"^\s*cam0\s*=\s*\[", re.MULTILINE), re.compile(r"^\s*baseline\s*=", re.MULTILINE))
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


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` atomically to ``path``; a path that cannot be written is a one-line StereocalibError."""
    from stereocalib.atomic import atomic_write_text

    try:
        atomic_write_text(path, text)
    except OSError as e:
        raise StereocalibError(f"{path}: cannot write calibration file ({e.strerror or e})") from None
    except ValueError as e:  # an embedded NUL byte and the like
        raise StereocalibError(f"{path!r}: not a usable file name ({e})") from None


def is_folder_target(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a folder: an existing one, or a name written with a trailing separator."""
    text = os.fspath(path)
    return Path(path).is_dir() or text.endswith(os.sep) or (os.altsep is not None and text.endswith(os.altsep))


def load_yaml(text: str, source: str, *, documents: bool = False):
    """The parsed YAML of a file (a list of its documents with ``documents``); broken YAML is a one-line error."""
    import yaml

    try:
        return list(yaml.safe_load_all(text)) if documents else yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError, OverflowError) as e:
        detail = re.sub(r"\s+", " ", str(e)).strip()
        raise StereocalibError(f"{source}: not valid YAML ({detail})") from None


def number(value, source: str, field: str) -> float:
    """A YAML/JSON number as a float; anything else (a string, a bool, a list) is an error naming the field."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StereocalibError(f"{source}: field '{field}' must be a number, got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:
        raise StereocalibError(f"{source}: field '{field}' is out of range") from None


def numbers(value, source: str, field: str, count: int | None = None) -> list[float]:
    """A YAML/JSON list of numbers; a wrong type or count is an error naming the field."""
    if not isinstance(value, list):
        raise StereocalibError(f"{source}: field '{field}' must be a list of numbers")
    if count is not None and len(value) != count:
        raise StereocalibError(f"{source}: field '{field}' must hold {count} numbers, got {len(value)}")
    return [number(v, source, field) for v in value]


def pixel_count(value, source: str, field: str) -> int:
    """An image size in px: a positive whole number."""
    x = number(value, source, field)
    if not (math.isfinite(x) and x == int(x) and 0 < x <= 1_000_000):
        raise StereocalibError(f"{source}: field '{field}' must be a positive whole number of pixels, got {value!r}")
    return int(x)


def _resolve(format: str, reading: bool = False) -> tuple[ModuleType, dict]:
    valid = READ_FORMATS if reading else FORMATS
    if format not in valid:
        if format in READ_FORMATS:
            raise StereocalibError(f"{format} calibration files are read only; write one of: {', '.join(FORMATS)}")
        raise StereocalibError(f"unknown calibration format {format!r}; valid formats: {', '.join(valid)}")
    name, options = _ALIASES.get(format, (format, {}))
    return importlib.import_module(f"stereocalib.io.{name}"), dict(options)


def _module(format: str) -> ModuleType:
    return _resolve(format, reading=True)[0]


def _guess_folder(path: Path) -> str:
    if (path / "left.yaml").is_file() and (path / "right.yaml").is_file():
        return "ros"
    if (path / "cameras.txt").is_file():
        return "colmap"
    if (path / "calib.txt").is_file() and _MIDDLEBURY_KEYS[0].search(read_text(path / "calib.txt")):
        return "middlebury"  # a Middlebury scene folder
    raise StereocalibError(
        f"{path}: is a folder without a calibration (a ROS folder holds left.yaml and right.yaml, "
        "a COLMAP one cameras.txt, a Middlebury scene calib.txt); give a calibration file"
    )


def guess_format(path: str | os.PathLike, text: str | None = None) -> str:
    """The format of a calibration file (or folder), from its content first, then its extension."""
    if text is None and Path(path).is_dir():
        return _guess_folder(Path(path))
    text = read_text(path) if text is None else text
    head = text.lstrip()
    if head.startswith("%YAML") or head.startswith("<?xml") or (head.startswith("{") and "opencv-matrix" in text):
        return "opencv"  # YAML, XML or JSON FileStorage
    if head.startswith("{"):
        return "cityscapes"
    if all(key.search(text) for key in _ROS_KEYS):
        return "ros"
    if all(key.search(text) for key in _KALIBR_KEYS):
        return "kalibr"
    if _KITTI_ODOMETRY_LINE.search(text):
        return "kitti"
    if _KITTI_RAW_LINE.search(text):
        return "kitti-raw"
    if all(key.search(text) for key in _MIDDLEBURY_KEYS):
        return "middlebury"
    if "# Camera list" in text or _COLMAP_LINE.search(text):
        return "colmap"
    suffix = Path(path).suffix.lower()
    if suffix in _EXTENSIONS:
        return _EXTENSIONS[suffix]
    raise StereocalibError(f"{path}: cannot tell the calibration format; pass one of: {', '.join(READ_FORMATS)}")


def read_calibration(path: str | os.PathLike, format: str | None = None, **kw) -> StereoRig:
    """Read a calibration file (or a ROS/COLMAP folder, a Middlebury scene folder) of ``format`` (one of
    READ_FORMATS; guessed when None)."""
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
    format module's ``dumps`` (e.g. KITTI ``cameras``, ROS ``camera``).
    """
    module, options = _resolve(format)
    return module.dumps(rig, **_size_kw(format, width, height), **{**options, **kw})


def write_calibration(
    rig: StereoRig, path: str | os.PathLike, format: str, *, width: int | None = None, height: int | None = None, **kw
) -> None:
    """Write ``rig`` atomically to ``path`` as a ``format`` calibration file (options as dumps_calibration).

    ``ros`` writes a folder (``left.yaml``, ``right.yaml``), ``colmap`` optionally one (``cameras.txt``,
    ``rig_config.json``); see those modules. A path that cannot be written is a one-line StereocalibError.
    """
    module, options = _resolve(format)
    try:
        module.write(rig, path, **_size_kw(format, width, height), **{**options, **kw})
    except OSError as e:  # formats that write through atomic.py directly (cityscapes)
        raise StereocalibError(f"{path}: cannot write calibration file ({e.strerror or e})") from None


#: Formats a raw rig (two lenses with distortion and their relative pose) is read from and written to.
RAW_FORMATS: tuple[str, ...] = ("opencv", "kalibr")


def read_raw_rig(path: str | os.PathLike):
    """A raw rig (:class:`~stereocalib.core.lens.RawRig`) from an OpenCV stereo file (K1 D1 K2 D2 R T) or a Kalibr
    camchain.yaml, recognised by their content."""
    text = read_text(path)
    format = guess_format(path, text)
    if format not in RAW_FORMATS:
        raise StereocalibError(
            f"{path}: a {format} file holds a rectified rig; a raw rig is read from an OpenCV stereo file (K1 D1 K2 "
            "D2 R T) or a Kalibr camchain.yaml"
        )
    return _module(format).loads_raw(text, str(path))


def write_raw_rig(rig, path: str | os.PathLike, format: str = "opencv") -> None:
    """Write a raw rig atomically as an OpenCV stereo file or a Kalibr camchain.yaml (:data:`RAW_FORMATS`)."""
    if format not in RAW_FORMATS:
        raise StereocalibError(f"a raw rig is written as {' or '.join(RAW_FORMATS)}, not {format}")
    write_text(path, _module(format).dumps_raw(rig))
