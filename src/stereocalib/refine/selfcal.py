"""Self-calibration of a rectified stereo rig from its own motion over a drive (docs/design.md section 6).

Why it works: triangulating with a wrong focal length stretches depth (Z = fx b / d while X and Y scale with
1 / d only), so the structure seen in two frames can no longer be moved rigidly onto itself once the rig
rotates between them. A turn makes fx, u0 and v0 observable; a straight drive leaves fx almost free.

Observations, from OpenCV SIFT: in each frame, left and right keypoints matched on the same row (the pair is
rectified; disparity d = u_left - u_right > 0); between frames i and j, the stereo-matched left keypoints matched
by descriptor and kept by a fundamental-matrix RANSAC, which needs no intrinsics. A point seen in both views of
both frames gives eight image coordinates.

Model, with the baseline as the unit of length (translations are in baselines; metric scale comes later from a
known or estimated baseline): a point's parameters are its normalised left coordinates (x, y) = (X / Z, Y / Z)
and inverse depth w = 1 / Z in frame i; its pixels are u = fx x + u0, v = a fx y + v0 with a = fy / fx, in the
right camera (one baseline along x) u_r = fx (x - w) + u0 + doffs; frame j sees R X + t. ``doffs`` is the pair's
disparity offset: a residual toe-in of the rectification or unequal principal points, which real rigs have and
rendered ones do not (see DOFFS_SIGMA). The unknowns are the shared intrinsics (fx, a, u0, v0, doffs), one motion
(rotation vector, t) per frame pair and three parameters per point. Prior values (the network's, with its sigmas)
enter as residuals (value - prior) / sigma; known values are held fixed; the aspect a has a prior of 1 +-
``ASPECT_SIGMA`` (square pixels) unless fy is known or pixels are declared square (a = 1 exactly).

Solver: the bundle-adjustment core of :mod:`stereocalib.refine.adjustment` with its rectified rig model. It starts
from an fx profile of held adjustments, solves jointly under a Cauchy loss, drops badly fitting pairs and outlying
points, and ends under a Huber loss. The information of the intrinsics is the Schur complement at the solution
(noise estimated from the residuals), checked by the sandwich covariance of the pairs' scores and calibrated on
rendered drives (``SIGMA_SCALE``); how much of it the motion supplies, the observability, is ``data_sigma``: each
intrinsic's sigma with its own prior taken out.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from stereocalib.refine.adjustment import (
    RECTIFIED,
    Normal,
    Problem,
    adjust,
    cartesian,
    covariance_of,
    intrinsic_information,
    noise_sigma,
    restricted,
    rotation_angles_deg,
    sandwich_covariance,
)

#: SIFT keypoints per image.
FEATURES = 2000
#: SIFT contrast threshold (OpenCV default 0.04): lower, to find keypoints on weakly textured walls and roads.
SIFT_CONTRAST = 0.02
#: Lowe's ratio for descriptor matches.
RATIO = 0.8
#: A stereo match's rows may differ by this much (px) on a rectified pair.
MAX_ROW_DIFFERENCE_PX = 1.5
#: Smallest disparity (px) of a point used: nearer to infinity, depth says nothing.
MIN_DISPARITY_PX = 0.5
#: Frames i + 1 ... i + MAX_GAP are the candidates to pair with frame i.
MAX_GAP = 4
#: Matches (four views each) a frame pair needs to be used; pairs with more keep a random ``MAX_POINTS`` of them.
MIN_PAIR_POINTS = 20
MAX_POINTS = 250
#: Two frames whose keypoints all lie within this [px] of each other are one image twice (a frozen camera).
REPEAT_PX = 0.01
#: Frame pairs the bundle adjustment needs.
MIN_PAIRS = 3
#: Prior sigma of the aspect fy / fx (square pixels, to a fraction of a percent on real sensors).
ASPECT_SIGMA = 0.005
#: A parameter counts as constrained by the motion when its data-only sigma is below this fraction of the prior's
#: and below ``MAX_DATA_SIGMA`` (fx: relative to fx; u0, v0: relative to the image width). Weaker information is
#: not used: along a nearly degenerate direction the cost is flat far beyond its local curvature (a straight
#: drive's fx), so a linearised sigma would promise what the drive does not hold.
CONSTRAINED_FRACTION = 0.5
MAX_DATA_SIGMA = 0.05
#: Largest rotation between paired frames (deg) below which the drive is too straight for any intrinsic: without a
#: turn, a principal-point shift is nearly a rotation of the camera frame, as a focal-length change is nearly a
#: rescaling of the translations, and an estimate along those directions follows the noise and the prior's error.
MIN_ROTATION_DEG = 2.0
#: A pair whose median |residual| exceeds this multiple of the pairs' median is dropped (wrong motion or matches).
BAD_PAIR_FACTOR = 3.0
#: The sigmas' calibration on rendered turning drives: the statistical variance (the larger of the formal and the
#: sandwich covariance) becomes (SIGMA_SCALE x sigma)^2 + SIGMA_FLOOR_PX^2 [px]. Fitted by maximum likelihood by
#: ``python bench/selfcal.py --seed 11 --fit-sigma`` on 20 drives of render seed 11 (bench/results/selfcal_sigma/);
#: checked on the 20 drives of seed 7 by ``bench/selfcal.py``. Both resampling estimates of the scatter (a 5-group
#: jackknife over pairs and the sandwich) fall short of the errors: what every pair of a drive shares (the
#: rendering's and the matcher's systematic errors) no resampling of pairs can see; the floors are that part.
SIGMA_SCALE = {"fx": 1.01, "u0": 1.18, "v0": 0.91}
SIGMA_FLOOR_PX = {"fx": 0.41, "u0": 0.37, "v0": 1.01}
#: Residuals beyond this many noise sigmas are outliers (dropped before the final solve).
OUTLIER_SIGMAS = 5.0
#: Focal lengths tried to initialise the adjustment: prior fx times FOCAL_GRID by PnP; then a profile of held
#: adjustments from that guess in steps of PROFILE_STEP (relative) over PROFILE_RANGE, on PROFILE_POINTS a pair.
FOCAL_GRID = np.geomspace(0.4, 2.5, 29)
PROFILE_STEP = 0.04
PROFILE_RANGE = (0.6, 1.7)
PROFILE_POINTS = 80

INTRINSICS = RECTIFIED.names
#: Prior sigma [px] of the pair's disparity offset ``doffs``: what a rectified pair's residual toe-in (a rotation
#: of the right camera about the vertical axis, doffs = fx x angle) or unequal principal points add to every
#: disparity. Free by default: on the real Karlsruhe drive it comes out 1.60 +- 0.06 px, and held at 0 it pushed
#: u0 +22 px off (a disparity offset moves u0 by about 13 px per px there); rendered drives have none.
DOFFS_SIGMA = 1.0
#: Relative sigma of a self-calibrated focal length that real drives add beyond the adjustment's statistics (added in
#: quadrature; ``statistical_sigma`` in the diagnostics is without it): the rms of the fx errors measured on real
#: turning drives so far, Karlsruhe 0023 +5.8 % (statistical sigma 0.07 %) and a KITTI turn +0.2 % (issue 30), so
#: n = 2 and a cause not found (neither a residual distortion k1 nor a free aspect moved Karlsruhe's fx; COLMAP on
#: the same frames is +2.9 to +3.9 % off too). Rendered drives have no such error (fx median 0.27 %).
REAL_DRIVE_FOCAL_SIGMA = 0.041
#: A measured disparity offset [px] above this (and above 3 sigma) is reported and used by the sequence's ground
#: plane: 0.3 px is a 10 % depth error at a disparity of 3 px (about 130 m for KITTI's rig).
DOFFS_REPORTED_PX = 0.3
#: Observation keys are frame * KEY_STRIDE + keypoint index.
KEY_STRIDE = 1 << 32


@dataclass
class StereoFeatures:
    """Stereo-matched keypoints of one frame: left (u, v), right (u, v) [px], SIFT descriptors of the left ones;
    and ``offsets``: (N, 4) [u_left, v_left, u_left - u_right, v_left - v_right] of the mutual ratio matches found
    without the row gate, for the rectification health (empty when not computed)."""

    left: np.ndarray
    right: np.ndarray
    descriptors: np.ndarray
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


@dataclass
class FramePair:
    """Points seen in both views of frames i and j: (N, 4) arrays [u_left, v_left, u_right, v_right] in each, and
    (N, 2) keys (frame, keypoint index) of the observations in frame i and in frame j."""

    i: int
    j: int
    first: np.ndarray
    second: np.ndarray
    keys: np.ndarray
    rotation_deg: float = math.nan

    def subset(self, keep: np.ndarray) -> None:
        self.first, self.second, self.keys = self.first[keep], self.second[keep], self.keys[keep]


@dataclass
class SelfCalibration:
    """The intrinsics a drive gives. values / sigma: fx, fy, u0, v0 [px] (posterior: motion and prior together);
    data_sigma: what the motion alone pins them to (inf when it does not); constrained: data_sigma below half the
    prior's; warnings: one line each; diagnostics: pairs, points, rotations, residual and timing."""

    values: dict[str, float]
    sigma: dict[str, float]
    data_sigma: dict[str, float]
    constrained: dict[str, bool]
    warnings: list[str] = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)


