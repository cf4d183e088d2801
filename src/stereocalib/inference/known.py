"""Known values: what the user already knows of the rig (docs/design.md section 5).

``--known fx=721.5,fy=721.5,u0=609.6,v0=172.9,baseline=0.5327`` on the command line: px for fx, fy, u0, v0; m for
baseline, tx, ty, tz (``height`` is tz); degrees for pitch, yaw, roll. In the API (``known={...}``) angles are in
radians like everywhere else in the library. ``--calib FILE`` takes the known values from any calibration file
the package reads (:func:`stereocalib.io.read_calibration`): every field the file holds. ``doffs`` (px, the right
camera's principal-point offset; Middlebury calib.txt files hold it) is not a rig field: :func:`split_doffs`.

Known values come back exactly, with sigma 0; they are the prior of the geometry, so the ground plane turns known
intrinsics into pitch, roll and height, a known baseline into the height and a known height into the baseline.
A known fx without fy means square pixels (fy = fx), and the other way round (:func:`implied_known`). Values that
are almost surely a unit mistake (a baseline in millimetres, a focal length in mm) are warned about
(:func:`unit_warnings`), and a network estimate far from a known value is a contradiction said aloud
(:func:`contradiction_warnings`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping

from stereocalib.core.params import ANGLES, RIG_FIELDS, UNITS
from stereocalib.errors import StereocalibError

#: Names accepted besides the rig fields, and what they mean.
ALIASES = {"height": "tz"}
#: Fields that must be > 0.
POSITIVE = ("fx", "fy", "baseline")
#: Not a rig field: the right camera's principal-point offset cx1 - cx0 [px] (Middlebury's ``doffs``), accepted by
#: parse_known and known_from_file and split off by :func:`split_doffs` (Calibrator.predict's ``doffs``).
DOFFS = "doffs"
#: Plausible ranges; outside them a value is almost surely in the wrong unit (mm for m, mm for px). A stereo
#: baseline [m] (automotive rigs 0.1-1 m, wide-baseline 1-2 m), a mounting height [m] (cars, trucks, masts):
BASELINE_MAX_M = 5.0
HEIGHT_MAX_M = 10.0
#: A focal length [px] between these multiples of the image width (HFoV about 175 deg and 2.9 deg).
FOCAL_PER_WIDTH = (0.1, 20.0)
#: A network estimate further than this many of its sigmas from a known value contradicts it.
CONTRADICTION_SIGMAS = 3.0


def check_known(values: Mapping[str, float], what: str = "known values") -> dict[str, float]:
    """Validate known values in library units (px, m, rad): names, finiteness, signs, contradictions."""
    out: dict[str, float] = {}
    for key, value in values.items():
        name = ALIASES.get(key, key)
        if name not in RIG_FIELDS:
            raise StereocalibError(
                f"{what}: unknown parameter {key!r}; known ones: {', '.join(RIG_FIELDS)} (and height = tz)"
            )
        number = _finite(key, value, what)
        if name in POSITIVE and number <= 0:
            raise StereocalibError(f"{what}: {key}={value} must be > 0")
        if name in out and out[name] != number:
            raise StereocalibError(f"{what}: {name} given twice with different values ({out[name]:g} and {number:g})")
        out[name] = number
    if "fx" in out and "fy" in out and not 0.2 <= out["fx"] / out["fy"] <= 5.0:
        ratio = out["fx"] / out["fy"]
        raise StereocalibError(f"{what}: fx / fy = {ratio:.3g} is not a camera's pixel aspect; check fx and fy")
    return out


def implied_known(known: Mapping[str, float]) -> tuple[dict[str, float], dict[str, str]]:
    """Known values with what they imply: a known fx alone means square pixels (fy = fx), a known fy alone fx = fy.
    Returns (values, {implied name: its source}); a user with non-square pixels gives both."""
    values, implied = dict(known), {}
    for name, other in (("fy", "fx"), ("fx", "fy")):
        if other in values and name not in values:
            values[name] = values[other]
            implied[name] = f"known {other} (square pixels)"
    return values, implied


def unit_warnings(known: Mapping[str, float], width: int) -> list[str]:
    """Warnings for known values (px, m, rad) that are almost surely in the wrong unit, for images ``width`` px
    wide: a baseline over BASELINE_MAX_M, a height over HEIGHT_MAX_M, a focal length outside FOCAL_PER_WIDTH."""
    found = []
    if known.get("baseline", 0.0) > BASELINE_MAX_M:
        found.append(
            f"known baseline {known['baseline']:g} m is over {BASELINE_MAX_M:g} m: millimetres? Give metres "
            f"(e.g. baseline={known['baseline'] / 1000:g})"
        )
    if abs(known.get("tz", 0.0)) > HEIGHT_MAX_M:
        found.append(f"known height {known['tz']:g} m is over {HEIGHT_MAX_M:g} m: millimetres or cm? Give metres")
    low, high = FOCAL_PER_WIDTH
    for name in ("fx", "fy"):
        if name in known and not low * width <= known[name] <= high * width:
            found.append(
                f"known {name} {known[name]:g} px is {known[name] / width:.3g}x the image width ({width} px): a "
                "focal length in mm, or for another resolution? Give it in pixels of these images"
            )
    return found


#: The values a result takes from the network unless known: what a contradicted network would still decide.
NETWORK_DECIDES = ("fx", "fy", "u0", "v0", "baseline")


def contradiction_warnings(
    network: Mapping[str, float], sigma: Mapping[str, float], known: Mapping[str, float]
) -> list[str]:
    """One warning per known value that the network's own estimate misses by more than CONTRADICTION_SIGMAS of
    its sigma (same units), while some of NETWORK_DECIDES still come from the network: the images may not be the
    ones the calibration belongs to (resized, cropped), or the scene is unlike the training streets, and those
    values are suspect too. With all of them known the network decides nothing that matters: no warning."""
    suspect = [n for n in NETWORK_DECIDES if n not in known]
    found = []
    for name, value in known.items():
        estimate, s = network.get(name, math.nan), sigma.get(name, math.nan)
        if not (suspect and math.isfinite(estimate) and math.isfinite(s) and s > 0):
            continue
        if abs(estimate - value) > CONTRADICTION_SIGMAS * s:
            unit, scale = (" deg", 180 / math.pi) if name in ANGLES else (f" {UNITS[name]}", 1.0)
            found.append(
                f"the network's {name} ({estimate * scale:.4g}{unit}) contradicts the known {value * scale:.4g}{unit} "
                f"(more than {CONTRADICTION_SIGMAS:g} sigma off): are the images resized or cropped from the "
                f"calibrated ones? The known value is used; {', '.join(suspect)} from the network are suspect"
            )
    return found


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
    doffs = values.pop(DOFFS, None)
    out = check_known(values, "--known")
    if doffs is not None:
        out[DOFFS] = check_doffs(doffs, "--known")
    return out


def known_from_file(path: str | os.PathLike) -> dict[str, float]:
    """The finite fields of a calibration file (any format :func:`stereocalib.io.read_calibration` reads)."""
    from stereocalib.io import read_calibration

    rig = read_calibration(path)
    values = {k: v for k, v in rig.to_dict().items() if math.isfinite(v)}
    if not values:
        raise StereocalibError(f"{path}: the calibration file holds no parameter")
    out = check_known(values, str(path))
    if "doffs_px" in rig.extra:  # a Middlebury calib.txt (stereocalib.io.middlebury)
        out[DOFFS] = check_doffs(rig.extra["doffs_px"], str(path))
    return out


def check_doffs(value: float, what: str = "known values") -> float:
    """A right-camera principal-point offset ``doffs`` (px): a finite number."""
    return _finite(DOFFS, value, what)


def _finite(key: str, value, what: str) -> float:
    """``value`` of the known value ``key`` as a finite float, or a one-line StereocalibError naming ``what``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise StereocalibError(f"{what}: {key}={value!r} is not a number") from None
    if not math.isfinite(number):
        raise StereocalibError(f"{what}: {key}={value} is not a finite number")
    return number


def split_doffs(known: Mapping[str, float]) -> tuple[dict[str, float], float]:
    """(the known rig values, doffs in px (0 when not given)): :func:`parse_known`, :func:`known_from_file` and
    :func:`merge_known` carry ``doffs`` beside the rig fields; the Calibrator takes it as its own argument."""
    values = dict(known)
    return values, float(values.pop(DOFFS, 0.0))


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
