"""OpenCV FileStorage YAML (``%YAML:1.0``, ``!!opencv-matrix`` nodes), readable by ``cv2.FileStorage``.

Written keys: ``image_width``/``image_height`` (px, when known); ``camera_matrix`` (K of the rectified left
camera, 3x3) and ``distortion_coefficients`` (1x5 zeros: the rig is rectified); ``R`` (3x3) and ``T`` (3x1)
of the right camera relative to the left as ``cv2.stereoCalibrate`` defines them (X_right = R X_left + T,
OpenCV's optical frame x right, y down, z forward, metres): R = I and T = [-baseline, 0, 0] for a rectified
rig; and the left camera's mount pose in the vehicle frame (docs/design.md section 1) under ``mount_x_m``,
``mount_y_m``, ``mount_z_m``, ``mount_pitch_rad``, ``mount_yaw_rad``, ``mount_roll_rad``. Unknown values are
written as ``.Nan``. Numbers use Python's shortest round-trip repr, so round trips are exact.

Reading goes through ``cv2.FileStorage`` (so OpenCV's XML and JSON files work too) and also accepts the
names of OpenCV's stereo samples: K from ``camera_matrix``, ``K1``, ``M1`` or ``cameraMatrix``; distortion
from ``distortion_coefficients``, ``D1``, ``distCoeffs`` or ``dist_coeffs`` (must be zero); or, when the
rectified projections ``P1`` and ``P2`` of ``cv2.stereoRectify`` are present, those (baseline =
(P1[0,3] - P2[0,3]) / P1[0,0]). T is taken to be in metres. A file without T gives baseline NaN; one
without the mount keys gives a NaN pose.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from stereocalib.atomic import atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, read_text

MOUNT_KEYS = {
    "mount_x_m": "tx",
    "mount_y_m": "ty",
    "mount_z_m": "tz",
    "mount_pitch_rad": "pitch",
    "mount_yaw_rad": "yaw",
    "mount_roll_rad": "roll",
}
K_KEYS = ("camera_matrix", "K1", "M1", "cameraMatrix")
DISTORTION_KEYS = ("distortion_coefficients", "D1", "distCoeffs", "dist_coeffs")
_RECTIFIED_TOLERANCE = 1e-9


def _number(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return ".Nan"
    if math.isinf(x):
        return ".Inf" if x > 0 else "-.Inf"
    return repr(x)


def _matrix(name: str, m: np.ndarray) -> str:
    data = ", ".join(_number(x) for x in np.asarray(m, dtype=np.float64).ravel())
    rows, cols = m.shape
    return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]\n"


def dumps(rig: StereoRig, width: int | None = None, height: int | None = None) -> str:
    """The rig as OpenCV FileStorage YAML text (layout in the module doc)."""
    width, height = image_size(rig, width, height)
    parts = [
        "%YAML:1.0\n---\n",
        "# stereocalib rectified stereo rig. camera_matrix: left camera. R, T: right camera relative to the\n"
        "# left (X_right = R X_left + T), optical frame x right, y down, z forward, metres.\n",
    ]
    if width is not None:
        parts.append(f"image_width: {width}\n")
    if height is not None:
        parts.append(f"image_height: {height}\n")
    parts += [
        _matrix("camera_matrix", rig.intrinsic_matrix()),
        _matrix("distortion_coefficients", np.zeros((1, 5))),
        _matrix("R", np.eye(3)),
        _matrix("T", np.array([[-rig.baseline], [0.0], [0.0]])),
        "# Mount pose of the left camera in the vehicle frame (x forward, y left, z up), metres and radians;\n"
        "# vehicle-from-camera rotation Rz(yaw) Ry(pitch) Rx(roll), positive pitch tilts the axis down.\n",
    ]
    parts += [f"{key}: {_number(getattr(rig, name))}\n" for key, name in MOUNT_KEYS.items()]
    return "".join(parts)


def write(rig: StereoRig, path: str | os.PathLike, **kw) -> None:
    """Write ``rig`` atomically as OpenCV YAML (options as :func:`dumps`)."""
    atomic_write_text(Path(path), dumps(rig, **kw))


def _open(text: str, source: str):
    import cv2

    try:
        return cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as e:
        error = e.__cause__ if isinstance(e, SystemError) and e.__cause__ is not None else e
        detail = re.sub(r"\s+", " ", str(error).split("error:", 1)[-1]).strip()
        raise StereocalibError(f"{source}: not an OpenCV FileStorage file ({detail})") from None


def _mat(fs, names: tuple[str, ...], shape: tuple[int, int] | None, source: str) -> np.ndarray | None:
    import cv2

    for name in names:
        node = fs.getNode(name)
        if node.empty():
            continue
        try:
            m = node.mat() if node.isMap() else None
        except cv2.error:
            m = None
        if m is None:
            raise StereocalibError(f"{source}: field '{name}' is not an !!opencv-matrix")
        m = np.asarray(m, dtype=np.float64)
        if shape is not None and m.size == shape[0] * shape[1]:
            m = m.reshape(shape)
        if shape is not None and m.shape != shape:
            raise StereocalibError(f"{source}: field '{name}' must be {shape[0]}x{shape[1]}, got {m.shape}")
        return m
    return None


def _scalar(fs, name: str, source: str) -> float:
    node = fs.getNode(name)
    if node.empty():
        return math.nan
    if not (node.isReal() or node.isInt()):
        raise StereocalibError(f"{source}: field '{name}' must be a number")
    return float(node.real())


def _rectified_projections(p1: np.ndarray, p2: np.ndarray, source: str) -> dict[str, float]:
    same = np.allclose(p1[:, :3], p2[:, :3], rtol=_RECTIFIED_TOLERANCE, atol=0.0)
    if not same or p2[1, 3] != 0 or p2[2, 3] != 0:
        raise StereocalibError(
            f"{source}: fields 'P1' and 'P2' are not a horizontal rectified pair with one K "
            "(rectify with cv2.stereoRectify(..., flags=cv2.CALIB_ZERO_DISPARITY))"
        )
    fx = p1[0, 0]
    return {"fx": fx, "fy": p1[1, 1], "u0": p1[0, 2], "v0": p1[1, 2], "baseline": (p1[0, 3] - p2[0, 3]) / fx}


def _intrinsics_and_pair(fs, source: str) -> dict[str, float]:
    k = _mat(fs, K_KEYS, (3, 3), source)
    if k is None:
        raise StereocalibError(f"{source}: missing field 'camera_matrix' (or K1, M1, or P1 and P2)")
    distortion = _mat(fs, DISTORTION_KEYS, None, source)
    if distortion is not None and np.any(distortion != 0):
        raise StereocalibError(
            f"{source}: field 'distortion_coefficients' is non-zero: the rig must be rectified "
            "(rectify with cv2.stereoRectify and pass P1/P2)"
        )
    r = _mat(fs, ("R",), (3, 3), source)
    if r is not None and not np.allclose(r, np.eye(3), rtol=0.0, atol=_RECTIFIED_TOLERANCE):
        raise StereocalibError(f"{source}: field 'R' is not the identity: the rig is not rectified")
    t = _mat(fs, ("T",), (3, 1), source)
    if t is not None and (t[1, 0] != 0 or t[2, 0] != 0):
        raise StereocalibError(f"{source}: field 'T' must be [-baseline, 0, 0] for a rectified rig")
    baseline = math.nan if t is None else -t[0, 0]
    return {"fx": k[0, 0], "fy": k[1, 1], "u0": k[0, 2], "v0": k[1, 2], "baseline": baseline}


def loads(text: str, source: str = "OpenCV YAML") -> StereoRig:
    """Parse OpenCV FileStorage text (YAML, XML or JSON) into a StereoRig (keys in the module doc)."""
    fs = _open(text, source)
    try:
        p1 = _mat(fs, ("P1",), (3, 4), source)
        p2 = _mat(fs, ("P2",), (3, 4), source)
        if p1 is not None and p2 is not None:
            values = _rectified_projections(p1, p2, source)
        else:
            values = _intrinsics_and_pair(fs, source)
        values.update({name: _scalar(fs, key, source) for key, name in MOUNT_KEYS.items()})
        extra = {}
        for key in ("image_width", "image_height"):
            value = _scalar(fs, key, source)
            if not math.isnan(value):
                extra[key] = int(value)
    finally:
        fs.release()
    return StereoRig(**values, extra=extra)


def read(path: str | os.PathLike) -> StereoRig:
    """Read an OpenCV FileStorage calibration file."""
    return loads(read_text(path), str(path))
