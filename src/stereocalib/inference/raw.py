"""A raw rig's pose from its own frames with its lenses known (issue 31): the right camera's R and T re-estimated
over a drive (:func:`stereocalib.refine.rawrig.calibrate_raw`), e.g. a rig whose factory calibration drifted.
Decodes each frame once; the metric length of T comes from the given calibration's baseline or a known one."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from stereocalib.core.images import image_size, read_pair
from stereocalib.core.lens import RawRig
from stereocalib.errors import StereocalibError
from stereocalib.refine.adjustment import RawModel
from stereocalib.refine.rawrig import RawCalibration, calibrate_raw, raw_features

#: A rig turned by less than this [deg] (or 3 of its sigmas), undistorted, T along x, is a rectified one.
RECTIFIED_DEG = 0.01


def raw_pose(
    pairs: Sequence[tuple[str | Path, str | Path]], calib: RawRig, baseline: float | None = None, progress=False
) -> tuple[RawRig, RawCalibration]:
    """The rig ``calib`` with R and T re-estimated from the raw ``pairs`` (left, right image files, in drive
    order), its lenses held; |T| = ``baseline`` [m] if given, else ``calib``'s. -> (the new rig, the solve)."""
    from tqdm import tqdm

    for path in (p for pair in pairs for p in pair):  # every size checked first, from the headers
        calib.check_image_size(image_size(path), str(path))
    frames = []
    for left, right in tqdm(pairs, disable=not progress, file=sys.stderr, desc="features", unit="pair"):
        frames.append(raw_features(*read_pair(left, right)))
    known = [n for n in RawModel(calib.model).names if n.startswith(("left.", "right."))]
    result = calibrate_raw(frames, calib.left, calib.right, known=known)
    length = calib.baseline if baseline is None else float(baseline)
    if not (math.isfinite(length) and length > 0):
        raise StereocalibError(f"baseline {length}: the metric length of T must be a positive number of metres")
    rig = RawRig(result.left, result.right, result.R, result.T * length, calib.width, calib.height)
    note = rectified_note(result)
    if note:
        result.warnings.append(note)
    return rig, result


def rectified_note(result: RawCalibration) -> str | None:
    """The line saying a raw rig is a rectified one already (no distortion, R = I and T along x within 3 sigmas or
    RECTIFIED_DEG), or None."""
    angle = math.degrees(float(np.linalg.norm(cv2.Rodrigues(result.R)[0])))
    tx = abs(result.T[0])
    straight = (
        abs(result.T[1]) / tx < 3 * result.sigma["ty"] + 1e-3 and abs(result.T[2]) / tx < 3 * result.sigma["tz"] + 1e-2
    )
    undistorted = not any(result.left.coefficients) and not any(result.right.coefficients)
    if undistorted and straight and angle < max(3 * result.diagnostics["rotation_sigma_deg"], RECTIFIED_DEG):
        return (
            f"the pair looks rectified already (rotation {angle:.4f} deg, no distortion, T along x): `predict` "
            "without --raw calibrates it with the network and the ground plane"
        )
    return None


def raw_json(rig: RawRig, result: RawCalibration, previous: RawRig) -> dict:
    """The JSON of a raw rig's pose estimate: cameras (K, D, lens), R and T (OpenCV: x_right = R x_left + T, m),
    their sigmas (rotation vector components in deg; T's direction ty, tz as ratios), the change of rotation from
    ``previous`` (rotation vector, deg), warnings and what came from where."""

    def camera(lens) -> dict:
        return {"lens": lens.model, "K": lens.K.tolist(), "D": lens.D.tolist()}

    def finite(x: float) -> float | None:  # JSON holds no NaN or infinity
        return float(x) if math.isfinite(x) else None

    change = cv2.Rodrigues(rig.R @ previous.R.T)[0].ravel()
    return {
        "image_size": [rig.width, rig.height],
        "left": camera(rig.left),
        "right": camera(rig.right),
        "R": rig.R.tolist(),
        "T": rig.T.tolist(),
        "rotation_deg": float(np.degrees(np.linalg.norm(cv2.Rodrigues(rig.R)[0]))),
        "rotation_change_deg": np.degrees(change).tolist(),
        "sigma": {
            **{f"{n}_deg": finite(math.degrees(result.sigma[n])) for n in ("rx", "ry", "rz")},
            "ty": finite(result.sigma["ty"]),
            "tz": finite(result.sigma["tz"]),
        },
        "source": {"lenses": "known (--calib)", "R": "drive", "T direction": "drive", "baseline": "known"},
        "warnings": list(result.warnings),
        "diagnostics": {
            k: (finite(v) if isinstance(v, float) else v)
            for k, v in result.diagnostics.items()
            if isinstance(v, int | float | str)
        },
    }
