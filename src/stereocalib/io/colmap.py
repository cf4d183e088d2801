"""COLMAP ``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]`` lines after ``#`` comment lines.

Written: the left camera as id 1 and the right camera as id 2, both ``PINHOLE`` (params fx fy cx cy) with
the rig's shared rectified K. Read: ``PINHOLE`` or ``SIMPLE_PINHOLE`` (f cx cy, fx = fy = f) of
``camera_id`` (default 1, else the smallest id); models with distortion are refused.

Pixel convention: COLMAP puts the image's top-left corner at (0, 0), so the centre of the top-left pixel is
(0.5, 0.5) (COLMAP documentation, "Database format", keypoints); this project puts pixel centres at integer
coordinates (``stereocalib.core.camera``). Hence cx = u0 + 0.5 and cy = v0 + 0.5 on writing, and the inverse on
reading. cameras.txt holds neither the baseline nor a pose: those come back NaN. The image size is required
on writing (``width``/``height`` or ``rig.extra``) and is kept in ``extra`` on reading.

Rig configuration. COLMAP (3.12 and later) models the stereo pair as a rig through ``colmap rig_configurator
--rig_config_path rig_config.json``: a JSON list of rigs, each ``{"cameras": [...]}``, one camera per image
folder (``image_prefix``, required), the reference camera with ``"ref_sensor": true`` and no pose, every other
camera with ``cam_from_rig_rotation`` (quaternion [w, x, y, z]) and ``cam_from_rig_translation`` (metres):
the transform from the rig (= left camera) frame to that camera's frame, x right, y down, z forward. For the
rectified rig the right camera has rotation [1, 0, 0, 0] and translation [-baseline, 0, 0]. Both cameras also
get ``camera_model_name`` "PINHOLE" and ``camera_params`` (fx, fy, cx, cy as in cameras.txt). The image
prefixes are ``left/`` and ``right/`` unless ``image_prefixes`` says otherwise.

``write`` to a folder (an existing one, a path ending in a separator, or a name without a suffix such as
``out/colmap``, as for ROS) writes ``FOLDER/rig_config.json`` when the baseline is known, then
``FOLDER/cameras.txt`` (last: a folder with cameras.txt is complete), each atomically (:func:`targets`);
``rig_config=True`` also writes ``rig_config.json`` beside a cameras.txt file (and insists on a known baseline),
``rig_config=False`` never does. ``read`` of a
folder reads its cameras.txt and, when present, its rig_config.json for the baseline (``rig_config=PATH``
names one explicitly).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from stereocalib.core.camera import StereoRig
from stereocalib.core.lens import COLMAP_PIXEL_OFFSET  # COLMAP coordinate of our pixel (0, 0) is 0.5
from stereocalib.core.params import INTRINSICS
from stereocalib.errors import StereocalibError
from stereocalib.io import image_size, is_folder_target, numbers, parse_numbers, read_text, write_text

CAMERAS_FILE = "cameras.txt"
RIG_CONFIG_FILE = "rig_config.json"
IMAGE_PREFIXES = ("left/", "right/")
_POSE_TOLERANCE = 1e-9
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
        u0=cx - COLMAP_PIXEL_OFFSET,
        v0=cy - COLMAP_PIXEL_OFFSET,
        extra={"image_width": width, "image_height": height},
    )


def rig_baseline(data, source: str = RIG_CONFIG_FILE) -> float:
    """The baseline (m) of a two-camera rig configuration: the non-reference camera's -cam_from_rig_translation[0].

    The pose must be that of a rectified pair (rotation identity, translation along x), else an error.
    """
    rigs = data if isinstance(data, list) else None
    if not rigs or not isinstance(rigs[0], dict) or not isinstance(rigs[0].get("cameras"), list):
        raise StereocalibError(f"{source}: not a COLMAP rig configuration (a list of rigs with 'cameras')")
    cameras = rigs[0]["cameras"]
    if len(cameras) != 2 or not all(isinstance(c, dict) for c in cameras):
        raise StereocalibError(f"{source}: the first rig must hold 2 cameras (a stereo pair), got {len(cameras)}")
    refs = [c.get("ref_sensor") is True for c in cameras]
    if sum(refs) != 1:
        raise StereocalibError(f'{source}: the rig must have exactly one camera with "ref_sensor": true')
    other = cameras[refs.index(False)]
    if "cam_from_rig_rotation" not in other or "cam_from_rig_translation" not in other:
        return math.nan  # COLMAP derives the pose itself: the file does not give it
    q = numbers(other["cam_from_rig_rotation"], source, "cam_from_rig_rotation", 4)
    t = numbers(other["cam_from_rig_translation"], source, "cam_from_rig_translation", 3)
    norm = math.sqrt(sum(x * x for x in q))
    identity = norm > 0 and abs(abs(q[0]) / norm - 1.0) <= _POSE_TOLERANCE
    if not identity or abs(t[1]) > _POSE_TOLERANCE or abs(t[2]) > _POSE_TOLERANCE:
        raise StereocalibError(
            f"{source}: the right camera's cam_from_rig is not [1, 0, 0, 0], [-baseline, 0, 0]: not a rectified pair"
        )
    return -t[0]


def read(
    path: str | os.PathLike, camera_id: int | None = None, rig_config: str | os.PathLike | None = None
) -> StereoRig:
    """Read a COLMAP cameras.txt, or a folder with one (and, there or as ``rig_config``, a rig_config.json)."""
    path = Path(path)
    if path.is_dir():
        if rig_config is None and (path / RIG_CONFIG_FILE).is_file():
            rig_config = path / RIG_CONFIG_FILE
        path = path / CAMERAS_FILE
    rig = loads(read_text(path), str(path), camera_id)
    if rig_config is None:
        return rig
    text = read_text(rig_config)
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise StereocalibError(f"{rig_config}: not valid JSON ({e})") from None
    return rig.replace(baseline=rig_baseline(data, str(rig_config)))


def rig_config(rig: StereoRig, image_prefixes: tuple[str, str] = IMAGE_PREFIXES) -> list[dict]:
    """The rig configuration of ``rig`` as COLMAP's ``rig_configurator`` reads it (module doc)."""
    missing = [k for k in (*INTRINSICS, "baseline") if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write a COLMAP rig_config.json: unknown {', '.join(missing)}")
    left, right = image_prefixes
    params = [float(rig.fx), float(rig.fy), rig.u0 + COLMAP_PIXEL_OFFSET, rig.v0 + COLMAP_PIXEL_OFFSET]
    camera = {"camera_model_name": "PINHOLE", "camera_params": params}
    return [
        {
            "cameras": [
                {"image_prefix": str(left), "ref_sensor": True, **camera},
                {
                    "image_prefix": str(right),
                    "cam_from_rig_rotation": [1.0, 0.0, 0.0, 0.0],
                    "cam_from_rig_translation": [-float(rig.baseline), 0.0, 0.0],
                    **camera,
                },
            ]
        }
    ]


def dumps_rig_config(rig: StereoRig, image_prefixes: tuple[str, str] = IMAGE_PREFIXES) -> str:
    """The text of rig_config.json for ``rig``."""
    return json.dumps(rig_config(rig, image_prefixes=image_prefixes), indent=4, allow_nan=False) + "\n"


def dumps(rig: StereoRig, width: int | None = None, height: int | None = None) -> str:
    """cameras.txt text: left camera id 1, right camera id 2, PINHOLE, cx = u0 + 0.5, cy = v0 + 0.5."""
    width, height = image_size(rig, width, height)
    if width is None or height is None:
        raise StereocalibError("writing COLMAP cameras.txt needs the image size: pass width and height")
    missing = [k for k in INTRINSICS if not math.isfinite(getattr(rig, k))]
    if missing:
        raise StereocalibError(f"cannot write COLMAP cameras.txt: unknown {', '.join(missing)}")
    params = (rig.fx, rig.fy, rig.u0 + COLMAP_PIXEL_OFFSET, rig.v0 + COLMAP_PIXEL_OFFSET)
    line = f"PINHOLE {width} {height} " + " ".join(repr(float(p)) for p in params)
    return HEADER.format(n=2) + f"1 {line}\n2 {line}\n"


def targets(path: str | os.PathLike, rig_config: bool | None = None) -> tuple[Path, Path | None]:
    """Where :func:`write` puts (cameras.txt, rig_config.json or None): into a folder when ``path`` is one (an
    existing folder, a trailing separator, or no suffix), else the file ``path`` (module doc)."""
    folder = is_folder_target(path) or not Path(path).suffix
    cameras_path = Path(path) / CAMERAS_FILE if folder else Path(path)
    with_rig = rig_config if rig_config is not None else folder
    return cameras_path, (cameras_path.parent / RIG_CONFIG_FILE if with_rig else None)


def write(
    rig: StereoRig,
    path: str | os.PathLike,
    width: int | None = None,
    height: int | None = None,
    rig_config: bool | None = None,
    image_prefixes: tuple[str, str] = IMAGE_PREFIXES,
) -> None:
    """Write ``rig`` atomically as COLMAP cameras.txt, or into a folder with rig_config.json (module doc)."""
    cameras_path, rig_path = targets(path, rig_config)
    if rig_config is None and not math.isfinite(rig.baseline):
        rig_path = None  # a folder gets rig_config.json only with a known baseline
    text = dumps(rig, width=width, height=height)
    rig_text = dumps_rig_config(rig, image_prefixes) if rig_path is not None else None
    if rig_text is not None:
        write_text(rig_path, rig_text)
    write_text(cameras_path, text)
