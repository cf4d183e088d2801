"""COLMAP ``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`` lines after ``#`` comment lines.

Written: the left camera as id 1 and the right camera as id 2, both ``PINHOLE`` (params fx fy cx cy) with
the rig's shared rectified K. Read: ``PINHOLE`` or ``SIMPLE_PINHOLE`` (f cx cy, fx = fy = f) of
``camera_id`` (default 1, else the smallest id); models with distortion are refused.

Pixel convention: COLMAP puts the image's top-left corner at (0, 0), so the centre of the top-left pixel is
(0.5, 0.5) (COLMAP documentation, "Database format", keypoints); this project puts pixel centres at integer
coordinates (``stereocalib.core.camera``). Hence cx = u0 + 0.5 and cy = v0 + 0.5 on writing, and the inverse on
reading. cameras.txt holds neither the baseline nor a pose: those come back NaN. The image size is required
on writing (``width``/``height`` or ``rig.extra``) and is kept in ``extra`` on reading.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.core.params import INTRINSICS
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, parse_numbers, read_text

PIXEL_CENTRE_OFFSET = 0.5  # COLMAP coordinate of our pixel (0, 0)
MODELS = {"PINHOLE": 4, "SIMPLE_PINHOLE": 3}
HEADER = (
    "# Camera list with one line of data per camera:\n"
    "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
    "# Number of cameras: {n}\n"
)


def parse_cameras(text: str, source: str = "cameras.txt") -> dict[int, tuple[str, int, int, list[str]]]:
    """The camera lines as {camera_id: (model, width, height, param tokens)}."""
    cameras = {}
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if len(tokens) < 4 or not all(t.isdigit() for t in (tokens[0], tokens[2], tokens[3])):
            raise StereocalibError(
                f"{source}: line {number} is not 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]' (not a COLMAP cameras.txt?)"
            )
        cameras[int(tokens[0])] = (tokens[1], int(tokens[2]), int(tokens[3]), tokens[4:])
    if not cameras:
        raise StereocalibError(f"{source}: no camera lines (not a COLMAP cameras.txt?)")
    return cameras


def loads(text: str, source: str = "cameras.txt", camera_id: int | None = None) -> StereoRig:
    """Parse cameras.txt text: the intrinsics of ``camera_id`` (baseline and pose NaN)."""
    cameras = parse_cameras(text, source)
    if camera_id is None:
        camera_id = 1 if 1 in cameras else min(cameras)
    if camera_id not in cameras:
        raise StereocalibError(f"{source}: no camera with CAMERA_ID {camera_id}; ids: {sorted(cameras)}")
    model, width, height, tokens = cameras[camera_id]
    field = f"camera {camera_id} PARAMS"
    if model not in MODELS:
        raise StereocalibError(
            f"{source}: camera {camera_id} has model {model}; only {', '.join(MODELS)} (undistorted) are supported"
        )
    params = parse_numbers(tokens, source, field, MODELS[model])
    fx, fy, cx, cy = params if model == "PINHOLE" else (params[0], params[0], params[1], params[2])
    return StereoRig(
        fx=fx,
        fy=fy,
        u0=cx - PIXEL_CENTRE_OFFSET,
        v0=cy - PIXEL_CENTRE_OFFSET,
        extra={"image_width": width, "image_height": height},
    )


def read(path: str | os.PathLike, camera_id: int | None = None) -> StereoRig:
    """Read a COLMAP cameras.txt."""
    return loads(read_text(path), str(path), camera_id)


def dumps(rig: StereoRig, width: int | None = None, height: int | None = None) -> str:
    """cameras.txt text: left camera id 1, right camera id 2, PINHOLE, cx = u0 + 0.5, cy = v0 + 0.5."""
    width, height = image_size(rig, width, height)
    if width is None or height is None:
        raise StereocalibError("writing COLMAP cameras.txt needs the image size: pass width and height")
    missing = [k for k in INTRINSICS if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write COLMAP cameras.txt: unknown {', '.join(missing)}")
    params = (rig.fx, rig.fy, rig.u0 + PIXEL_CENTRE_OFFSET, rig.v0 + PIXEL_CENTRE_OFFSET)
    line = f"PINHOLE {width} {height} " + " ".join(repr(float(p)) for p in params)
    return HEADER.format(n=2) + f"1 {line}\n2 {line}\n"


def write(rig: StereoRig, path: str | os.PathLike, **kw) -> None:
    """Write ``rig`` atomically as COLMAP cameras.txt (options as :func:`dumps`)."""
    atomic_write_text(Path(path), dumps(rig, **kw))
