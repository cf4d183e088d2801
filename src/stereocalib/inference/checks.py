"""Sanity checks of a stereo pair and of an estimate (docs/design.md section 5): each finding is one warning line.

Before estimating (:func:`pair_warnings`, from the images alone):
- identical images (no stereo at all);
- one image in colour, the other grey;
- too little texture to match;
- from ORB feature matches between the two images (mutual nearest neighbours passing Lowe's ratio test): left and
  right swapped (most disparities negative), and a pair that is not rectified: the vertical offsets of the matches,
  fitted by a RANSAC consensus (:func:`vertical_consensus`), differ from 0 (the median |dy| of the consensus is
  reported). Only a consensus of :data:`MIN_CONSISTENT` matches speaks: on little texture or repeated patterns
  most matches are wrong, and their offsets say nothing.
After estimating (:func:`estimate_warnings`): a network answer outside the range its training labels spanned, and
a network whose pass on the mirrored pair disagrees strongly with its plain pass. :func:`scene_warnings`: a scene
that is not a forward road view (indoor, close range, a camera looking down), unlike every training image.

Rectification health of a sequence (:func:`rectification_health`): the residual rotation between the two cameras,
from the vertical offsets of feature matches pooled over its frames — what a rig whose calibration drifted shows.
"""

from __future__ import annotations

import math

import numpy as np

from stereocalib.refine.ground import PLANE_FILLS_VIEW

#: Mean absolute grey-level difference (0..255) below which two images count as the same.
IDENTICAL_GREY = 1.0
#: Mean gradient magnitude (grey levels per px) below which an image is too flat to match.
MIN_TEXTURE = 2.0
#: Matches needed before the swap and rectification checks speak.
MIN_MATCHES = 30
#: Lowe's ratio for the pair check's ORB matches (best / second-best Hamming distance): a repeated pattern (tiles,
#: shelves) has near-equal candidates, and cross-checking alone kept such matches (synthetic tiled walls: median
#: |dy| 1.6-44 px).
ORB_RATIO = 0.8
#: Matches that must agree on one vertical-offset model (within the rectification limit) before the rectification
#: check speaks: three wrong matches define a model, but 20 agreeing by chance, with wrong offsets spread over
#: +-H/4, is beyond plausibility. Synthetic low-texture tiled walls gave consensuses of 11-187 (dy 0.0 px).
MIN_CONSISTENT = 20
#: RANSAC hypotheses of the vertical-offset consensus (3 matches each; seeded, so the check is deterministic).
CONSENSUS_ITERATIONS = 200
#: Mean channel spread max(R, G, B) - min(R, G, B) (grey levels) at or below which an image is grey, and at or above
#: which it is colour. Grey KITTI and Karlsruhe frames decode to exactly 0; colour KITTI, Middlebury, synthetic and
#: the bundled example frames measured 8.4-39.
GREY_SPREAD = 0.5
COLOUR_SPREAD = 2.0
#: The scene-view warning (:func:`scene_warnings`) widens the network's baseline and height sigmas by this factor.
#: Measured: the 21 indoor pairs of issue 29 all had |baseline error| < 2 sigma, only 4 of them < 1 sigma, so 2x is
#: the least factor that puts all of them within 1 sigma; on the 2 indoor pairs at hand |error| / sigma is 0.64
#: (Middlebury 2021 artroom2) and 1.69 (Middlebury 2014 motorcycle): n = 2 cannot verify a coverage.
SCENE_SIGMA_FACTOR = 2.0
#: The parameters the scene-view warning widens: the baseline, and the height, whose scale is the baseline's.
SCENE_WIDENED = ("baseline", "tz")
#: Fraction of negative disparities that means "swapped".
SWAPPED_FRACTION = 0.7
#: Median |vertical offset| of matches above which the pair is not rectified: 1 px, or 1/1000 of the width for
#: large images (ORB keypoints from coarse pyramid levels are located to about a pixel of theirs).
MAX_VERTICAL_PX = 1.0
MAX_VERTICAL_PER_WIDTH = 1e-3
#: Residual rotation between the cameras (degrees) above which a sequence's rectification is reported as drifted.
MAX_RESIDUAL_ROTATION_DEG = 0.1
#: Training labels' spread: an answer further than this many standard deviations from their mean is out of range.
OUT_OF_RANGE_STD = 3.5
#: Mirror disagreement, in units of the validation sigma, that flags an unstable answer.
MIRROR_DISAGREEMENT = 2.0


