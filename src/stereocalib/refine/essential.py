"""Relative pose of an unrectified pair: features, essential matrix (RANSAC) and recoverPose.

Frames: both cameras in the project's camera convention (x forward along the optical axis, y left, z up).
The result is the right camera's pose in the left camera's frame: p_left = R_rel p_right + c, with
R_rel = Rz(yaw) Ry(pitch) Rx(roll) (positive pitch: the right camera looks further down than the left) and c
the right camera's centre (m). A rectified rig has R_rel = I and c = (0, -baseline, 0). The essential matrix
gives c up to scale; its length is set to the given baseline. OpenCV's optical frame (x right, y down,
z forward) is p_opt = M p_cam with M below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from stereocalib.core.camera import OPTICAL_FROM_CAMERA, StereoRig, euler_from_rotation
from stereocalib.refine.stereo import as_uint8

M = OPTICAL_FROM_CAMERA


@dataclass(frozen=True)
class RelativePose:
    """The right camera in the left camera's frame (see module docstring); angles rad, translation m.

    sigma_angle: rough 1-sigma of each angle (rad) from the inliers' epipolar residual; reason: why the
    estimate is not reliable ("" if it is), in which case the pose is the rectified one.
    """

    pitch: float
    yaw: float
    roll: float
    rotation: np.ndarray
    translation: np.ndarray
    n_matches: int
    n_inliers: int
    reliable: bool
    reason: str
    sigma_angle: float = float("nan")

    def direction(self) -> np.ndarray:
        """Unit translation direction (the part the essential matrix observes)."""
        return self.translation / np.linalg.norm(self.translation)


def _rectified(baseline: float, n_matches: int, n_inliers: int, reason: str) -> RelativePose:
    return RelativePose(
        0.0, 0.0, 0.0, np.eye(3), np.array([0.0, -baseline, 0.0]), n_matches, n_inliers, reliable=False, reason=reason
    )


def _normalised(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    return (np.asarray(pts, dtype=np.float64) - K[:2, 2]) / np.array([K[0, 0], K[1, 1]])


def pose_from_matches(
    pts_left: np.ndarray,
    pts_right: np.ndarray,
    K_left: np.ndarray,
    K_right: np.ndarray | None = None,
    baseline: float = 1.0,
    *,
    threshold_px: float = 1.0,
    min_inliers: int = 15,
) -> RelativePose:
    """Right camera's pose from pixel correspondences (N, 2) (u, v) and the intrinsic matrices (OpenCV K)."""
    K_right = K_left if K_right is None else K_right
    n = len(pts_left)
    if n < max(min_inliers, 5):
        return _rectified(baseline, n, 0, f"too few matches for an essential matrix ({n} < {min_inliers})")
    x1, x2 = _normalised(pts_left, K_left), _normalised(pts_right, K_right)
    focal = float(np.mean([K_left[0, 0], K_left[1, 1], K_right[0, 0], K_right[1, 1]]))
    # USAC_ACCURATE: RANSAC with local optimisation of the model on its inliers (plain RANSAC returns a
    # 5-point minimal solution, degrees off with 0.3 px noise).
    E, mask = cv2.findEssentialMat(
        x1, x2, np.eye(3), method=cv2.USAC_ACCURATE, prob=0.9999, threshold=threshold_px / focal
    )
    if E is None:
        return _rectified(baseline, n, 0, "essential matrix RANSAC found no solution")
    E = E[:3]  # several solutions come stacked (3k x 3); take the best one
    # distanceThresh: count far points too (OpenCV's default drops points beyond 50 baselines).
    n_inliers, R, t, mask, _ = cv2.recoverPose(E, x1, x2, np.eye(3), distanceThresh=1e9, mask=mask)
    n_inliers = int(n_inliers)
    if n_inliers < min_inliers:
        return _rectified(baseline, n, n_inliers, f"too few essential-matrix inliers ({n_inliers} < {min_inliers})")
    R_rel = M.T @ R.T @ M
    centre = M.T @ (-R.T @ t.ravel())
    translation = baseline * centre / np.linalg.norm(centre)

    inl = mask.ravel() > 0
    h1 = np.c_[x1[inl], np.ones(inl.sum())]
    h2 = np.c_[x2[inl], np.ones(inl.sum())]
    lines2, lines1 = h1 @ E.T, h2 @ E
    dist = np.abs(np.sum(h2 * lines2, axis=1)) * (1 / np.hypot(*lines2[:, :2].T) + 1 / np.hypot(*lines1[:, :2].T))
    sigma = float(np.sqrt(np.mean(dist**2)) / 2.0 / math.sqrt(n_inliers))
    return RelativePose(
        *euler_from_rotation(R_rel),
        rotation=R_rel,
        translation=translation,
        n_matches=n,
        n_inliers=n_inliers,
        reliable=True,
        reason="",
        sigma_angle=sigma,
    )


