"""Sanity checks of a stereo pair and of an estimate (docs/design.md section 5): each finding is one warning line.

Before estimating (:func:`pair_warnings`, from the images alone):
- identical images (no stereo at all);
- too little texture to match;
- from ORB feature matches between the two images: left and right swapped (most disparities negative), and a pair
  that is not rectified (matches differ vertically; the median |dy| is reported).
After estimating (:func:`estimate_warnings`): a network answer outside the range its training labels spanned, and
a network whose pass on the mirrored pair disagrees strongly with its plain pass.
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
#: Training labels' spread: an answer further than this many standard deviations from their mean is out of range.
OUT_OF_RANGE_STD = 3.5
#: Mirror disagreement, in units of the validation sigma, that flags an unstable answer.
MIRROR_DISAGREEMENT = 2.0


def _grey(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., :3].astype(np.float32) @ np.float32([0.299, 0.587, 0.114])).astype(np.float32)


def match_offsets(left: np.ndarray, right: np.ndarray, features: int = 2000) -> np.ndarray:
    """(dx, dy) = left - right of cross-checked ORB matches between two uint8 RGB images, (N, 2) px."""
    import cv2

    a, b = (np.clip(_grey(x), 0, 255).astype(np.uint8) for x in (left, right))
    orb = cv2.ORB_create(nfeatures=features)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return np.zeros((0, 2))
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    return np.array([np.subtract(ka[m.queryIdx].pt, kb[m.trainIdx].pt) for m in matches]).reshape(-1, 2)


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
