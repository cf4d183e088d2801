"""OpenCV FileStorage YAML, written and read by ``cv2.FileStorage``.

Written (by ``cv2.FileStorage`` itself, through a memory buffer, then atomically to the file) for the rectified
pair, in the names ``cv2.stereoCalibrate`` and ``cv2.stereoRectify`` use (OpenCV's optical frame x right, y down,
z forward; metres; pixel centres at integer coordinates, as here):

- ``image_width``, ``image_height`` (px, when known);
- ``K1`` = ``K2`` (K of the rectified left camera, 3x3), ``D1`` = ``D2`` (1x5 zeros: the rig is rectified);
- ``R`` (3x3) and ``T`` (3x1) of the right camera relative to the left (X_right = R X_left + T): R = I and
  T = [-baseline, 0, 0];
- ``R1`` = ``R2`` = I, ``P1`` = [K | 0], ``P2`` = [K | (-fx baseline, 0, 0)^T] and the 4x4 reprojection matrix
  ``Q`` = [[1, 0, 0, -u0], [0, fx/fy, 0, -v0 fx/fy], [0, 0, 0, fx], [0, 0, 1/baseline, 0]], so that
  ``cv2.reprojectImageTo3D`` gives depth fx baseline / d. With square pixels (fx = fy) these are what
  ``cv2.stereoRectify(K1, D1, K2, D2, (w, h), R, T)`` returns (it gives a square-pixel camera fy, fy, so for
  fx != fy it describes another, resampled camera; then P1 and Q here stay those of the rig itself);
- ``camera_matrix`` and ``distortion_coefficients`` (= K1, D1: the names of the files written before);
- the left camera's mount pose in the vehicle frame (docs/design.md section 1) under ``mount_x_m``,
  ``mount_y_m``, ``mount_z_m``, ``mount_pitch_rad``, ``mount_yaw_rad``, ``mount_roll_rad``.

Unknown values are ``.Nan``. OpenCV writes doubles with 17 significant digits, so round trips are exact.

Reading goes through ``cv2.FileStorage`` (so OpenCV's XML and JSON files work too) and also accepts the
names of OpenCV's stereo samples: K from ``camera_matrix``, ``K1``, ``M1`` or ``cameraMatrix``; distortion
from ``distortion_coefficients``, ``D1``, ``distCoeffs`` or ``dist_coeffs`` (must be zero); or, when the
rectified projections ``P1`` and ``P2`` of ``cv2.stereoRectify`` are present, those (baseline =
(P1[0,3] - P2[0,3]) / P1[0,0]; where ``T`` agrees with that to 1e-9, or that is NaN, -T[0] is taken, exactly).
T is taken to be in metres. A file without T gives baseline NaN; one without the mount keys gives a NaN pose.

Raw rigs (:class:`~stereocalib.core.lens.RawRig`, two lenses with distortion and a relative pose) have their own
pair, :func:`dumps_raw` / :func:`loads_raw` (and :func:`write_raw` / :func:`read_raw`): ``image_width``,
``image_height``, ``lens_model`` (pinhole, radtan or fisheye: D1/D2 are then OpenCV's 5-vector, (k1, k2, p1,
p2[, k3]) or cv2.fisheye's (k1, k2, k3, k4)), ``colmap_model`` (informative), ``K1``, ``D1``, ``K2``, ``D2``,
``R`` (3x3) and ``T`` (3x1, metres) with x_right = R x_left + T, the ``cv2.stereoCalibrate`` convention. A file
without ``lens_model`` is read as radtan.
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.lens import MODELS, Lens, RawRig
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, read_text, write_text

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
#: The matrices of a raw rig file and their shapes (None: a vector of any length).
_RAW_FIELDS = {"K1": (3, 3), "D1": None, "K2": (3, 3), "D2": None, "R": (3, 3), "T": (3, 1)}


def matrices(rig: StereoRig) -> dict[str, np.ndarray]:
    """The written OpenCV matrices of ``rig`` (K1, D1, K2, D2, R, T, R1, R2, P1, P2, Q), as the module doc says."""
    k = rig.intrinsic_matrix()
    p1 = np.hstack([k, np.zeros((3, 1))])
    p2 = p1.copy()
    p2[0, 3] = -rig.fx * rig.baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        aspect = np.float64(rig.fx) / np.float64(rig.fy)
        inverse_baseline = np.float64(1.0) / np.float64(rig.baseline)
    q = np.array(
        [
            [1.0, 0.0, 0.0, -rig.u0],
            [0.0, aspect, 0.0, -rig.v0 * aspect],
            [0.0, 0.0, 0.0, rig.fx],
            [0.0, 0.0, inverse_baseline, 0.0],
        ]
    )
    zeros = np.zeros((1, 5))
    return {
        "K1": k,
        "D1": zeros,
        "K2": k.copy(),
        "D2": zeros.copy(),
        "R": np.eye(3),
        "T": np.array([[-rig.baseline], [0.0], [0.0]]),
        "R1": np.eye(3),
        "R2": np.eye(3),
        "P1": p1,
        "P2": p2,
        "Q": q,
    }


def dumps(rig: StereoRig, width: int | None = None, height: int | None = None) -> str:
    """The rig as OpenCV FileStorage YAML text, written by ``cv2.FileStorage`` (layout in the module doc)."""
    import cv2

    width, height = image_size(rig, width, height)
    fs = cv2.FileStorage("calibration.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for line in (
        "stereocalib rectified stereo rig, in the names of cv2.stereoCalibrate / cv2.stereoRectify.",
        "K1 = K2: rectified left camera; R, T: right camera relative to the left (X_right = R X_left + T),",
        "optical frame x right, y down, z forward, metres. P1, P2, Q: the rectified projections and",
        "the reprojection matrix (as cv2.stereoRectify gives them for square pixels).",
    ):
        fs.writeComment(line)
    if width is not None:
        fs.write("image_width", int(width))
    if height is not None:
        fs.write("image_height", int(height))
    written = matrices(rig)
    for name, m in written.items():
        fs.write(name, m)
    fs.writeComment("The same K and distortion under the names stereocalib wrote before.")
    fs.write("camera_matrix", written["K1"])
    fs.write("distortion_coefficients", written["D1"])
    fs.writeComment("Mount pose of the left camera in the vehicle frame (x forward, y left, z up), metres, radians;")
    fs.writeComment("vehicle-from-camera rotation Rz(yaw) Ry(pitch) Rx(roll), positive pitch tilts the axis down.")
    for key, name in MOUNT_KEYS.items():
        fs.write(key, float(getattr(rig, name)))
    return fs.releaseAndGetString()


def write(rig: StereoRig, path: str | os.PathLike, **kw) -> None:
    """Write ``rig`` atomically as OpenCV YAML (options as :func:`dumps`)."""
    write_text(path, dumps(rig, **kw))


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
    same = np.allclose(p1[:, :3], p2[:, :3], rtol=_RECTIFIED_TOLERANCE, atol=0.0, equal_nan=True)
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
            t = _mat(fs, ("T",), None, source)
            from_p = values["baseline"]
            if t is not None and t.size == 3 and (math.isnan(from_p) or math.isclose(-t.flat[0], from_p, rel_tol=1e-9)):
                values["baseline"] = -float(t.flat[0])  # metres as written, not through fx (unknown fx: T alone)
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


def dumps_raw(rig: RawRig) -> str:
    """A raw rig as OpenCV FileStorage YAML (keys in the module doc), written by ``cv2.FileStorage``."""
    import cv2

    fs = cv2.FileStorage("rig.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for line in (
        "stereocalib raw stereo rig, in the names of cv2.stereoCalibrate: K1, D1 (left) and K2, D2 (right) in",
        "OpenCV's D order, R, T: the right camera relative to the left (x_right = R x_left + T), optical frame",
        "x right, y down, z forward, metres; pixel centres at integer coordinates.",
    ):
        fs.writeComment(line)
    fs.write("image_width", rig.width)
    fs.write("image_height", rig.height)
    fs.write("lens_model", rig.model)
    fs.write("colmap_model", rig.left.colmap_model)
    for name, m in (
        ("K1", rig.left.K),
        ("D1", rig.left.D.reshape(1, -1)),
        ("K2", rig.right.K),
        ("D2", rig.right.D.reshape(1, -1)),
        ("R", rig.R),
        ("T", rig.T.reshape(3, 1)),
    ):
        fs.write(name, np.asarray(m, dtype=np.float64))
    return fs.releaseAndGetString()


def write_raw(rig: RawRig, path: str | os.PathLike) -> None:
    """Write a raw rig atomically as OpenCV YAML (:func:`dumps_raw`)."""
    write_text(path, dumps_raw(rig))


def loads_raw(text: str, source: str = "OpenCV YAML") -> RawRig:
    """Parse OpenCV FileStorage text with K1 D1 K2 D2 R T and the image size into a :class:`RawRig`."""
    fs = _open(text, source)
    try:
        node = fs.getNode("lens_model")
        model = "radtan" if node.empty() else node.string()
        if model not in MODELS:
            raise StereocalibError(f"{source}: field 'lens_model' {model!r}: expected one of {', '.join(MODELS)}")
        found = {name: _mat(fs, (name,), shape, source) for name, shape in _RAW_FIELDS.items()}
        size = [_scalar(fs, key, source) for key in ("image_width", "image_height")]
    finally:
        fs.release()
    missing = [name for name, m in found.items() if m is None] + [
        key for key, v in zip(("image_width", "image_height"), size) if math.isnan(v)
    ]
    if missing:
        raise StereocalibError(f"{source}: missing field(s) {', '.join(missing)} of a raw stereo rig")
    try:
        left = Lens.from_opencv(found["K1"], found["D1"], model)
        right = Lens.from_opencv(found["K2"], found["D2"], model)
        return RawRig(left, right, found["R"], found["T"], int(size[0]), int(size[1]))
    except StereocalibError as e:
        raise StereocalibError(f"{source}: {e}") from None


def read_raw(path: str | os.PathLike) -> RawRig:
    """Read a raw rig from an OpenCV FileStorage file (:func:`loads_raw`)."""
    return loads_raw(read_text(path), str(path))