def match_features(
    left, right, *, method: str = "sift", ratio: float = 0.75, max_features: int = 4000
) -> tuple[np.ndarray, np.ndarray]:
    """Matched keypoints (N, 2) (u, v) px in left and right: SIFT or ORB, Lowe's ratio test."""
    grey = [as_uint8(im) for im in (left, right)]
    grey = [g if g.ndim == 2 else cv2.cvtColor(g, cv2.COLOR_RGB2GRAY) for g in grey]
    if method == "sift":
        detector, norm = cv2.SIFT_create(nfeatures=max_features), cv2.NORM_L2
    elif method == "orb":
        detector, norm = cv2.ORB_create(nfeatures=max_features), cv2.NORM_HAMMING
    else:
        raise ValueError(f"unknown feature method {method!r}; use 'sift' or 'orb'")
    (kp1, des1), (kp2, des2) = (detector.detectAndCompute(g, None) for g in grey)
    empty = np.zeros((0, 2))
    if des1 is None or des2 is None or len(kp1) < 2 or len(kp2) < 2:
        return empty, empty
    pairs = cv2.BFMatcher(norm).knnMatch(des1, des2, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < ratio * p[1].distance]
    if not good:
        return empty, empty
    pts1 = np.array([kp1[m.queryIdx].pt for m in good], dtype=np.float64)
    pts2 = np.array([kp2[m.trainIdx].pt for m in good], dtype=np.float64)
    return pts1, pts2


#: Template refinement of matches (:func:`refine_matches`): patch half-size [px], search radius [px], and the
#: normalised cross-correlation a match must reach. A 23x23 patch halves the scatter of SIFT's own positions
#: (median |dv| on exactly rectified renders: 0.1-0.23 px as detected, 0.05-0.1 px refined).
REFINE_HALF = 11
REFINE_SEARCH = 3
REFINE_MIN_SCORE = 0.8


def refine_matches(
    left, right, pts_left: np.ndarray, pts_right: np.ndarray, *, half: int = REFINE_HALF, search: int = REFINE_SEARCH
) -> tuple[np.ndarray, np.ndarray]:
    """Matches refined to sub-pixel precision: each left point moves to its nearest pixel centre, and its right
    point to where that pixel's (2 half + 1)² patch fits the right image best within +-search px (normalised
    cross-correlation, parabolic peak in u and v). Matches near the border, scoring below REFINE_MIN_SCORE, or
    peaking on the search border are dropped. Returns the kept (left, right) points (N, 2) (u, v) px."""
    grey = [as_uint8(im) for im in (left, right)]
    grey = [(g if g.ndim == 2 else cv2.cvtColor(g, cv2.COLOR_RGB2GRAY)).astype(np.float32) for g in grey]
    H, W = grey[0].shape
    reach = half + search
    kept_left, kept_right = [], []
    for (ul, vl), (ur, vr) in zip(np.rint(pts_left).astype(int), np.rint(pts_right).astype(int)):
        if min(ul, vl, ur, vr) < reach or max(ul, ur) >= W - reach or max(vl, vr) >= H - reach:
            continue
        patch = grey[0][vl - half : vl + half + 1, ul - half : ul + half + 1]
        area = grey[1][vr - reach : vr + reach + 1, ur - reach : ur + reach + 1]
        score = cv2.matchTemplate(area, patch, cv2.TM_CCOEFF_NORMED)
        j, i = np.unravel_index(int(np.argmax(score)), score.shape)
        if score[j, i] < REFINE_MIN_SCORE or not (0 < i < 2 * search and 0 < j < 2 * search):
            continue
        du = 0.5 * (score[j, i - 1] - score[j, i + 1]) / (score[j, i - 1] - 2 * score[j, i] + score[j, i + 1])
        dv = 0.5 * (score[j - 1, i] - score[j + 1, i]) / (score[j - 1, i] - 2 * score[j, i] + score[j + 1, i])
        kept_left.append((ul, vl))
        kept_right.append((ur - search + i + du, vr - search + j + dv))
    return np.array(kept_left, dtype=np.float64).reshape(-1, 2), np.array(kept_right, dtype=np.float64).reshape(-1, 2)


def row_offsets(left, right, *, limit: float = 3.0) -> np.ndarray:
    """Vertical offsets v_right - v_left [px] of the SIFT matches of a rectified pair, refined by
    :func:`refine_matches`; matches more than ``limit`` px off a row (wrong ones) are left out. A rectified pair's
    rows align when the median |offset| is near the refinement's floor (0.05-0.1 px on our renders)."""
    pts_left, pts_right = match_features(left, right, ratio=0.7)
    near = np.abs(pts_left[:, 1] - pts_right[:, 1]) < limit
    pts_left, pts_right = refine_matches(left, right, pts_left[near], pts_right[near])
    dv = pts_right[:, 1] - pts_left[:, 1]
    return dv[np.abs(dv) < limit]


def estimate_relative_pose(
    left,
    right,
    rig: StereoRig,
    *,
    K_right: np.ndarray | None = None,
    method: str = "sift",
    threshold_px: float = 1.0,
    min_inliers: int = 15,
) -> RelativePose:
    """The right camera's pose from an unrectified pair, with ``rig``'s intrinsics and baseline (scale)."""
    pts1, pts2 = match_features(left, right, method=method)
    return pose_from_matches(
        pts1, pts2, rig.intrinsic_matrix(), K_right, rig.baseline, threshold_px=threshold_px, min_inliers=min_inliers
    )
