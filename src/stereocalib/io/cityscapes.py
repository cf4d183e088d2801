"""Cityscapes camera JSON, the project's native calibration file.

Layout: ``{"extrinsic": {"baseline", "pitch", "roll", "yaw", "x", "y", "z"}, "intrinsic": {"fx", "fy", "u0",
"v0"}}``; metres and radians, vehicle frame x forward, y left, z up (the same as docs/design.md section 1). Unknown
(NaN) values are written as JSON ``null`` and read back as NaN. Extra top-level keys are kept in
``StereoRig.extra`` on reading and written back.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError

EXTRINSIC = {"baseline": "baseline", "pitch": "pitch", "roll": "roll", "yaw": "yaw", "x": "tx", "y": "ty", "z": "tz"}
INTRINSIC = {"fx": "fx", "fy": "fy", "u0": "u0", "v0": "v0"}


def _number(value, where: str) -> float:
    if value is None:
        return float("nan")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StereocalibError(f"{where} must be a number, got {value!r}")
    return float(value)


def from_dict(data: dict, source: str = "camera JSON") -> StereoRig:
    """Parse a Cityscapes camera dict; a missing section or field is an error naming it."""
    values: dict[str, float] = {}
    for section, fields in (("extrinsic", EXTRINSIC), ("intrinsic", INTRINSIC)):
        block = data.get(section) if isinstance(data, dict) else None
        if not isinstance(block, dict):
            raise StereocalibError(f"{source}: missing section '{section}' (not a Cityscapes camera file?)")
        for key, name in fields.items():
            if key not in block:
                raise StereocalibError(f"{source}: missing field '{section}.{key}'")
            values[name] = _number(block[key], f"{source}: field '{section}.{key}'")
    extra = {k: v for k, v in data.items() if k not in ("extrinsic", "intrinsic")}
    return StereoRig(**values, extra=extra)


def to_dict(rig: StereoRig) -> dict:
    """The rig as a Cityscapes camera dict (NaN -> None), extra keys appended."""

    def val(x: float):
        return None if math.isnan(x) else x

    out = {
        "extrinsic": {k: val(getattr(rig, n)) for k, n in EXTRINSIC.items()},
        "intrinsic": {k: val(getattr(rig, n)) for k, n in INTRINSIC.items()},
    }
    out.update(rig.extra)
    return out


def load_json(path: str | os.PathLike, hint: str = "") -> dict:
    """The parsed JSON of a calibration file; a missing or broken file is a one-line error (``hint``: what to do)."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StereocalibError(f"{path}: no such calibration file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise StereocalibError(f"{path}: not valid JSON ({e}){hint}") from None


def read(path: str | os.PathLike) -> StereoRig:
    return from_dict(load_json(path), str(path))


def dumps(rig: StereoRig) -> str:
    return json.dumps(to_dict(rig), indent=4) + "\n"


def write(rig: StereoRig, path: str | os.PathLike) -> None:
    atomic_write_text(path, dumps(rig))
