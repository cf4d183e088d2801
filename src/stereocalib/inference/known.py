"""Known values: what the user already knows of the rig (docs/design.md section 5).

``--known fx=721.5,fy=721.5,u0=609.6,v0=172.9,baseline=0.5327`` on the command line: px for fx, fy, u0, v0; m for
baseline, tx, ty, tz (``height`` is tz); degrees for pitch, yaw, roll. In the API (``known={...}``) angles are in
radians like everywhere else in the library. ``--calib FILE`` takes the known values from any calibration file
the package reads (:func:`stereocalib.io.read_calibration`): every field the file holds.

Known values come back exactly, with sigma 0; they are the prior of the geometry, so the ground plane turns known
intrinsics into pitch, roll and height, a known baseline into the height and a known height into the baseline.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

from stereocalib.core.params import ANGLES, RIG_FIELDS
from stereocalib.errors import StereocalibError

#: Names accepted besides the rig fields, and what they mean.
ALIASES = {"height": "tz"}
#: Fields that must be > 0.
POSITIVE = ("fx", "fy", "baseline")


def check_known(values: Mapping[str, float], what: str = "known values") -> dict[str, float]:
    """Validate known values in library units (px, m, rad): names, finiteness, signs, contradictions."""
    out: dict[str, float] = {}
    for key, value in values.items():
        name = ALIASES.get(key, key)
        if name not in RIG_FIELDS:
            raise StereocalibError(
                f"{what}: unknown parameter {key!r}; known ones: {', '.join(RIG_FIELDS)} (and height = tz)"
            )
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise StereocalibError(f"{what}: {key}={value!r} is not a number") from None
        if not math.isfinite(number):
            raise StereocalibError(f"{what}: {key}={value} is not a finite number")
        if name in POSITIVE and number <= 0:
            raise StereocalibError(f"{what}: {key}={value} must be > 0")
        if name in out and out[name] != number:
            raise StereocalibError(f"{what}: {name} given twice with different values ({out[name]:g} and {number:g})")
        out[name] = number
    if "fx" in out and "fy" in out and not 0.2 <= out["fx"] / out["fy"] <= 5.0:
        ratio = out["fx"] / out["fy"]
        raise StereocalibError(f"{what}: fx / fy = {ratio:.3g} is not a camera's pixel aspect; check fx and fy")
    return out


def parse_known(text: str) -> dict[str, float]:
    """``fx=721.5,baseline=0.54,pitch=1.2`` (command-line units: px, m, degrees) -> known values in px, m, rad."""
    values: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise StereocalibError(f"--known {text!r}: expected NAME=VALUE pairs separated by commas, got {item!r}")
        try:
            number = float(value)
        except ValueError:
            raise StereocalibError(f"--known: {item!r} is not a number (NAME=VALUE)") from None
        if ALIASES.get(key, key) in ANGLES:
            number = math.radians(number)
        if key in values:
            raise StereocalibError(f"--known: {key!r} given twice")
        values[key] = number
    if not values:
        raise StereocalibError(f"--known {text!r}: no NAME=VALUE pair")
    return check_known(values, "--known")


def known_from_file(path: str | os.PathLike) -> dict[str, float]:
    """The finite fields of a calibration file (any format :func:`stereocalib.io.read_calibration` reads)."""
    from stereocalib.io import read_calibration

    rig = read_calibration(path)
    values = {k: v for k, v in rig.to_dict().items() if math.isfinite(v)}
    if not values:
        raise StereocalibError(f"{path}: the calibration file holds no parameter")
    return check_known(values, str(path))


def merge_known(*sources: tuple[str, Mapping[str, float]]) -> dict[str, float]:
    """Known values from several sources (e.g. --calib then --known); a parameter they give differently is an error."""
    out: dict[str, float] = {}
    origin: dict[str, str] = {}
    for what, values in sources:
        for name, value in values.items():
            if name in out and not math.isclose(out[name], value, rel_tol=1e-9, abs_tol=1e-12):
                raise StereocalibError(
                    f"{name}: {origin[name]} says {out[name]:g}, {what} says {value:g}; give it once"
                )
            out[name], origin[name] = value, what
    return out
