"""Kalibr camera chain (``camchain.yaml``): ``cam0`` and ``cam1`` of the rectified pair.

Each camera: ``camera_model`` "pinhole", ``intrinsics`` [fu, fv, pu, pv] (px), ``distortion_model`` "radtan",
``distortion_coeffs`` [0, 0, 0, 0] (the rig is rectified), ``resolution`` [width, height] (px), plus
``cam_overlaps`` and a placeholder ``rostopic`` (/cam0/image_raw, /cam1/image_raw) as Kalibr writes them.
``cam1.T_cn_cnm1`` is the 4x4 transform from cam0 to cam1 coordinates (p_cam1 = T p_cam0), optical frames
x right, y down, z forward, metres: the identity rotation and translation (-baseline, 0, 0). Kalibr's pinhole
model puts pixel centres at integer coordinates, as we do. Written with ``yaml.safe_dump`` (numbers in Python's
shortest round-trip repr); the image size is required.

Read (``yaml.safe_load``): cam0's intrinsics; the distortion coefficients must be zero; when cam1 is there it
must share them and its T_cn_cnm1 must be a pure x translation (rotation the identity, y = z = 0, to 1e-9),
baseline = -T[0,3]; without cam1 the baseline is NaN. Kalibr has no mount pose: NaN.

A raw rig (:func:`loads_raw`, :func:`dumps_raw`): each camera its own ``intrinsics`` and ``distortion_model``
"radtan" (k1 k2 r1 r2, OpenCV's k1 k2 p1 p2) or "equidistant" (k1..k4, OpenCV's fisheye), both cameras one model;
``cam1.T_cn_cnm1`` gives R and T of x_right = R x_left + T (OpenCV's convention) as they are.
"""

from __future__ import annotations

import math
import os

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import STEREO
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, load_yaml, number, numbers, pixel_count, read_text, write_text

CAMERA_MODEL = "pinhole"
DISTORTION_MODEL = "radtan"
_TOLERANCE = 1e-9