def _grey(image: np.ndarray) -> np.ndarray:
    """uint8 grey image of an HxW or HxWx3 uint8 array."""
    image = np.asarray(image)
    if image.ndim == 3:
        return cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2GRAY)
    return image


def _sift(image: np.ndarray, features: int) -> tuple[np.ndarray, np.ndarray]:
    sift = cv2.SIFT_create(nfeatures=features, contrastThreshold=SIFT_CONTRAST, enable_precise_upscale=True)
    keypoints, descriptors = sift.detectAndCompute(_grey(image), None)
    if descriptors is None or len(keypoints) < 2:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    return np.array([k.pt for k in keypoints], dtype=np.float64), descriptors


def _squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) squared L2 distances between descriptor sets, from one matrix product."""
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2 * a @ b.T, 0)


def _ratio_matches(a: np.ndarray, b: np.ndarray, allowed: np.ndarray | None = None, d2=None) -> np.ndarray:
    """(M, 2) index pairs of mutual nearest neighbours between descriptor sets (L2) that pass the ratio test, among
    the candidate pairs ``allowed`` (an (len(a), len(b)) mask; default all). ``d2``: the squared distances if
    already known."""
    if len(a) < 2 or len(b) < 2:
        return np.zeros((0, 2), int)
    d2 = _squared_distances(a, b) if d2 is None else d2
    if allowed is not None:
        d2 = np.where(allowed, d2, np.inf)
    nearest = np.argpartition(d2, 1, axis=1)[:, :2]
    first, second = np.take_along_axis(d2, nearest, 1).T
    best = np.where(first > second, nearest[:, 1], nearest[:, 0])
    first, second = np.minimum(first, second), np.maximum(first, second)
    rows = np.arange(len(a))
    keep = np.isfinite(first) & (first < RATIO**2 * second) & (np.argmin(d2, axis=0)[best] == rows)
    return np.stack([rows[keep], best[keep]], axis=1)


def stereo_features(left: np.ndarray, right: np.ndarray, features: int = FEATURES) -> StereoFeatures:
    """SIFT keypoints of a rectified pair matched left to right among the right keypoints on the same row
    (|dv| <= MAX_ROW_DIFFERENCE_PX) with disparity >= MIN_DISPARITY_PX: the ratio test runs over those candidates
    only, so a facade's repeated windows elsewhere in the image do not veto a match. The same descriptors matched
    without the gate give ``offsets`` (what a drifted rectification shows)."""
    pl, dl = _sift(left, features)
    pr, dr = _sift(right, features)
    if len(pl) < 2 or len(pr) < 2:
        return StereoFeatures(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    d2 = _squared_distances(dl, dr)
    allowed = (np.abs(pl[:, None, 1] - pr[None, :, 1]) <= MAX_ROW_DIFFERENCE_PX) & (
        pl[:, None, 0] - pr[None, :, 0] >= MIN_DISPARITY_PX
    )
    m = _ratio_matches(dl, dr, allowed, d2)
    loose = _ratio_matches(dl, dr, None, d2)
    offsets = np.hstack([pl[loose[:, 0]], pl[loose[:, 0]] - pr[loose[:, 1]]])
    return StereoFeatures(pl[m[:, 0]], pr[m[:, 1]], dl[m[:, 0]], offsets)


def match_frames(a: StereoFeatures, b: StereoFeatures, i: int = 0, j: int = 1) -> FramePair | None:
    """The points two frames share (descriptor matches kept by a fundamental-matrix RANSAC, 1 px), or None if
    fewer than ``MIN_PAIR_POINTS``."""
    m = _ratio_matches(a.descriptors, b.descriptors)
    if len(m) < MIN_PAIR_POINTS:
        return None
    pa, pb = a.left[m[:, 0]], b.left[m[:, 1]]
    # A pure translation with nothing moving leaves F degenerate only for coplanar points; the street never is.
    F, mask = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 1.0, 0.999)
    if F is None or mask is None:
        return None
    keep = mask.ravel().astype(bool)
    if keep.sum() < MIN_PAIR_POINTS:
        return None
    m = m[keep]
    first = np.hstack([a.left[m[:, 0]], a.right[m[:, 0]]])
    second = np.hstack([b.left[m[:, 1]], b.right[m[:, 1]]])
    keys = np.stack([i * KEY_STRIDE + m[:, 0], j * KEY_STRIDE + m[:, 1]], axis=1)
    return FramePair(i, j, first, second, keys)


# --- the start -----------------------------------------------------------------------------------------------
def _initial_motion(pair: FramePair, intrinsics, model=RECTIFIED) -> tuple[np.ndarray, float]:
    """Motion of frame i to frame j by PnP from frame i's triangulated points (``model``'s, with its parameters
    ``intrinsics``), and its mean squared residual (capped at 100 px^2 a point)."""
    X = cartesian(model.points(intrinsics, pair.first))
    K, seen = model.ideal_left(intrinsics, pair.second[:, :2])
    usable = np.all(np.isfinite(seen), axis=1)
    X, seen = X[usable], seen[usable]
    if len(X) < 6:
        return np.zeros(6), math.inf
    # RANSAC (threshold 1 % of the image width: the prior intrinsics may be far off), then all points refined.
    threshold = 0.01 * max(2.0 * abs(K[0, 2]), 100.0)
    ok, rvec, tvec, _ = cv2.solvePnPRansac(
        X, seen, K, None, iterationsCount=200, reprojectionError=threshold, flags=cv2.SOLVEPNP_EPNP
    )
    if ok:
        ok, rvec, tvec = cv2.solvePnP(X, seen, K, None, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return np.zeros(6), math.inf
    projected, _ = cv2.projectPoints(X, rvec, tvec, K, None)
    err = np.sum((projected.reshape(-1, 2) - seen) ** 2, axis=1)
    return np.concatenate([rvec.ravel(), tvec.ravel()]), float(np.mean(np.minimum(err, 100.0)))


def _focal_guess(pairs: Sequence[FramePair], intrinsics) -> float:
    """The focal length of ``FOCAL_GRID`` x prior fx whose PnP motions explain the pairs best."""
    fx, *rest = intrinsics
    costs = [sum(_initial_motion(p, (fx * s, *rest))[1] for p in pairs) for s in FOCAL_GRID]
    return float(fx * FOCAL_GRID[int(np.argmin(costs))])


def _profiled_focal(pairs: Sequence[FramePair], intrinsics, fixed: dict[str, float]) -> float:
    """The fx with the lowest held-adjustment cost on a continuation profile around the PnP guess (see
    :func:`self_calibrate`)."""
    guess = _focal_guess(_point_subset(pairs), intrinsics)
    return intrinsics[0] * profiled_scale(pairs, intrinsics, fixed, RECTIFIED, ("fx",), guess=guess / intrinsics[0])


def _point_subset(pairs: Sequence[FramePair]) -> list[FramePair]:
    """Copies of the pairs with PROFILE_POINTS of their points each (a fixed random choice)."""
    rng = np.random.default_rng(0)
    subset = []
    for p in pairs:
        keep = np.sort(rng.choice(len(p.first), min(PROFILE_POINTS, len(p.first)), replace=False))
        subset.append(replace(p))
        subset[-1].subset(keep)
    return subset


def profiled_scale(
    pairs: Sequence[FramePair], start, fixed: dict[str, float], model, scaled: Sequence[str], free=(), guess=1.0
) -> float:
    """The factor on the ``scaled`` parameters (focal lengths) of ``model``'s parameter tuple ``start`` with the
    lowest held-adjustment cost: motions and points (and the parameters ``free``) adjusted with the others held
    (Cauchy loss, PROFILE_POINTS a pair), the factor stepped by PROFILE_STEP from ``guess`` up and down over
    PROFILE_RANGE, each step warm-started from its neighbour so the motions follow it smoothly."""
    subset = _point_subset(pairs)
    base = {**dict(zip(model.names, start)), **fixed}
    up = int(math.log(PROFILE_RANGE[1]) / math.log1p(PROFILE_STEP))
    down = int(-math.log(PROFILE_RANGE[0]) / math.log1p(PROFILE_STEP))
    profile: dict[float, float] = {}
    for direction, steps in ((1, up), (-1, down)):
        x = None
        for n in range(steps + 1):
            factor = guess * (1 + PROFILE_STEP) ** (direction * n)
            values = {**base, **{name: base[name] * factor for name in scaled}}
            held = _problem(subset, list(free), {k: v for k, v in values.items() if k not in free}, {}, model)
            if x is None:
                x = _initial_vector(held, subset, tuple(values[k] for k in model.names))
            x, cost, _ = adjust(held, x, 1.0, iterations=10, loss="cauchy")
            profile[factor] = cost
    return min(profile, key=profile.get)


def select_pairs(frames: Sequence[StereoFeatures], intrinsics, model=RECTIFIED) -> tuple[list[FramePair], int]:
    """For each frame i, the partner among i + 1 ... i + MAX_GAP that shares the most points (at least
    MIN_PAIR_POINTS; capped at MAX_POINTS), with its rotation by PnP with the prior intrinsics; and the number of
    candidate pairs tried. Reliable matches first: the rotation that makes the intrinsics observable comes from
    the turn itself, frame by frame."""
    chosen: list[FramePair] = []
    tried = 0
    for i in range(len(frames)):
        best = None
        for j in range(i + 1, min(i + 1 + MAX_GAP, len(frames))):
            tried += 1
            pair = match_frames(frames[i], frames[j], i, j)
            if pair is None:
                continue
            motion, _ = _initial_motion(pair, intrinsics, model)
            pair.rotation_deg = float(rotation_angles_deg(motion[None, :3])[0])
            if best is None or len(pair.first) > len(best.first):
                best = pair
        if best is not None:
            if len(best.first) > MAX_POINTS:
                best.subset(np.sort(np.random.default_rng(best.i).choice(len(best.first), MAX_POINTS, replace=False)))
            chosen.append(best)
    return chosen, tried


def _without_repeats(frames: Sequence[StereoFeatures]) -> tuple[list[StereoFeatures], list[int]]:
    """The frames without those whose keypoints repeat the previous kept frame's (same count, every left keypoint
    within REPEAT_PX): a frozen camera adds no motion, and a partner that shares every point would be chosen
    over the real next frame. -> (kept frames, indices of the repeats)."""
    kept, repeats = [], []
    for index, frame in enumerate(frames):
        last = kept[-1] if kept else None
        if (last is not None and len(frame.left) == len(last.left) and len(frame.left)
                and np.abs(frame.left - last.left).max() <= REPEAT_PX):  # fmt: skip
            repeats.append(index)
        else:
            kept.append(frame)
    return kept, repeats


def _longest_chain(pairs: Sequence[FramePair]) -> tuple[list[FramePair], list[tuple[int, int]]]:
    """The pairs of the longest run of frames linked by shared points, and every run's (first, last) frame."""
    parts: list[list[FramePair]] = []
    for pair in sorted(pairs, key=lambda p: p.i):
        if parts and pair.i <= max(p.j for p in parts[-1]):
            parts[-1].append(pair)
        else:
            parts.append([pair])
    spans = [(part[0].i, max(p.j for p in part)) for part in parts]
    longest = max(parts, key=lambda part: max(p.j for p in part) - part[0].i, default=[])
    return longest, spans


