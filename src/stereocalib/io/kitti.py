"""KITTI calibration text: the object/odometry ``calib.txt`` and the raw ``calib_cam_to_cam.txt``.

Both are ``KEY: numbers`` lines. The object/odometry file has rectified projections ``P0: ..`` to
``P3: ..``; the raw file has ``P_rect_00: ..`` to ``P_rect_03: ..`` among other keys (``calib_time``,
``S_02``, ``K_02``, ``R_rect_00``, ...), which are tolerated and ignored, except ``S_rect_0i: W H`` (the
rectified image size, kept in ``extra["image_width"/"image_height"]``). Each P is 12 numbers, row-major 3x4,
``P_i = K [I | t_i]`` with ``t_i`` the rectified camera i's offset from camera 0 (KITTI's rectified camera-0
frame: x right, y down, z forward; metres). The colour pair is cameras (2, 3): left = 2, right = 3.

Read: fx = P_l[0,0], fy = P_l[1,1], u0 = P_l[0,2], v0 = P_l[1,2], baseline = (P_l[0,3] - P_r[0,3]) / fx in
metres. Both matrices must share K (a rectified pair). KITTI has no mount pose: tx, ty, tz, pitch, yaw, roll
are NaN. The remaining fourth-column entries (P_l[:,3] and P_r[1,3], P_r[2,3]: the cameras' offsets of a few
millimetres from camera 0, not part of the rig model) are kept, converted to metres
(t = (P03 - u0 P23) / fx, (P13 - v0 P23) / fy, P23), in ``extra["kitti_offset_m"] = {"left_xyz": [x, y, z],
"right_yz": [y, z]}``, so a file read and written back keeps them, and a resized rig (new K) still writes
a consistent P.

Write: P_l = K [I | t_l] (t_l = 0 when unknown), P_r[0,3] = P_l[0,3] - fx * baseline, P_r[1:,3] from
``right_yz`` (0 when unknown). All four cameras are written, since readers such as pykitti load P0..P3 (or
P_rect_00..P_rect_03): the rig's pair ``cameras`` (default (2, 3)) as above, and the other pair as the same
rectified pair without offsets (even camera = left: K [I | 0]; odd camera = right: K [I | (-baseline, 0, 0)]),
which is also KITTI's own cameras 0 and 1. The raw layout (``calib_cam_to_cam.txt``) writes per camera
``S_rect_0i: W H`` (when the image size is known), ``R_rect_0i`` (the identity: the pair is rectified) and
``P_rect_0i``. Reading prefers cameras (2, 3) when present, so a written file reads back as the rig. Numbers
use Python's shortest round-trip repr, so round trips are exact.
"""

from __future__ import annotations

import math
import os

import numpy as np

from stereocalib.core.camera import OPTICAL_FROM_CAMERA, StereoRig, euler_from_rotation
from stereocalib.core.params import STEREO
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, parse_numbers, read_text, write_text

STYLES = ("odometry", "raw")
_K_TOLERANCE = 1e-9  # relative; rectified P matrices of one file share K exactly in KITTI's files


def _key(style: str, camera: int) -> str:
    return f"P{camera}" if style == "odometry" else f"P_rect_0{camera}"


def parse_fields(text: str, source: str = "KITTI calib") -> dict[str, list[str]]:
    """The ``KEY: values`` lines of a KITTI calib text as {key: value tokens}; blank lines are skipped."""
    fields: dict[str, list[str]] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip() or " " in key.strip():
            raise StereocalibError(f"{source}: line {number} is not 'KEY: values' (not a KITTI calib file?)")
        fields[key.strip()] = value.split()
    return fields


def _projection(fields: dict[str, list[str]], key: str, source: str) -> np.ndarray:
    p = np.array(parse_numbers(fields[key], source, key, 12)).reshape(3, 4)
    fx, fy = p[0, 0], p[1, 1]
    shape_ok = p[0, 1] == 0 and p[1, 0] == 0 and np.array_equal(p[2, :3], [0.0, 0.0, 1.0])
    if not (shape_ok and np.isfinite(p).all() and fx > 0 and fy > 0):
        raise StereocalibError(
            f"{source}: field '{key}' is not a rectified projection K [I | t] "
            "(expected fx > 0, fy > 0, zero skew, last row 0 0 1 t_z)"
        )
    return p


def _detect(fields: dict[str, list[str]], cameras: tuple[int, int] | None, source: str) -> tuple[str, tuple]:
    style = "odometry" if any(_key("odometry", i) in fields for i in range(4)) else "raw"
    if cameras is None:
        cameras = (2, 3) if _key(style, 2) in fields or _key(style, 0) not in fields else (0, 1)
    for camera in cameras:
        if _key(style, camera) not in fields:
            raise StereocalibError(
                f"{source}: missing field '{_key(style, camera)}' (cameras={tuple(cameras)}; "
                "a KITTI calib file has P0..P3 or P_rect_00..P_rect_03)"
            )
    return style, tuple(cameras)


