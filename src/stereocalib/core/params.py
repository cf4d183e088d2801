"""Names, units and order of the calibration parameters (docs/design.md section 1).

One place for the parameter vocabulary every module shares: the rig fields, the paper's per-sample proxy
variable (disparity at the reference pixel) and the derived 3D point (X, Y, Z).
"""

from __future__ import annotations

#: Fields of :class:`stereocalib.StereoRig`, in order. Units: px, px, px, px, m, m, m, m, rad, rad, rad.
RIG_FIELDS: tuple[str, ...] = ("fx", "fy", "u0", "v0", "baseline", "tx", "ty", "tz", "pitch", "yaw", "roll")

#: The paper's ten predicted parameters (Table 1 columns), in the paper's order.
PAPER_PARAMS: tuple[str, ...] = ("fx", "fy", "u0", "v0", "baseline", "disparity", "tx", "ty", "tz", "pitch")

#: Everything a network predicts by default: the paper's ten, the two extra angles, then X, Y, Z.
ALL_PARAMS: tuple[str, ...] = PAPER_PARAMS + ("yaw", "roll")
POINT: tuple[str, ...] = ("X", "Y", "Z")
OUTPUTS: tuple[str, ...] = ALL_PARAMS + POINT

#: The left camera's intrinsics (px); with the baseline, what a rectified pair's geometry needs given.
INTRINSICS: tuple[str, ...] = ("fx", "fy", "u0", "v0")
STEREO: tuple[str, ...] = INTRINSICS + ("baseline",)
#: What a ground-plane fit observes: pitch, roll (rad) and the camera height tz (m).
GROUND_POSE: tuple[str, ...] = ("pitch", "roll", "tz")

ANGLES: frozenset[str] = frozenset({"pitch", "yaw", "roll"})

UNITS: dict[str, str] = {
    "fx": "px",
    "fy": "px",
    "u0": "px",
    "v0": "px",
    "disparity": "px",
    "baseline": "m",
    "tx": "m",
    "ty": "m",
    "tz": "m",
    "X": "m",
    "Y": "m",
    "Z": "m",
    "pitch": "rad",
    "yaw": "rad",
    "roll": "rad",
}