def _problem(pairs: Sequence[FramePair], free, fixed, prior, model=RECTIFIED) -> Problem:
    first = np.vstack([p.first for p in pairs])
    second = np.vstack([p.second for p in pairs])
    keys = np.vstack([p.keys for p in pairs])
    index = np.concatenate([np.full(len(p.first), k) for k, p in enumerate(pairs)])
    return Problem(first, second, keys, index, len(pairs), free, fixed, prior, model)


def _initial_vector(problem: Problem, pairs: Sequence[FramePair], intrinsics) -> np.ndarray:
    """The start [free parameters, PnP motions, triangulated points] from the model's parameter tuple."""
    values = dict(zip(problem.model.names, intrinsics))
    motions = np.concatenate([_initial_motion(p, intrinsics, problem.model)[0] for p in pairs])
    points = problem.model.points(intrinsics, problem.first)
    return np.concatenate([[values[n] for n in problem.free], motions, points.ravel()])


def robust_solve(problem: Problem, pairs: Sequence[FramePair], start) -> tuple[Problem, np.ndarray, Normal, dict]:
    """The adjustment of ``problem`` (its pairs ``pairs``) from the model's parameter tuple ``start``: the motions
    and points first with the parameters held (Cauchy loss), then all jointly (Cauchy); the noise from the
    residuals; pairs that fit badly (a wrong motion or wrong matches) and outlying points dropped; then the final
    solves under the Huber loss at that noise. -> (the problem of the inliers, its solution, its normal equations,
    {noise_px, inlier (mask over the given points), bad_pairs (mask over the pairs), residuals})."""
    names = problem.model.names
    held = _problem(pairs, [], {**dict(zip(names, start)), **problem.fixed}, {}, problem.model)
    x, _, _ = adjust(held, _initial_vector(held, pairs, start), 1.0, loss="cauchy")
    x = np.concatenate([[dict(zip(names, start))[n] for n in problem.free], x])
    x, _, _ = adjust(problem, x, 1.0, loss="cauchy")
    r = problem.residuals(x)
    noise = noise_sigma(r, x.size)
    per_pair = np.array([np.median(np.abs(r[problem.pair_index == p])) for p in range(problem.n_pairs)])
    bad_pairs = per_pair > BAD_PAIR_FACTOR * np.median(per_pair)
    inlier = np.all(np.abs(r) < OUTLIER_SIGMAS * noise, axis=1) & ~bad_pairs[problem.pair_index]
    problem, x = restricted(problem, x, inlier)
    x, _, _ = adjust(problem, x, noise)
    noise = noise_sigma(problem.residuals(x), x.size)
    x, _, normal = adjust(problem, x, noise)
    report = {"noise_px": noise, "inlier": inlier, "bad_pairs": bad_pairs, "residuals": problem.residuals(x)}
    return problem, x, normal, report


