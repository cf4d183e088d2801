"""Calibration of a raw stereo rig from its own frames (issue 31; docs/design.md section 6): two cameras that were
never rectified, each its own lens, and the right camera's pose x_right = R x_left + T.

Observations, from OpenCV SIFT: in each frame, left and right keypoints matched by descriptor over the whole image
(no row gate: the pair is not rectified) and kept by a fundamental-matrix RANSAC, which needs no calibration;
between frames, the left keypoints matched as for a rectified drive (:func:`stereocalib.refine.selfcal.match_frames`).

Model: :class:`stereocalib.refine.adjustment.RawModel` on the one bundle-adjustment core. R and the direction of T
are observable from one pair with the lenses known (the essential matrix); the lenses themselves, and a rotation
about the vertical axis (toe-in, which one pair confuses with a disparity offset), need the motion of a drive: the
depths must stay consistent from frame to frame. The length of T is the unit: metric scale needs a known
baseline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from stereocalib.core.lens import Lens
from stereocalib.errors import StereocalibError
from stereocalib.refine.adjustment import RawModel, covariance_of, intrinsic_information, sandwich_covariance
from stereocalib.refine.selfcal import (
    ASPECT_SIGMA,
    FEATURES,
    MIN_PAIRS,
    StereoFeatures,
    _longest_chain,
    _problem,
    _ratio_matches,
    _sift,
    _squared_distances,
    _without_repeats,
    profiled_scale,
    robust_solve,
    select_pairs,
)

#: Least left-right matches (over all frames) for the essential matrix that starts R and T.
MIN_STEREO_MATCHES = 30
#: RANSAC threshold of the left-right fundamental matrix [px] (raw, distorted pixels: a loose one).
FUNDAMENTAL_PX = 2.0
#: RANSAC threshold of the start's essential matrix [px at the left focal length].
ESSENTIAL_PX = 1.0
#: Profile-and-solve rounds at most when the focal lengths are free, and the relative change of a focal length
#: below which they stand still (an exact rendered drive: +7.5 %, +1.5 %, +1.5 % after rounds 1, 2, 3).
RESTARTS = 4
RESTART_TOLERANCE = 1e-3
#: Rig parameters: the rotation vector of R and the direction of T.
POSE_NAMES = ("rx", "ry", "rz", "ty", "tz")


@dataclass
class RawCalibration:
    """A raw rig's calibration: ``left`` and ``right`` lenses, ``R`` (3, 3) and ``T`` (3,) with x_right = R x_left
    + T, |T| = 1 (the baseline is the unit); ``sigma`` per parameter name of :class:`RawModel` ([px], 1 for
    distortion, rad for rx ry rz, ratios for ty tz) - 0 when held; ``warnings`` and ``diagnostics``."""

    left: Lens
    right: Lens
    R: np.ndarray
    T: np.ndarray
    sigma: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)

    @property
    def rotation_deg(self) -> float:
        """Angle of R [deg]."""
        return float(np.degrees(np.arccos(np.clip((np.trace(self.R) - 1) / 2, -1.0, 1.0))))


def raw_features(left: np.ndarray, right: np.ndarray, features: int = FEATURES) -> StereoFeatures:
    """SIFT keypoints of a raw pair matched left to right anywhere in the image (mutual ratio matches) and kept by
    a fundamental-matrix RANSAC (FUNDAMENTAL_PX), which holds for any two pinhole views and nearly for distorted
    ones near the centre."""
    pl, dl = _sift(left, features)
    pr, dr = _sift(right, features)
    empty = StereoFeatures(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    if len(pl) < 8 or len(pr) < 8:
        return empty
    m = _ratio_matches(dl, dr, None, _squared_distances(dl, dr))
    if len(m) < 8:
        return empty
    F, mask = cv2.findFundamentalMat(pl[m[:, 0]], pr[m[:, 1]], cv2.FM_RANSAC, FUNDAMENTAL_PX, 0.999)
    if F is None or mask is None:
        return empty
    m = m[mask.ravel().astype(bool)]
    return StereoFeatures(pl[m[:, 0]], pr[m[:, 1]], dl[m[:, 0]])


def initial_pose(frames: Sequence[StereoFeatures], left: Lens, right: Lens) -> tuple[np.ndarray, np.ndarray, int]:
    """R and the unit T of the essential matrix of every frame's left-right matches pooled, undistorted with the
    lenses given (OpenCV's recoverPose: x_right = R x_left + T) -> (R, T, inlier count)."""
    a = np.vstack([np.column_stack(left.normalized(f.left[:, 0], f.left[:, 1])) for f in frames])
    b = np.vstack([np.column_stack(right.normalized(f.right[:, 0], f.right[:, 1])) for f in frames])
    usable = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    a, b = a[usable], b[usable]
    if len(a) < MIN_STEREO_MATCHES:
        raise StereocalibError(f"only {len(a)} left-right matches over the frames (need {MIN_STEREO_MATCHES})")
    E, mask = cv2.findEssentialMat(a, b, np.eye(3), cv2.USAC_ACCURATE, 0.999, ESSENTIAL_PX / left.fx)
    if E is None or E.shape != (3, 3):
        raise StereocalibError("no essential matrix between the left and right views")
    inliers, R, t, _ = cv2.recoverPose(E, a, b, np.eye(3), mask=mask)
    return R, t.ravel() / np.linalg.norm(t), int(inliers)


def calibrate_raw(
    frames: Sequence[StereoFeatures],
    left: Lens,
    right: Lens,
    known: Sequence[str] = (),
    prior_sigma: Mapping[str, float] | None = None,
    pose: tuple[np.ndarray, np.ndarray] | None = None,
) -> RawCalibration:
    """A raw rig from the raw features of a drive's frames (:func:`raw_features`, in order). ``left``/``right``:
    the lenses' start values (or truth); ``known``: the :class:`RawModel` names held at them (e.g. every lens
    name for a rig whose cameras are calibrated); ``prior_sigma``: name -> 1-sigma of the start value for the
    other lens parameters (a free one without it is free); ``pose``: (R, T) to start from instead of the
    essential matrix. R and T's direction are always free."""
    if left.model != right.model:
        raise StereocalibError(f"lenses {left.model} and {right.model}: both cameras need one model")
    model = RawModel(left.model)
    unknown = set(known) - set(model.names)
    if unknown:
        raise StereocalibError(
            f"unknown raw-rig parameter(s) {', '.join(sorted(unknown))}: one of {', '.join(model.names)}"
        )
    frames, _ = _without_repeats(frames)
    R0, T0, inliers = pose + (0,) if pose is not None else initial_pose(frames, left, right)
    start = model.values(left, right, R0, T0)
    values = dict(zip(model.names, start))
    fixed = {n: values[n] for n in known}
    prior_sigma = {f"{side}.aspect": ASPECT_SIGMA for side in ("left", "right")} | dict(prior_sigma or {})
    prior = {n: (values[n], prior_sigma[n]) for n in model.names if n not in fixed and n in prior_sigma}
    free = [n for n in model.names if n not in fixed]

    pairs, tried = select_pairs(frames, start, model)
    pairs, parts = _longest_chain(pairs)
    warnings = []
    if len(parts) > 1:
        warnings.append(f"the frames break into {len(parts)} parts that share no scene points; the longest is used")
    if len(pairs) < MIN_PAIRS:
        raise StereocalibError(f"only {len(pairs)} frame pair(s) share enough matched points (need {MIN_PAIRS})")
    focal = [n for n in ("left.fx", "right.fx") if n not in fixed]
    # the pose and the distortion follow the focal lengths along the profile (a held distortion bends it)
    follow = [n for n in model.names if n not in fixed and (n in POSE_NAMES or n.split(".")[1].startswith(("k", "p")))]
    rounds = 0
    for rounds in range(1, (RESTARTS if focal else 1) + 1):  # noqa: B007 (the count is reported)
        if focal:  # the joint cost has wrong basins: the focal lengths are profiled first (as in self_calibrate)
            factor = profiled_scale(pairs, start, fixed, model, focal, free=follow)
            start = tuple(v * factor if n in focal else v for n, v in zip(model.names, start))
            prior = {n: (start[model.names.index(n)] if n in focal else m, s) for n, (m, s) in prior.items()}
        problem = _problem(pairs, free, fixed, prior, model)
        problem, x, normal, solve = robust_solve(problem, pairs, start)
        # A long curved valley between the focal lengths and the distortion: the solve stops short of its floor,
        # and a new profile from where it stopped goes on. Done when the focal lengths stand still.
        solved = {**fixed, **dict(zip(free, x[: problem.k]))}
        moved = max(abs(solved[n] / dict(zip(model.names, start))[n] - 1) for n in focal) if focal else 0.0
        start = tuple(solved[n] for n in model.names)
        if moved < RESTART_TOLERANCE:
            break
    covariance = covariance_of(intrinsic_information(problem, normal))
    spread = sandwich_covariance(problem, normal)
    variance = np.maximum(np.diag(covariance), np.diag(spread))
    left_lens, right_lens, R, T = model.rig(start)  # the last round's solution
    sigma = dict.fromkeys(model.names, 0.0)
    for c, name in enumerate(free):
        sigma[name] = math.sqrt(variance[c]) if math.isfinite(variance[c]) and variance[c] >= 0 else math.inf
    loose = [n for n in free if not math.isfinite(sigma[n])]
    if loose:
        warnings.append(
            f"the drive does not pin {', '.join(loose)} (a singular information): the calibration is not usable; "
            "give what is known (--known) or a drive that turns"
        )
    diagnostics = {
        "frames": len(frames),
        "pairs": len(pairs),
        "candidate_pairs": tried,
        "essential_inliers": inliers,
        "rounds": rounds,
        "points": int(len(problem.first)),
        "outliers": int((~solve["inlier"]).sum()),
        "noise_px": solve["noise_px"],
        "rms_px": float(np.sqrt(np.mean(solve["residuals"] ** 2))),
        "rotation_sigma_deg": math.degrees(math.sqrt(sum(sigma[n] ** 2 for n in ("rx", "ry", "rz")))),
    }
    return RawCalibration(left_lens, right_lens, R, T, sigma, warnings, diagnostics)