def loads(text: str, source: str = "KITTI calib", cameras: tuple[int, int] | None = None) -> StereoRig:
    """Parse KITTI calib text (either style). ``cameras`` = (left, right); default (2, 3), else (0, 1)."""
    fields = parse_fields(text, source)
    style, (left, right) = _detect(fields, cameras, source)
    pl = _projection(fields, _key(style, left), source)
    pr = _projection(fields, _key(style, right), source)
    if not np.allclose(pl[:, :3], pr[:, :3], rtol=_K_TOLERANCE, atol=0.0):
        raise StereocalibError(
            f"{source}: fields '{_key(style, left)}' and '{_key(style, right)}' have different K (not a rectified pair)"
        )
    fx, fy, u0, v0 = pl[0, 0], pl[1, 1], pl[0, 2], pl[1, 2]

    def offset(p: np.ndarray) -> list[float]:
        tz = p[2, 3]
        return [float((p[0, 3] - u0 * tz) / fx), float((p[1, 3] - v0 * tz) / fy), float(tz)]

    extra: dict = {"kitti_offset_m": {"left_xyz": offset(pl), "right_yz": offset(pr)[1:]}}
    size_key = f"S_rect_0{left}"
    if size_key in fields:
        w, h = parse_numbers(fields[size_key], source, size_key, 2)
        extra.update(image_width=int(w), image_height=int(h))
    pose = {}
    if fields.get("Tr_frame") == [TR_FRAME] and "Tr" in fields:
        tr = np.array(parse_numbers(fields["Tr"], source, "Tr", 12)).reshape(3, 4)
        rotation = tr[:, :3].T @ OPTICAL_FROM_CAMERA  # R = (M R^T)^T M
        position = -tr[:, :3].T @ tr[:, 3]
        pitch, yaw, roll = euler_from_rotation(rotation)
        pose = dict(zip(("tx", "ty", "tz"), (float(x) for x in position)), pitch=pitch, yaw=yaw, roll=roll)
    return StereoRig(fx=fx, fy=fy, u0=u0, v0=v0, baseline=(pl[0, 3] - pr[0, 3]) / fx, extra=extra, **pose)


def read(path: str | os.PathLike, cameras: tuple[int, int] | None = None) -> StereoRig:
    """Read a KITTI ``calib.txt`` or ``calib_cam_to_cam.txt``."""
    return loads(read_text(path), str(path), cameras)


def projections(rig: StereoRig, offsets: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The rectified 3x4 projections (P_left, P_right) of ``rig`` as KITTI writes them (see module doc);
    ``offsets=False`` leaves out the cameras' offsets from camera 0 (``extra["kitti_offset_m"]``)."""
    missing = [k for k in STEREO if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write a KITTI calib file: unknown {', '.join(missing)}")
    offsets = rig.extra.get("kitti_offset_m", {}) if offsets else {}
    tl = np.asarray(offsets.get("left_xyz", (0.0, 0.0, 0.0)), dtype=np.float64)
    ty_r, tz_r = offsets.get("right_yz", (0.0, 0.0))
    k = rig.intrinsic_matrix()
    pl = np.hstack([k, (k @ tl)[:, None]])
    pr = np.hstack([k, (k @ np.array([0.0, ty_r, tz_r]))[:, None]])
    pr[0, 3] = pl[0, 3] - rig.fx * rig.baseline
    return pl, pr


def dumps(
    rig: StereoRig,
    style: str = "odometry",
    cameras: tuple[int, int] = (2, 3),
    width: int | None = None,
    height: int | None = None,
) -> str:
    """KITTI calib text for cameras 0..3: ``style="odometry"`` (``P0: ..`` to ``P3: ..``) or ``"raw"``
    (``S_rect_0i`` when the image size is known, ``R_rect_0i``, ``P_rect_0i``); ``cameras`` = (left, right)
    the pair that carries the rig's offsets (see the module doc)."""
    if style not in STYLES:
        raise StereocalibError(f"unknown KITTI style {style!r}; valid styles: {', '.join(STYLES)}")
    left, right = (int(c) for c in cameras)
    if left == right or not {left, right} <= set(range(4)):
        raise StereocalibError(f"KITTI cameras must be two of 0, 1, 2, 3, got {tuple(cameras)}")
    width, height = image_size(rig, width, height)
    pair = dict(zip((left, right), projections(rig)))
    plain = projections(rig, offsets=False)
    lines = []
    for camera in range(4):
        p = pair.get(camera, plain[camera % 2])
        if style == "raw":
            if width is not None and height is not None:
                lines.append(f"S_rect_0{camera}: {float(width)!r} {float(height)!r}")
            lines.append(f"R_rect_0{camera}: " + " ".join(repr(float(x)) for x in np.eye(3).ravel()))
        lines.append(f"{_key(style, camera)}: " + " ".join(repr(float(x)) for x in p.ravel()))
    if style == "odometry" and all(math.isfinite(getattr(rig, k)) for k in ("tx", "ty", "tz", "pitch")):
        lines.append("Tr: " + " ".join(repr(float(x)) for x in cam0_from_vehicle(rig).ravel()))
        lines.append(f"Tr_frame: {TR_FRAME}")  # not numbers: pykitti and KITTI's own readers skip the line
    return "\n".join(lines) + "\n"


#: The value of the ``Tr_frame`` line that marks our ``Tr`` as vehicle-to-camera (KITTI's maps its Velodyne).
TR_FRAME = "stereocalib-vehicle"


def cam0_from_vehicle(rig: StereoRig) -> np.ndarray:
    """The 3x4 transform from the vehicle frame (x forward, y left, z up; metres, origin on the ground) to the left
    camera's optical frame: what the odometry layout's ``Tr`` line holds when we write it, marked by a
    ``Tr_frame: stereocalib-vehicle`` line. KITTI's own ``Tr`` maps its Velodyne frame instead, so ``read`` takes the
    mount pose from ``Tr`` only when that mark is there."""
    rotation = OPTICAL_FROM_CAMERA @ rig.rotation().T
    return np.hstack([rotation, -(rotation @ rig.translation())[:, None]])


def write(rig: StereoRig, path: str | os.PathLike, **kw) -> None:
    """Write ``rig`` atomically as KITTI calib text (options as :func:`dumps`)."""
    write_text(path, dumps(rig, **kw))