def self_calibrate(
    frames: Sequence[StereoFeatures],
    prior: Mapping[str, float],
    prior_sigma: Mapping[str, float],
    width: int,
    known: Mapping[str, float] | None = None,
    square_pixels: bool = False,
    stage: Callable[[str], None] | None = None,
    doffs_sigma: float = DOFFS_SIGMA,
) -> SelfCalibration:
    """Intrinsics (fx, fy, u0, v0 at the images' resolution) from the stereo features of a drive's frames, in
    order. prior / prior_sigma: the network's values and 1-sigmas (section-1 units); width: the images' [px];
    known: values held fixed; square_pixels: fy = fx exactly; stage: called with the name of each step as it
    starts (for progress display: matching, profile, adjustment). Unconstrained parameters come back at
    the prior with the prior's sigma."""
    t0 = time.perf_counter()
    stage = stage or (lambda name: None)
    stage("matching")
    known = dict(known or {})
    names = ("fx", "fy", "u0", "v0")
    start = {n: float(known.get(n, prior[n])) for n in names}
    start_aspect = start["fy"] / start["fx"] if "fy" in known and "fx" in known else 1.0
    intrinsics = (start["fx"], start_aspect, start["u0"], start["v0"], 0.0)
    if all(n in known for n in ("fx", "u0", "v0")) and ("fy" in known or square_pixels):
        return SelfCalibration(  # nothing left to calibrate: the motion is not needed
            values=start,
            sigma=dict.fromkeys(names, 0.0),
            data_sigma=dict.fromkeys(names, math.inf),
            constrained=dict.fromkeys(names, False),
            warnings=[],
            diagnostics={"frames": len(frames), "pairs": 0, "skipped": "all intrinsics known", "seconds": 0.0},
        )

    frames, repeats = _without_repeats(frames)
    pairs, tried = select_pairs(frames, intrinsics)
    pairs, parts = _longest_chain(pairs)
    split_warning = []
    if repeats:
        split_warning.append(
            f"{len(repeats)} frame(s) repeat the frame before them exactly (a frozen camera or a duplicated file: "
            f"frames {', '.join(map(str, repeats[:5]))}{' ...' if len(repeats) > 5 else ''}); left out of the "
            "self-calibration"
        )
    if len(parts) > 1:
        split_warning.append(
            f"the sequence breaks into {len(parts)} parts that share no scene points (frames "
            + ", ".join(f"{a}-{b}" for a, b in parts)
            + "): two drives, two rigs, or frames out of order? Only the longest part is self-calibrated"
        )
    rotations = [p.rotation_deg for p in pairs]
    diagnostics: dict = {
        "frames": len(frames),
        "pairs": len(pairs),
        "candidate_pairs": tried,
        "points": int(sum(len(p.first) for p in pairs)),
        "rotation_deg": {"max": max(rotations, default=0.0), "total": float(np.sum(rotations))},
    }
    fallback_sigma = {n: (0.0 if n in known else float(prior_sigma.get(n, math.inf))) for n in names}
    warning = None
    if len(pairs) < MIN_PAIRS:
        warning = (
            f"self-calibration skipped: only {len(pairs)} frame pair(s) share {MIN_PAIR_POINTS}+ matched points "
            f"(need {MIN_PAIRS}); the intrinsics come from the network"
        )
    elif diagnostics["rotation_deg"]["max"] < MIN_ROTATION_DEG / 2:
        # Far too straight for any intrinsic (see MIN_ROTATION_DEG): the adjustment could only end at the prior.
        warning = (
            "no self-calibration of the intrinsics: the drive is nearly straight (largest rotation between paired "
            f"frames {diagnostics['rotation_deg']['max']:.1f} deg by PnP; a turn is needed); they come from the "
            "network with its sigma"
        )
    if warning:
        return SelfCalibration(
            values=start,
            sigma=fallback_sigma,
            data_sigma=dict.fromkeys(names, math.inf),
            constrained=dict.fromkeys(names, False),
            warnings=[*split_warning, warning],
            diagnostics={**diagnostics, "seconds": time.perf_counter() - t0},
        )

    # Which intrinsics are free, fixed or held by a prior.
    fixed: dict[str, float] = {n: float(known[n]) for n in ("fx", "u0", "v0") if n in known}
    prior_terms: dict[str, tuple[float, float]] = {}
    for n in ("fx", "u0", "v0"):
        if n not in known and math.isfinite(prior_sigma.get(n, math.inf)) and prior_sigma[n] > 0:
            prior_terms[n] = (float(prior[n]), float(prior_sigma[n]))
    if "fy" in known and "fx" not in known:  # a known fy is a prior on fx through the square-pixel prior
        prior_terms["fx"] = (float(known["fy"]), ASPECT_SIGMA * float(known["fy"]))
    if square_pixels or "fy" in known:
        fixed["aspect"] = start_aspect
    else:
        prior_terms["aspect"] = (1.0, ASPECT_SIGMA)
    if doffs_sigma > 0:
        prior_terms["doffs"] = (0.0, doffs_sigma)
    else:
        fixed["doffs"] = 0.0
    free = [n for n in INTRINSICS if n not in fixed]

    # The start. The joint cost has shallow local minima, and a motion started in the wrong basin bends the
    # intrinsics to fit it, so fx is first profiled: motions and points are adjusted with the intrinsics held
    # (Cauchy loss, PROFILE_POINTS a pair), stepping fx by PROFILE_STEP from the PnP guess up and down, each step
    # warm-started from its neighbour so the motions follow fx smoothly. The joint adjustment starts from the
    # profile's minimum (or from the prior when fx is not free).
    problem = _problem(pairs, free, fixed, prior_terms)
    initial = intrinsics
    stage("profile")
    if "fx" in free:
        initial = (_profiled_focal(pairs, intrinsics, fixed), *intrinsics[1:])
    stage("adjustment")
    problem, x, normal, solve = robust_solve(problem, pairs, initial)
    noise, inlier, bad_pairs, r = solve["noise_px"], solve["inlier"], solve["bad_pairs"], solve["residuals"]

    k = len(free)
    prior_information = np.zeros((k, k))
    for name, (_, s) in prior_terms.items():
        prior_information[free.index(name), free.index(name)] = 1.0 / s**2
    # A keypoint matched in two pairs enters twice with the same noise: the motion's information counts each
    # observation once by dividing by the mean reuse (between 1 and 2).
    reuse = problem.keys.size / len(np.unique(problem.keys))
    information = (intrinsic_information(problem, normal) - prior_information) / reuse + prior_information
    posterior = covariance_of(information)
    # What the motion alone says of each intrinsic: its marginal with its own prior taken out (the others' kept).
    data = np.diag(
        [covariance_of(information - np.diag(np.eye(k)[c] * np.diag(prior_information)))[c, c] for c in range(k)]
    )
    # The formal covariance knows only the noise; wrong matches that survive, moving objects and a pair's own
    # quirks make the estimate scatter more. The sandwich measures that scatter from the pairs' disagreement; the
    # larger of the two, calibrated on rendered drives (SIGMA_SCALE, SIGMA_FLOOR_PX), is the statistical sigma.
    spread = np.diag(sandwich_covariance(problem, normal)).copy()
    base = {}
    for c, name in enumerate(free):
        spread[c] = max(posterior[c, c], spread[c])
        base[name] = math.sqrt(spread[c]) if math.isfinite(spread[c]) else math.inf
        scale, floor = SIGMA_SCALE.get(name, 1.0), SIGMA_FLOOR_PX.get(name, 0.0)
        for cov in (posterior, data):
            cov[c, c] = (scale**2) * max(cov[c, c], spread[c]) + floor**2
    _, motions, _ = problem.split(x)
    rotations = rotation_angles_deg(motions[np.unique(problem.pair_index), :3])  # the pairs still used
    diagnostics["rotation_deg"] = {"max": float(rotations.max()), "total": float(rotations.sum())}
    values = dict(zip(free, x[:k]))
    values.update(fixed)

    out = {"fx": values["fx"], "fy": values["fx"] * values["aspect"], "u0": values["u0"], "v0": values["v0"]}
    if "fy" in known:
        out["fy"] = float(known["fy"])

    def marginal(cov: np.ndarray, name: str) -> float:
        if name not in free:
            return 0.0
        var = cov[free.index(name), free.index(name)]
        return math.sqrt(var) if math.isfinite(var) and var >= 0 else math.inf

    sigma = {n: marginal(posterior, n) for n in ("fx", "u0", "v0")}
    data_sigma = {n: marginal(data, n) for n in ("fx", "u0", "v0")}
    # fy = fx * aspect: relative errors add in quadrature.
    fy_known = "fy" in known
    for table, cov in ((sigma, posterior), (data_sigma, data)):
        table["fy"] = 0.0 if fy_known else out["fy"] * math.hypot(table["fx"] / out["fx"], marginal(cov, "aspect"))
    statistical = dict(sigma)
    for n in ("fx", "fy"):  # what real drives add beyond the statistics (REAL_DRIVE_FOCAL_SIGMA)
        if sigma[n] > 0:
            sigma[n] = math.hypot(sigma[n], REAL_DRIVE_FOCAL_SIGMA * out[n])

    constrained, warnings = {}, list(split_warning)
    for n in names:
        if n in known:
            constrained[n] = False
            continue
        if n == "fy":
            constrained[n] = constrained["fx"]
            continue
        scale = out["fx"] if n == "fx" else width
        tight = data_sigma[n] < min(CONSTRAINED_FRACTION * prior_sigma.get(n, math.inf), MAX_DATA_SIGMA * scale)
        constrained[n] = bool(tight and diagnostics["rotation_deg"]["max"] >= MIN_ROTATION_DEG)
    loose = [n for n in ("fx", "u0", "v0") if n not in known and not constrained[n]]
    max_rot = diagnostics["rotation_deg"]["max"]
    for n in loose:  # fall back to the prior, with the prior's sigma
        out[n], sigma[n] = start[n], fallback_sigma[n]
    if "fx" in loose and "fy" not in known:
        out["fy"], sigma["fy"] = start["fy"], fallback_sigma["fy"]
    if loose:
        why = "the drive is nearly straight" if max_rot < MIN_ROTATION_DEG else "its motion pins them too loosely"
        warnings.append(
            f"no self-calibration of {', '.join(loose)}: {why} (largest rotation between paired frames "
            f"{max_rot:.1f} deg; a turn is needed); {'they come' if len(loose) > 1 else 'it comes'} from the network "
            "with its sigma"
        )
    offset = {"value": float(values["doffs"]), "sigma": marginal(posterior, "doffs")}
    offset["significant"] = bool(abs(offset["value"]) > max(3 * offset["sigma"], DOFFS_REPORTED_PX))
    if offset["significant"]:
        toe_in = math.degrees(math.atan2(offset["value"], out["fx"]))
        warnings.append(
            f"the pair's disparities are offset by {offset['value']:+.2f} +- {offset['sigma']:.2f} px (a residual "
            f"toe-in of the rectification, {toe_in:+.3f} deg, or unequal principal points): measured by the drive "
            "and taken out of its geometry; far depths from other tools are biased by it"
        )
    diagnostics.update(
        statistical_sigma=statistical,
        uncalibrated_sigma={n: base[n] for n in ("fx", "u0", "v0") if n in base},
        disparity_offset_px=offset,
        points=int(len(problem.first)),
        outliers=int((~inlier).sum()),
        dropped_pairs=[[pairs[k].i, pairs[k].j] for k in np.flatnonzero(bad_pairs)],
        noise_px=noise,
        reuse=reuse,
        rms_px=float(np.sqrt(np.mean(r**2))),
        seconds=time.perf_counter() - t0,
    )
    return SelfCalibration(out, sigma, data_sigma, constrained, warnings, diagnostics)
