"""ROS camera_info YAML in the layout of ``camera_calibration_parsers``: one file per camera, ``left.yaml`` and
``right.yaml``.

Each file holds ``image_width``, ``image_height`` (px), ``camera_name``, ``camera_matrix`` {rows: 3, cols: 3,
data}, ``distortion_model`` "plumb_bob", ``distortion_coefficients`` {rows: 1, cols: 5, data}, ``rectification_matrix``
{3x3} and ``projection_matrix`` {3x4}, row-major. ROS uses OpenCV's optical frame (x right, y down, z forward)
and puts pixel centres at integer coordinates, as we do. The rig is rectified, so both cameras get K = the rig's
K, zero distortion, rectification identity, and P_left = [K | 0], P_right = [K | (-fx baseline, 0, 0)^T]:
ROS's ``Tx = -fx * B`` (``image_geometry.StereoCameraModel`` reads B = -P_right[0,3] / P_right[0,0]).
Written with ``yaml.safe_dump``; numbers use Python's shortest round-trip repr.

Write: ``write(rig, DIR)`` writes ``DIR/right.yaml`` then ``DIR/left.yaml``, each atomically. DIR is a folder
when it exists as one, ends in a path separator or has no suffix (``out/ros``). A file name with "left" or
"right" in it (``left.yaml``) writes that file and its sibling (``right.yaml``). Any other file name
(``calib.yaml``, ``calib.ros``) gets one file with both cameras as a two-document YAML stream (left, then
right): the text :func:`dumps` gives, what ``stereocalib predict --format ros`` prints, which
``yaml.safe_load_all`` and :func:`read` read (ROS itself wants the two files).

Read: a folder (its left.yaml and right.yaml), ``left.yaml`` or ``right.yaml`` (with its sibling), or a
two-document stream. The intrinsics come from the left projection_matrix (the rectified camera; the raw
camera_matrix and distortion are not used), the baseline = (P_left[0,3] - P_right[0,3]) / fx; both
projections must share K and P_right[1:,3] must be 0 (a horizontal rectified pair). A lone camera file gives
baseline NaN. ROS has no mount pose: NaN.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import STEREO
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, load_yaml, number, pixel_count, read_text, write_text

LEFT_FILE, RIGHT_FILE = "left.yaml", "right.yaml"
CAMERAS = ("left", "right")
DISTORTION_MODEL = "plumb_bob"
_K_TOLERANCE = 1e-9  # relative


def _matrix(m: np.ndarray) -> dict:
    rows, cols = m.shape
    return {"rows": rows, "cols": cols, "data": [float(x) for x in m.ravel()]}


def projection(rig: StereoRig, camera: str) -> np.ndarray:
    """P (3x4) of the ``camera`` ("left" or "right") as written: [K | 0], or [K | (-fx baseline, 0, 0)^T]."""
    p = np.hstack([rig.intrinsic_matrix(), np.zeros((3, 1))])
    if camera == "right":
        p[0, 3] = -rig.fx * rig.baseline
    return p


def camera_info(
    rig: StereoRig, camera: str, width: int | None = None, height: int | None = None, camera_name: str | None = None
) -> dict:
    """The camera_info dict of the ``camera`` ("left" or "right") of ``rig`` (layout in the module doc)."""
    if camera not in CAMERAS:
        raise StereocalibError(f"unknown ROS camera {camera!r}; valid cameras: {', '.join(CAMERAS)}")
    width, height = image_size(rig, width, height)
    if width is None or height is None:
        raise StereocalibError("writing a ROS camera_info YAML needs the image size: pass width and height")
    missing = [k for k in STEREO if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write a ROS camera_info YAML: unknown {', '.join(missing)}")
    return {
        "image_width": int(width),
        "image_height": int(height),
        "camera_name": camera if camera_name is None else f"{camera_name}/{camera}",
        "camera_matrix": _matrix(rig.intrinsic_matrix()),
        "distortion_model": DISTORTION_MODEL,
        "distortion_coefficients": _matrix(np.zeros((1, 5))),
        "rectification_matrix": _matrix(np.eye(3)),
        "projection_matrix": _matrix(projection(rig, camera)),
    }


def _dump(data, documents: bool = False) -> str:
    import yaml

    options = {"sort_keys": False, "default_flow_style": None, "allow_unicode": True}
    return yaml.safe_dump_all(data, **options) if documents else yaml.safe_dump(data, **options)


def dumps(
    rig: StereoRig,
    width: int | None = None,
    height: int | None = None,
    camera: str | None = None,
    camera_name: str | None = None,
) -> str:
    """The YAML of one ``camera`` ("left", "right"), or with ``camera=None`` both as a two-document stream.

    ``camera_name`` (default none) prefixes the cameras' ``camera_name`` ("NAME/left", "NAME/right").
    """
    if camera is not None:
        return _dump(camera_info(rig, camera, width, height, camera_name))
    return _dump([camera_info(rig, c, width, height, camera_name) for c in CAMERAS], documents=True)


def _sibling(path: Path) -> tuple[Path, Path] | None:
    """(left, right) files for a path named like left.yaml / right.yaml, else None."""
    name = path.name
    if "left" in name:
        return path, path.with_name(name.replace("left", "right", 1))
    if "right" in name:
        return path.with_name(name.replace("right", "left", 1)), path
    return None


def targets(path: str | os.PathLike) -> tuple[Path, Path] | Path:
    """Where :func:`write` puts the cameras: (left, right) files, or one file for the two-document stream."""
    text_path = os.fspath(path)
    path = Path(path)
    folder = path.is_dir() or text_path.endswith(("/", os.sep)) or not path.suffix
    if folder:
        return path / LEFT_FILE, path / RIGHT_FILE
    return _sibling(path) or path


def write(
    rig: StereoRig,
    path: str | os.PathLike,
    width: int | None = None,
    height: int | None = None,
    camera_name: str | None = None,
) -> None:
    """Write ``rig`` as ROS camera_info YAML: a folder with left.yaml and right.yaml (module doc), atomically."""
    where = targets(path)
    if isinstance(where, Path):
        write_text(where, dumps(rig, width, height, camera_name=camera_name))
        return
    left, right = where
    texts = {c: dumps(rig, width, height, camera=c, camera_name=camera_name) for c in CAMERAS}
    write_text(right, texts["right"])
    write_text(left, texts["left"])  # last: a folder with left.yaml is complete


def _field(doc: dict, key: str, source: str):
    if key not in doc:
        raise StereocalibError(f"{source}: missing field '{key}' (not a ROS camera_info YAML?)")
    return doc[key]


def _read_matrix(doc: dict, key: str, shape: tuple[int, int], source: str) -> np.ndarray:
    block = _field(doc, key, source)
    if not isinstance(block, dict) or "data" not in block:
        raise StereocalibError(f"{source}: field '{key}' must be a mapping with rows, cols and data")
    data = block["data"]
    if not isinstance(data, list) or len(data) != shape[0] * shape[1]:
        size = len(data) if isinstance(data, list) else type(data).__name__
        raise StereocalibError(f"{source}: field '{key}.data' must hold {shape[0] * shape[1]} numbers, got {size}")
    for name, expected in zip(("rows", "cols"), shape):
        if name in block and (isinstance(block[name], bool) or block[name] != expected):
            raise StereocalibError(f"{source}: field '{key}.{name}' must be {expected}, got {block[name]!r}")
    return np.array([number(v, source, f"{key}.data") for v in data]).reshape(shape)


def _projection(doc: dict, source: str) -> np.ndarray:
    p = _read_matrix(doc, "projection_matrix", (3, 4), source)
    shape_ok = p[0, 1] == 0 and p[1, 0] == 0 and np.array_equal(p[2, :3], [0.0, 0.0, 1.0])
    if not (shape_ok and np.isfinite(p).all() and p[0, 0] > 0 and p[1, 1] > 0):
        raise StereocalibError(
            f"{source}: field 'projection_matrix' is not a rectified projection K [I | t] "
            "(expected fx > 0, fy > 0, zero skew, last row 0 0 1 t_z)"
        )
    return p


def _document(data, source: str) -> dict:
    if not isinstance(data, dict):
        raise StereocalibError(f"{source}: not a ROS camera_info YAML (expected a mapping with projection_matrix)")
    return data


def from_docs(left: dict, right: dict | None, source: str = "ROS camera_info", right_source: str = "") -> StereoRig:
    """The rig of a left (and right) camera_info dict (module doc)."""
    right_source = right_source or source
    pl = _projection(_document(left, source), source)
    extra = {}
    for key in ("image_width", "image_height"):
        if key in left:
            extra[key] = pixel_count(left[key], source, key)
    fx, fy, u0, v0 = pl[0, 0], pl[1, 1], pl[0, 2], pl[1, 2]
    baseline = math.nan
    if right is not None:
        pr = _projection(_document(right, right_source), right_source)
        if not np.allclose(pl[:, :3], pr[:, :3], rtol=_K_TOLERANCE, atol=0.0):
            raise StereocalibError(
                f"{right_source}: field 'projection_matrix' has another K than the left camera's (not a rectified pair)"
            )
        if pr[1, 3] != 0 or pr[2, 3] != 0:
            raise StereocalibError(
                f"{right_source}: field 'projection_matrix' must be [K | (-fx baseline, 0, 0)] (a horizontal pair)"
            )
        baseline = (pl[0, 3] - pr[0, 3]) / fx
    return StereoRig(fx=fx, fy=fy, u0=u0, v0=v0, baseline=baseline, extra=extra)


def loads(text: str, source: str = "ROS camera_info") -> StereoRig:
    """Parse one camera_info YAML (baseline NaN) or a two-document stream (left, right)."""
    docs = [d for d in load_yaml(text, source, documents=True) if d is not None]
    if len(docs) == 1:
        return from_docs(docs[0], None, source)
    if len(docs) == 2:
        return from_docs(docs[0], docs[1], f"{source} (left)", f"{source} (right)")
    raise StereocalibError(f"{source}: expected one or two camera_info YAML documents, got {len(docs)}")


def _single(path: Path) -> dict:
    docs = [d for d in load_yaml(read_text(path), str(path), documents=True) if d is not None]
    if len(docs) != 1:
        raise StereocalibError(f"{path}: expected one camera_info YAML document, got {len(docs)}")
    return docs[0]


def read(path: str | os.PathLike) -> StereoRig:
    """Read a ROS calibration: a folder with left.yaml and right.yaml, one of those files, or a stream."""
    path = Path(path)
    if path.is_dir():
        left, right = path / LEFT_FILE, path / RIGHT_FILE
        for file in (left, right):
            if not file.is_file():
                raise StereocalibError(f"{path}: no {file.name} in the folder (a ROS calibration folder holds "
                                       f"{LEFT_FILE} and {RIGHT_FILE})")  # fmt: skip
        return from_docs(_single(left), _single(right), str(left), str(right))
    pair = _sibling(path)
    if pair is not None and pair[0].is_file() and pair[1].is_file():
        left, right = pair
        return from_docs(_single(left), _single(right), str(left), str(right))
    return loads(read_text(path), str(path))
