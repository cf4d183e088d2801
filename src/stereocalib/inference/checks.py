"""Sanity checks of a stereo pair and of an estimate (docs/design.md section 5): each finding is one warning line.

Before estimating (:func:`pair_warnings`, from the images alone):
- identical images (no stereo at all);
- too little texture to match;
- from ORB feature matches between the two images: left and right swapped (most disparities negative), and a pair
  that is not rectified (matches differ vertically; the median |dy| is reported).
After estimating (:func:`estimate_warnings`): a network answer outside the range its training labels spanned, and
a network whose pass on the mirrored pair disagrees strongly with its plain pass.

Rectification health of a sequence (:func:`rectification_health`): the residual rotation between the two cameras,
from the vertical offsets of feature matches pooled over its frames — what a rig whose calibration drifted shows.
"""

from __future__ import annotations

import math

import numpy as np

#: Mean absolute grey-level difference (0..255) below which two images count as the same.
IDENTICAL_GREY = 1.0
#: Mean gradient magnitude (grey levels per px) below which an image is too flat to match.
MIN_TEXTURE = 2.0
#: Matches needed before the swap and rectification checks speak.
MIN_MATCHES = 30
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


def match_offsets(left: np.ndarray, right: np.ndarray, features: int = 2000, return_points: bool = False):
    """(dx, dy) = left - right of cross-checked ORB matches between two uint8 RGB images, (N, 2) px; with
    ``return_points`` also their left-image positions (N, 2): (points, offsets)."""
    import cv2

    a, b = (np.clip(_grey(x), 0, 255).astype(np.uint8) for x in (left, right))
    orb = cv2.ORB_create(nfeatures=features)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return (np.zeros((0, 2)), np.zeros((0, 2))) if return_points else np.zeros((0, 2))
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    offsets = np.array([np.subtract(ka[m.queryIdx].pt, kb[m.trainIdx].pt) for m in matches]).reshape(-1, 2)
    if not return_points:
        return offsets
    return np.array([ka[m.queryIdx].pt for m in matches]).reshape(-1, 2), offsets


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
    if texture < MIN_TEXTURE:
        warnings.append(
            f"too little texture to match (mean gradient {texture:.2f} grey levels/px): the estimate rests on the "
            "network alone"
        )
    offsets = match_offsets(left, right)
    # Plausible stereo matches only: within a quarter of the height vertically, a third of the width horizontally.
    H, W = left.shape[:2]
    keep = (np.abs(offsets[:, 1]) < H / 4) & (np.abs(offsets[:, 0]) < W / 3) if len(offsets) else np.zeros(0, bool)
    offsets = offsets[keep]
    facts["matches"] = float(len(offsets))
    if len(offsets) < MIN_MATCHES:
        return warnings, facts
    moving = offsets[np.abs(offsets[:, 0]) > 0.5]
    negative = float(np.mean(moving[:, 0] < 0)) if len(moving) else 0.0
    vertical = float(np.median(np.abs(offsets[:, 1])))
    facts.update(negative_disparity_fraction=negative, median_vertical_offset_px=vertical)
    if len(moving) >= MIN_MATCHES and negative > SWAPPED_FRACTION:
        warnings.append(
            f"left and right look swapped ({negative:.0%} of the feature matches have negative disparity); "
            "pass the left camera's image first"
        )
    if vertical > max(MAX_VERTICAL_PX, MAX_VERTICAL_PER_WIDTH * W):
        warnings.append(
            f"the pair is not rectified: feature matches differ by {vertical:.1f} px vertically (median); rectify it "
            "first, or use the essential-matrix path (stereocalib.refine.refine(..., rectified=False))"
        )
    return warnings, facts


def estimate_warnings(calibrator, calibration) -> list[str]:
    """Warnings about a network estimate: out of its training range, or unstable under the mirror pass."""
    import torch

    from stereocalib.models.targets import to_scale_free

    codec = calibrator.model.codec
    size = torch.tensor([list(calibration.image_size)], dtype=torch.float64)
    crop = calibration.diagnostics.get("crop")
    if crop:
        size = torch.tensor([[crop[2], crop[3]]], dtype=torch.float64)
    source = calibration.diagnostics.get("source", {})
    values = calibration.values()
    out: list[str] = []
    for name in ("fx", "fy", "baseline", "tz", "pitch"):
        if name not in codec.names or source.get(name) != "network" or not math.isfinite(values[name]):
            continue
        i = codec.index(name)
        q = float(to_scale_free(name, torch.tensor([values[name]], dtype=torch.float64), size)[0])
        z = (q - float(codec.mean[i])) / max(float(codec.std[i]), 1e-12)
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