def chain(rig: StereoRig, width: int | None = None, height: int | None = None) -> dict:
    """The camchain dict of ``rig`` (layout in the module doc)."""
    width, height = image_size(rig, width, height)
    if width is None or height is None:
        raise StereocalibError("writing a Kalibr camchain.yaml needs the image size: pass width and height")
    missing = [k for k in STEREO if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write a Kalibr camchain.yaml: unknown {', '.join(missing)}")

    camera = (rig.fx, rig.fy, rig.u0, rig.v0, [0.0] * 4, DISTORTION_MODEL, width, height)
    t = np.eye(4)
    t[0, 3] = -rig.baseline
    return _chain(camera, camera, t)


def _chain(cam0: tuple, cam1: tuple, t: np.ndarray) -> dict:
    """The camchain dict of two cameras (fx, fy, u0, v0, distortion_coeffs, distortion_model, width, height) and
    cam1's T_cn_cnm1 ``t`` (4x4)."""

    def camera(values: tuple, overlaps: int, topic: str) -> dict:
        fx, fy, u0, v0, coefficients, model, width, height = values
        return {
            "cam_overlaps": [overlaps],
            "camera_model": CAMERA_MODEL,
            "distortion_coeffs": [float(c) for c in coefficients],
            "distortion_model": model,
            "intrinsics": [float(fx), float(fy), float(u0), float(v0)],
            "resolution": [int(width), int(height)],
            "rostopic": topic,
        }

    return {
        "cam0": camera(cam0, 1, "/cam0/image_raw"),
        "cam1": {"T_cn_cnm1": [[float(x) for x in row] for row in t], **camera(cam1, 0, "/cam1/image_raw")},
    }


def dumps(rig: StereoRig, width: int | None = None, height: int | None = None) -> str:
    """camchain.yaml text of ``rig``."""
    import yaml

    return yaml.safe_dump(chain(rig, width, height), sort_keys=False, default_flow_style=None)


def write(rig: StereoRig, path: str | os.PathLike, **kw) -> None:
    """Write ``rig`` atomically as a Kalibr camchain.yaml (options as :func:`dumps`)."""
    write_text(path, dumps(rig, **kw))


def _camera(data: dict, name: str, source: str) -> tuple[list[float], dict]:
    cam = data.get(name)
    if not isinstance(cam, dict):
        raise StereocalibError(f"{source}: missing section '{name}' (not a Kalibr camchain.yaml?)")
    model = cam.get("camera_model")
    if model != CAMERA_MODEL:
        raise StereocalibError(f"{source}: field '{name}.camera_model' is {model!r}; only 'pinhole' is supported")
    if "intrinsics" not in cam:
        raise StereocalibError(f"{source}: missing field '{name}.intrinsics'")
    k = numbers(cam["intrinsics"], source, f"{name}.intrinsics", 4)
    distortion = numbers(cam.get("distortion_coeffs", []), source, f"{name}.distortion_coeffs")
    if any(d != 0 for d in distortion):
        raise StereocalibError(
            f"{source}: field '{name}.distortion_coeffs' is non-zero: the rig must be rectified (undistorted)"
        )
    extra = {}
    if "resolution" in cam:
        size = cam["resolution"]
        if not isinstance(size, list) or len(size) != 2:
            raise StereocalibError(f"{source}: field '{name}.resolution' must be [width, height]")
        extra = {
            "image_width": pixel_count(size[0], source, f"{name}.resolution"),
            "image_height": pixel_count(size[1], source, f"{name}.resolution"),
        }
    return k, extra


def _baseline(cam1: dict, source: str) -> float:
    rows = cam1.get("T_cn_cnm1")
    if rows is None:
        raise StereocalibError(f"{source}: missing field 'cam1.T_cn_cnm1'")
    if not isinstance(rows, list) or len(rows) != 4:
        raise StereocalibError(f"{source}: field 'cam1.T_cn_cnm1' must be a 4x4 matrix")
    t = np.array([numbers(r, source, "cam1.T_cn_cnm1", 4) for r in rows])
    if not np.isfinite(t).all():
        raise StereocalibError(f"{source}: field 'cam1.T_cn_cnm1' holds a non-finite number")
    pure_x = np.allclose(t[:3, :3], np.eye(3), rtol=0.0, atol=_TOLERANCE) and np.allclose(
        t[1:3, 3], 0.0, rtol=0.0, atol=_TOLERANCE
    )
    if not pure_x or not np.array_equal(t[3], [0.0, 0.0, 0.0, 1.0]):
        raise StereocalibError(
            f"{source}: field 'cam1.T_cn_cnm1' is not a translation (-baseline, 0, 0): the pair is not rectified"
        )
    return -float(t[0, 3])


def loads(text: str, source: str = "camchain.yaml") -> StereoRig:
    """Parse camchain.yaml text into a StereoRig (module doc)."""
    data = load_yaml(text, source)
    if not isinstance(data, dict):
        raise StereocalibError(f"{source}: not a Kalibr camchain.yaml (expected a mapping with cam0)")
    k, extra = _camera(data, "cam0", source)
    baseline = math.nan
    if "cam1" in data:
        k1, _ = _camera(data, "cam1", source)
        if not np.allclose(k, k1, rtol=_TOLERANCE, atol=0.0):
            raise StereocalibError(f"{source}: cam0 and cam1 have different intrinsics (not a rectified pair)")
        baseline = _baseline(data["cam1"], source)
    fx, fy, u0, v0 = (number(x, source, "cam0.intrinsics") for x in k)
    return StereoRig(fx=fx, fy=fy, u0=u0, v0=v0, baseline=baseline, extra=extra)


def read(path: str | os.PathLike) -> StereoRig:
    """Read a Kalibr camchain.yaml."""
    return loads(read_text(path), str(path))


#: Kalibr distortion model <-> our lens model (core.lens).
RAW_LENSES = {"radtan": "radtan", "equidistant": "fisheye"}


def _raw_camera(data: dict, name: str, source: str):
    from stereocalib.core.lens import Lens

    cam = data.get(name)
    if not isinstance(cam, dict):
        raise StereocalibError(f"{source}: missing section '{name}' (a raw rig needs cam0 and cam1)")
    if cam.get("camera_model") != CAMERA_MODEL:
        raise StereocalibError(
            f"{source}: field '{name}.camera_model' is {cam.get('camera_model')!r}; only 'pinhole' is supported"
        )
    model = cam.get("distortion_model", "radtan")
    if model not in RAW_LENSES:
        raise StereocalibError(f"{source}: field '{name}.distortion_model' is {model!r}: radtan or equidistant")
    fx, fy, u0, v0 = numbers(cam.get("intrinsics"), source, f"{name}.intrinsics", 4)
    coefficients = numbers(cam.get("distortion_coeffs", [0.0] * 4), source, f"{name}.distortion_coeffs", 4)
    size = cam.get("resolution")
    if not isinstance(size, list) or len(size) != 2:
        raise StereocalibError(f"{source}: field '{name}.resolution' must be [width, height] (a raw rig needs it)")
    width, height = (pixel_count(v, source, f"{name}.resolution") for v in size)
    return Lens(RAW_LENSES[model], fx, fy, u0, v0, tuple(coefficients)), (width, height)


def loads_raw(text: str, source: str = "camchain.yaml"):
    """Parse a raw rig's camchain.yaml (module doc) into a :class:`~stereocalib.core.lens.RawRig`."""
    from stereocalib.core.lens import RawRig

    data = load_yaml(text, source)
    if not isinstance(data, dict):
        raise StereocalibError(f"{source}: not a Kalibr camchain.yaml (expected a mapping with cam0 and cam1)")
    left, size = _raw_camera(data, "cam0", source)
    right, size1 = _raw_camera(data, "cam1", source)
    if size != size1:
        raise StereocalibError(f"{source}: cam0 is {size[0]}x{size[1]} px and cam1 {size1[0]}x{size1[1]}: one size")
    rows = data["cam1"].get("T_cn_cnm1")
    if not isinstance(rows, list) or len(rows) != 4:
        raise StereocalibError(f"{source}: field 'cam1.T_cn_cnm1' must be a 4x4 matrix")
    t = np.array([numbers(r, source, "cam1.T_cn_cnm1", 4) for r in rows])
    return RawRig(left, right, t[:3, :3], t[:3, 3], *size)


def dumps_raw(rig) -> str:
    """camchain.yaml text of a raw rig (:class:`~stereocalib.core.lens.RawRig`)."""
    import yaml

    model = {"pinhole": "radtan", "radtan": "radtan", "fisheye": "equidistant"}[rig.model]  # pinhole: zeros
    cameras = []
    for lens in (rig.left, rig.right):
        coefficients = list(lens.coefficients) or [0.0] * 4
        if len(coefficients) != 4:
            raise StereocalibError(f"a Kalibr camchain holds 4 distortion coefficients, the lens has {coefficients}")
        cameras.append((lens.fx, lens.fy, lens.u0, lens.v0, coefficients, model, rig.width, rig.height))
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rig.R, rig.T
    chain = _chain(*cameras, t)
    return yaml.safe_dump(chain, sort_keys=False, default_flow_style=None)