def _grey(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., :3].astype(np.float32) @ np.float32([0.299, 0.587, 0.114])).astype(np.float32)


def match_offsets(
    left: np.ndarray, right: np.ndarray, features: int = 2000, return_points: bool = False, ratio: float | None = None
):
    """(dx, dy) = left - right of cross-checked ORB matches between two uint8 RGB images, (N, 2) px; with
    ``return_points`` also their left-image positions (N, 2): (points, offsets). ``ratio``: keep only mutual nearest
    neighbours whose best Hamming distance is below ``ratio`` times the second best (Lowe's test)."""
    import cv2

    a, b = (np.clip(_grey(x), 0, 255).astype(np.uint8) for x in (left, right))
    orb = cv2.ORB_create(nfeatures=features)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return (np.zeros((0, 2)), np.zeros((0, 2))) if return_points else np.zeros((0, 2))
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=ratio is None)
    if ratio is None:
        pairs = [(m.queryIdx, m.trainIdx) for m in matcher.match(da, db)]
    else:
        back = {m.queryIdx: m.trainIdx for m in matcher.match(db, da)}
        two = [m for m in matcher.knnMatch(da, db, k=2) if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        pairs = [(m.queryIdx, m.trainIdx) for m, _ in two if back.get(m.trainIdx) == m.queryIdx]
    points = np.array([ka[i].pt for i, _ in pairs]).reshape(-1, 2)
    offsets = (points - np.array([kb[j].pt for _, j in pairs]).reshape(-1, 2)).reshape(-1, 2)
    return (points, offsets) if return_points else offsets


def vertical_consensus(points: np.ndarray, offsets: np.ndarray, size: tuple[int, int], tolerance: float):
    """The matches that agree on one vertical-offset model, and the median |dy| (px) of those matches.

    points: left-image positions (N, 2) px; offsets: left - right (N, 2) px; size: (W, H); tolerance: px. The model
    is affine in the position, dy = c0 + c1 (u - W/2) / W + c2 (v - H/2) / H: a vertical shift, a roll and a scale
    difference between the cameras, to first order. RANSAC (:data:`CONSENSUS_ITERATIONS` three-match hypotheses,
    seeded) starts from the rectified model dy = 0, keeps the model most matches fit within ``tolerance``, and
    refits it by least squares. -> (inlier mask (N,), median |dy| of the inliers; NaN without inliers).
    """
    W, H = size
    dy = offsets[:, 1]
    n = len(dy)
    A = np.stack([np.ones(n), (points[:, 0] - W / 2) / W, (points[:, 1] - H / 2) / H], axis=1)
    best = np.abs(dy) <= tolerance
    if n >= 3:
        rng = np.random.default_rng(0)
        for sample in (rng.choice(n, 3, replace=False) for _ in range(CONSENSUS_ITERATIONS)):
            if abs(np.linalg.det(A[sample])) < 1e-9:
                continue
            inliers = np.abs(dy - A @ np.linalg.solve(A[sample], dy[sample])) <= tolerance
            if inliers.sum() > best.sum():
                best = inliers
        if best.sum() >= 3:
            refit = np.abs(dy - A @ np.linalg.lstsq(A[best], dy[best], rcond=None)[0]) <= tolerance
            best = refit if refit.sum() >= best.sum() else best
    return best, float(np.median(np.abs(dy[best]))) if best.any() else math.nan


def colour_spread(rgb: np.ndarray) -> float:
    """Mean max(R, G, B) - min(R, G, B) of a uint8 RGB image (grey levels, every second pixel): 0 for grey."""
    sample = rgb[::2, ::2, :3].astype(np.int16)
    return float(np.mean(sample.max(axis=-1) - sample.min(axis=-1)))


def pair_warnings(left: np.ndarray, right: np.ndarray) -> tuple[list[str], dict[str, float]]:
    """Warnings about a (H, W, 3) uint8 pair, and the measured values behind them (for ``diagnostics``)."""
    warnings: list[str] = []
    ga, gb = _grey(left), _grey(right)
    difference = float(np.mean(np.abs(ga - gb)))
    texture = float(min(np.mean(np.hypot(*np.gradient(g))) for g in (ga, gb)))
    facts: dict[str, float] = {"mean_abs_difference": difference, "texture": texture}
    if difference < IDENTICAL_GREY:
        warnings.append(
            f"the left and right images are the same (mean difference {difference:.2f} grey levels): a stereo pair "
            "needs two views; nothing metric can be measured"
        )
        return warnings, facts
    spreads = colour_spread(left), colour_spread(right)
    facts.update(colour_spread_left=spreads[0], colour_spread_right=spreads[1])
    if min(spreads) <= GREY_SPREAD and max(spreads) >= COLOUR_SPREAD:
        grey, colour = ("left", "right") if spreads[0] <= GREY_SPREAD else ("right", "left")
        warnings.append(
            f"the {grey} image is grey (R = G = B) and the {colour} one in colour: the two views look different to "
            "the network and the matcher; give both images the same way (both grey or both colour)"
        )
    if texture < MIN_TEXTURE:
        warnings.append(
            f"too little texture to match (mean gradient {texture:.2f} grey levels/px): the estimate rests on the "
            "network alone"
        )
    points, offsets = match_offsets(left, right, return_points=True, ratio=ORB_RATIO)
    # Plausible stereo matches only: within a quarter of the height vertically, a third of the width horizontally.
    H, W = left.shape[:2]
    keep = (np.abs(offsets[:, 1]) < H / 4) & (np.abs(offsets[:, 0]) < W / 3) if len(offsets) else np.zeros(0, bool)
    points, offsets = points[keep], offsets[keep]
    facts["matches"] = float(len(offsets))
    if len(offsets) < MIN_MATCHES:
        return warnings, facts
    moving = offsets[np.abs(offsets[:, 0]) > 0.5]
    negative = float(np.mean(moving[:, 0] < 0)) if len(moving) else 0.0
    limit = max(MAX_VERTICAL_PX, MAX_VERTICAL_PER_WIDTH * W)
    consistent, vertical = vertical_consensus(points, offsets, (W, H), limit)
    facts.update(negative_disparity_fraction=negative, moving_matches=float(len(moving)))
    facts["consistent_matches"] = float(consistent.sum())
    if looks_swapped(facts):
        warnings.append(
            f"left and right look swapped ({negative:.0%} of the feature matches have negative disparity); "
            "pass the left camera's image first"
        )
    if consistent.sum() < MIN_CONSISTENT:
        return warnings, facts
    facts["median_vertical_offset_px"] = vertical
    if vertical > limit:
        warnings.append(
            f"the pair is not rectified: {int(consistent.sum())} consistent feature matches differ by {vertical:.1f} "
            "px vertically (median); rectify it first with its calibration (e.g. OpenCV stereoRectify): "
            "calibrating a raw rig (`stereocalib predict --raw LEFT RIGHT`) is not available yet"
        )
    return warnings, facts


def looks_swapped(facts: dict) -> bool:
    """Whether :func:`pair_warnings`' facts say left and right are swapped: most of MIN_MATCHES or more moving
    feature matches have negative disparity."""
    negative = facts.get("negative_disparity_fraction", 0.0)
    return facts.get("moving_matches", 0) >= MIN_MATCHES and negative > SWAPPED_FRACTION


def scene_warnings(left: np.ndarray, right: np.ndarray, rig) -> tuple[list[str], dict]:
    """The warning for a pair (H, W, 3 uint8) whose scene is not a forward road view, judged with ``rig``'s
    intrinsics, baseline and pose as the prior (:func:`stereocalib.refine.refiner.scene_view`: no ground plane
    below the horizon, or one plane filling the view), and the measured values behind it (for ``diagnostics``).
    The text has no per-pair numbers, so a sequence's frames share one line. Nothing without finite fx, fy, u0, v0
    and a positive baseline. When it fires, the caller widens the network's :data:`SCENE_WIDENED` sigmas by
    :data:`SCENE_SIGMA_FACTOR` (:func:`stereocalib.inference.uncertainty.widened`)."""
    from stereocalib.refine.refiner import scene_view

    intrinsics = (rig.fx, rig.fy, rig.u0, rig.v0, rig.baseline)
    if not all(math.isfinite(x) for x in intrinsics) or min(rig.fx, rig.fy, rig.baseline) <= 0:
        return [], {}
    view, _ = scene_view(left, right, rig)
    facts = view.facts()
    if view.road:
        return [], facts
    if view.kind == "looking down":
        what = "a camera looking down: one plane fills the view"
    elif view.plane_fill >= PLANE_FILLS_VIEW:
        what = "indoor or close range: a wall fills the view"
    else:
        what = "indoor or close range: no ground plane below the horizon"
    warning = (
        f"the scene is not a forward road view ({what}): the network was trained on streets; its baseline and "
        f"height sigmas are widened by {SCENE_SIGMA_FACTOR:g}x"
    )
    return [warning], facts


def scene_checked(left: np.ndarray, right: np.ndarray, calibration):
    """:func:`scene_warnings` for a network estimate (a ``Calibration``, its rig as the prior): (the estimate, with
    its :data:`SCENE_WIDENED` network sigmas widened by :data:`SCENE_SIGMA_FACTOR` when the warning fires; the
    warnings; the facts)."""
    from stereocalib.inference.uncertainty import widened

    found, facts = scene_warnings(left, right, calibration.rig)
    if found:
        calibration = widened(calibration, SCENE_WIDENED, SCENE_SIGMA_FACTOR)
    return calibration, found, facts


def estimate_warnings(calibrator, calibration) -> list[str]:
    """Warnings about a network estimate: out of its training range, or unstable under the mirror pass."""
    from stereocalib.core.scale_free import to_scale_free

    network = calibrator.network
    crop = calibration.diagnostics.get("crop")
    size = np.array(crop[2:4] if crop else calibration.image_size, dtype=np.float64)
    source = calibration.diagnostics.get("source", {})
    values = calibration.values()
    out: list[str] = []
    for name in ("fx", "fy", "baseline", "tz", "pitch"):
        if name not in network.names or source.get(name) != "network" or not math.isfinite(values[name]):
            continue
        i = network.index(name)
        z = (float(to_scale_free(name, values[name], size)) - network.mean[i]) / max(network.std[i], 1e-12)
        if abs(z) > OUT_OF_RANGE_STD:
            out.append(
                f"the network's {name} lies {abs(z):.1f} standard deviations from its training labels' mean: out of "
                "its training range, so unreliable; give it with --known if you know it"
            )
    parts = calibration.diagnostics.get("uncertainty_parts", {})
    mirror, validation = parts.get("mirror", {}), parts.get("validation", {})
    for name in ("fx", "baseline"):
        m, v = mirror.get(name, 0.0), validation.get(name, math.nan)
        if source.get(name) == "network" and math.isfinite(v) and v > 0 and m > MIRROR_DISAGREEMENT * v:
            out.append(
                f"the network's {name} changes by {2 * m:.3g} between the pair and its mirror image ({m / v:.1f}x its "
                "validation sigma): an unstable answer"
            )
    return out


def vertical_offset_rotation(points: np.ndarray, offsets: np.ndarray, fx: float, u0: float, v0: float):
    """Residual rotation of the right camera from matches: left pixels (N, 2) and offsets left - right (N, 2).

    For a small rotation of one camera of a rectified pair, the vertical offset of a match is, to first order,
    dy = f * tilt + roll * (u - u0) (tilt about the cameras' horizontal axis, roll about the optical axis; yaw only
    moves matches horizontally, where disparity hides it). A robust least-squares fit (Huber, scale from the median
    absolute residual) gives (tilt, roll) in radians and the robust spread (1.4826 MAD) of what it leaves, in px.
    """
    dy = offsets[:, 1]
    A = np.stack([np.full(len(dy), float(fx)), points[:, 0] - u0], 1)
    weights = np.ones(len(dy))
    for _ in range(10):
        coef, *_ = np.linalg.lstsq(A * weights[:, None], dy * weights, rcond=None)
        residual = dy - A @ coef
        scale = max(1.4826 * float(np.median(np.abs(residual))), 0.05)
        weights = np.sqrt(np.minimum(1.0, 1.345 * scale / np.maximum(np.abs(residual), 1e-12)))
    return float(coef[0]), float(coef[1]), float(1.4826 * np.median(np.abs(residual)))


def rectification_health(pairs, fx: float, u0: float, v0: float) -> tuple[dict, list[str]]:
    """The residual rotation between the cameras over a sequence's (left, right) uint8 pairs, and its warning:
    ORB matches (cross-checked) of every frame, pooled by :func:`rectification_from_offsets`."""
    matches = []
    for left, right in pairs:
        points, offsets = match_offsets(left, right, return_points=True)
        matches.append((np.hstack([points, offsets]).reshape(-1, 4), left.shape[1], left.shape[0]))
    return rectification_from_offsets(matches, fx, u0, v0)


def rectification_from_offsets(matches, fx: float, u0: float, v0: float) -> tuple[dict, list[str]]:
    """The residual rotation between the cameras from the feature matches of a sequence's frames, and its warning.

    ``matches``: per frame, ((N, 4) [u_left, v_left, dx, dy] with dx, dy = left - right, image width, height).
    Plausible stereo matches (|dy| < H / 4, |dx| < W / 3) are pooled. Returns ({tilt_deg, roll_deg, rotation_deg,
    residual_px, matches, frames}, warnings): a warning when the rotation exceeds
    :data:`MAX_RESIDUAL_ROTATION_DEG` (the rig's rectification no longer holds: recalibrate or re-rectify).
    """
    points, offsets, frames = [], [], 0
    for found, width, height in matches:
        keep = (np.abs(found[:, 3]) < height / 4) & (np.abs(found[:, 2]) < width / 3)
        points.append(found[keep, :2])
        offsets.append(found[keep, 2:])
        frames += 1
    matches = int(sum(len(o) for o in offsets))
    if matches < MIN_MATCHES:
        return {"matches": matches, "frames": frames}, []
    tilt, roll, residual = vertical_offset_rotation(np.concatenate(points), np.concatenate(offsets), fx, u0, v0)
    rotation = math.degrees(math.hypot(tilt, roll))
    report = {"tilt_deg": math.degrees(tilt), "roll_deg": math.degrees(roll), "rotation_deg": rotation,
              "residual_px": residual, "matches": matches, "frames": frames}  # fmt: skip
    warnings = []
    if rotation > MAX_RESIDUAL_ROTATION_DEG:
        warnings.append(
            f"rectification has drifted: the right camera is rotated {rotation:.2f} deg from rectified (tilt "
            f"{math.degrees(tilt):+.2f}, roll {math.degrees(roll):+.2f} deg, from {matches} matches over {frames} "
            "frames); re-rectify the pair or recalibrate the rig"
        )
    return report, warnings
