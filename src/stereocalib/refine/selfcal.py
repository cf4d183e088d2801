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

Solver: Levenberg-Marquardt with central-difference Jacobians (one pair of residual evaluations per column kind,
whatever the number of points), points and then motions eliminated by their Schur complements, so each step
solves a system over the intrinsics alone. It starts from an fx profile of held adjustments, solves jointly under
a Cauchy loss, drops badly fitting pairs and outlying points, and ends under a Huber loss. scipy's
``least_squares`` (trf, sparse Jacobian, lsmr) was tried first and stopped 1.6 % off in fx on an exact drive: its
inexact inner solve copes badly with the dense intrinsics block (docs/design.md section 6). The information of the
intrinsics is that Schur complement at the solution (noise estimated from the residuals), checked by the sandwich
covariance of the pairs' scores and calibrated on rendered drives (``SIGMA_SCALE``); how much of it the motion
supplies, the observability, is ``data_sigma``: each intrinsic's sigma with its own prior taken out.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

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
#: Huber threshold of the adjustment, in noise sigmas.
HUBER = 2.0
#: Cauchy scale of the first solves [px of a point's RMS residual]: points far beyond it barely count.
CAUCHY = 1.0
#: The adjustment stops when a step lowers the cost by less than this fraction.
TOLERANCE = 1e-7
#: Residuals beyond this many noise sigmas are outliers (dropped before the final solve).
OUTLIER_SIGMAS = 5.0
#: Focal lengths tried to initialise the adjustment: prior fx times FOCAL_GRID by PnP; then a profile of held
#: adjustments from that guess in steps of PROFILE_STEP (relative) over PROFILE_RANGE, on PROFILE_POINTS a pair.
FOCAL_GRID = np.geomspace(0.4, 2.5, 29)
PROFILE_STEP = 0.04
PROFILE_RANGE = (0.6, 1.7)
PROFILE_POINTS = 80

INTRINSICS = ("fx", "aspect", "u0", "v0", "doffs")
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


# --- the model -----------------------------------------------------------------------------------------------
def rotation_matrices(rotvecs: np.ndarray) -> np.ndarray:
    """(P, 3) rotation vectors [rad] -> (P, 3, 3) rotation matrices (Rodrigues)."""
    theta = np.linalg.norm(rotvecs, axis=1)
    small = theta < 1e-12
    k = rotvecs / np.where(small, 1.0, theta)[:, None]
    K = np.zeros((len(rotvecs), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3)[None] + s * K + (1 - c) * (K @ K)


def rotation_angles_deg(rotvecs: np.ndarray) -> np.ndarray:
    """Angles [deg, 0..180] of the rotations given by (P, 3) rotation vectors."""
    R = rotation_matrices(rotvecs)
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))


def _pixels(intrinsics, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (u, v) of normalised coordinates (x, y) = (X / Z, Y / Z): fx, fy = aspect fx, the principal point."""
    fx, aspect, u0, v0 = intrinsics[:4]
    return fx * x + u0, aspect * fx * y + v0


def _normalised(intrinsics, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`_pixels`."""
    fx, aspect, u0, v0 = intrinsics[:4]
    return (u - u0) / fx, (v - v0) / (aspect * fx)


def _points_from_pixels(intrinsics, first: np.ndarray) -> np.ndarray:
    """Point parameters (N, 3) [x, y, w]: normalised left coordinates and inverse depth w = 1 / Z [1 / baselines]
    from frame-i observations (N, 4) [u_left, v_left, u_right, v_right] (w from the rectified disparity, with the
    disparity offset ``doffs`` of the intrinsics removed)."""
    doffs = intrinsics[4]
    x, y = _normalised(intrinsics, first[:, 0], (first[:, 1] + first[:, 3]) / 2)
    x_right, _ = _normalised(intrinsics, first[:, 2] - doffs, (first[:, 1] + first[:, 3]) / 2)
    return np.stack([x, y, np.maximum(x - x_right, 1e-4)], axis=1)


def project_pair(intrinsics, motions: np.ndarray, points: np.ndarray, pair_index: np.ndarray):
    """Predicted observations of points ([x, y, w] in frame i: :func:`_points_from_pixels`) in frames i and j:
    two (N, 4) arrays [u_left, v_left, u_right, v_right]. intrinsics: (fx, aspect, u0, v0, doffs); the right
    camera sits one baseline along the optical x axis, its pixels shifted by doffs; motions: (P, 6) rotation
    vector and translation [baselines] from frame i's optical frame to frame j's."""
    doffs = intrinsics[4]
    x, y, w = points.T
    X = np.stack([x / w, y / w, 1.0 / w], axis=1)
    R = rotation_matrices(motions[:, :3])[pair_index]
    Xj = np.einsum("nab,nb->na", R, X) + motions[pair_index, 3:]
    z = np.where(np.abs(Xj[:, 2]) < 1e-9, 1e-9, Xj[:, 2])
    xj, yj, wj = Xj[:, 0] / z, Xj[:, 1] / z, 1.0 / z
    out = []
    for xs, ys, ws in ((x, y, w), (xj, yj, wj)):
        u_left, v_left = _pixels(intrinsics, xs, ys)
        u_right, v_right = _pixels(intrinsics, xs - ws, ys)
        out.append(np.stack([u_left, v_left, u_right + doffs, v_right], axis=1))
    return out[0], out[1]


@dataclass
class _Problem:
    """The stacked observations of the frame pairs, which intrinsics are free, and their priors.

    The unknowns x = [free intrinsics (k), motions (P x 6), points (N x 3: u, v, d in frame i)]."""

    first: np.ndarray  # (N, 4) observations in frame i
    second: np.ndarray  # (N, 4) observations in frame j
    keys: np.ndarray  # (N, 2) observation keys (FramePair.keys)
    pair_index: np.ndarray  # (N,) which pair each point belongs to
    n_pairs: int
    free: list[str]  # intrinsics optimised, in INTRINSICS order
    fixed: dict[str, float]
    prior: dict[str, tuple[float, float]]  # name -> (value, sigma) for free intrinsics with a prior

    @property
    def k(self) -> int:
        return len(self.free)

    def split(self, x: np.ndarray):
        values = dict(self.fixed)
        values.update(zip(self.free, x[: self.k]))
        motions = x[self.k : self.k + 6 * self.n_pairs].reshape(-1, 6)
        points = x[self.k + 6 * self.n_pairs :].reshape(-1, 3)
        return tuple(values[n] for n in INTRINSICS), motions, points

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(N, 8) data residuals [px]: predicted minus observed, frame i then frame j."""
        intrinsics, motions, points = self.split(x)
        a, b = project_pair(intrinsics, motions, points, self.pair_index)
        return np.hstack([a - self.first, b - self.second])

    def prior_residuals(self, x: np.ndarray) -> np.ndarray:
        values = dict(zip(self.free, x[: self.k]))
        return np.array([(values[n] - m) / s for n, (m, s) in self.prior.items()])

    def jacobians(self, x: np.ndarray):
        """Central-difference Jacobians of the (N, 8) residuals: (N, 8, k + 6) for [intrinsics, own motion] and
        (N, 8, 3) for the own point. A point's residuals depend only on its own point and its pair's motion, so
        one pair of evaluations per column kind covers every point or pair at once. Central differences keep the
        exact degeneracies exact (e.g. fx and the translations on a straight drive) to about 1e-10."""
        k, P = self.k, self.n_pairs

        def derivative(columns: slice | int, h) -> np.ndarray:
            up, down = x.copy(), x.copy()
            up[columns] += h
            down[columns] -= h
            step = 2 * (h[:, None] if np.ndim(h) else h)
            return (self.residuals(up) - self.residuals(down)) / step

        camera = np.empty((len(self.first), 8, k + 6))
        point = np.empty((len(self.first), 8, 3))
        for c in range(k):
            camera[:, :, c] = derivative(c, 1e-5 * max(abs(x[c]), 1.0))
        for c in range(6):
            camera[:, :, k + c] = derivative(slice(k + c, k + 6 * P, 6), 1e-5)
        pts = x[k + 6 * P :].reshape(-1, 3)
        for c in range(3):
            point[:, :, c] = derivative(slice(k + 6 * P + c, None, 3), 1e-5 * np.maximum(np.abs(pts[:, c]), 1.0))
        return camera, point

    def pair_starts(self) -> np.ndarray:
        """Index of each pair's first point (points are stored pair by pair)."""
        return np.searchsorted(self.pair_index, np.arange(self.n_pairs))


def _robust(r: np.ndarray, loss: str) -> tuple[float, np.ndarray]:
    """(cost, IRLS weights (N, 8)) of normalised residuals (N, 8). ``huber``: per coordinate, threshold
    ``HUBER``. ``cauchy``: per point, on the squared norm e2 of its eight residuals with scale ``CAUCHY`` (a wrong
    match is wrong in every coordinate, and Cauchy all but ignores it); used to find the basin before outliers
    are known."""
    if loss == "huber":
        a = np.abs(r)
        cost = np.where(a <= HUBER, 0.5 * a**2, HUBER * (a - 0.5 * HUBER))
        return float(cost.sum()), np.where(a <= HUBER, 1.0, HUBER / np.maximum(a, 1e-300))
    e2 = np.sum(r**2, axis=1)
    c2 = CAUCHY**2 * r.shape[1]
    cost = 0.5 * c2 * np.log1p(e2 / c2)
    return float(cost.sum()), np.broadcast_to((1.0 / (1.0 + e2 / c2))[:, None], r.shape)


def _per_pair(problem: _Problem, values: np.ndarray) -> np.ndarray:
    """Sums of per-point arrays (N, ...) over each pair's points -> (P, ...); zero for a pair without points."""
    starts = problem.pair_starts()
    counts = np.diff(np.append(starts, len(values)))
    sums = np.zeros((problem.n_pairs, *values.shape[1:]), dtype=values.dtype)
    if len(values):  # segments between the starts of the non-empty pairs only: an empty pair has no segment
        sums[counts > 0] = np.add.reduceat(values, starts[counts > 0], axis=0)
    return sums


@dataclass
class _Normal:
    """Gauss-Newton normal equations, per point and per pair. A point's camera block is [intrinsics (k), its pair's
    motion (6)]; ``camera_hessian`` and ``camera_gradient`` are those blocks summed over each pair's points
    (P, k + 6, k + 6) and (P, k + 6); the prior's terms are ``prior_hessian`` (k, k) and ``prior_gradient``."""

    camera_hessian: np.ndarray
    camera_gradient: np.ndarray
    prior_hessian: np.ndarray
    prior_gradient: np.ndarray
    point_hessian: np.ndarray  # (N, 3, 3)
    point_gradient: np.ndarray  # (N, 3)
    cross: np.ndarray  # (N, 3, k + 6)


def _normal_equations(
    problem: _Problem, x: np.ndarray, residuals_px: np.ndarray, noise_px: float, loss: str = "huber"
) -> _Normal:
    """Normal equations of the robust cost of residuals / noise (IRLS weights, :func:`_robust`), prior included."""
    camera, point = (j / noise_px for j in problem.jacobians(x))
    r = residuals_px / noise_px
    _, w = _robust(r, loss)
    point_w = np.swapaxes(point * w[:, :, None], 1, 2)  # (N, 3, 8)
    camera_w = np.swapaxes(camera * w[:, :, None], 1, 2)  # (N, k + 6, 8)
    k = problem.k
    prior_hessian, prior_gradient = np.zeros((k, k)), np.zeros(k)
    pr = problem.prior_residuals(x)
    for row, (name, (_, sigma)) in enumerate(problem.prior.items()):
        c = problem.free.index(name)
        prior_hessian[c, c] += 1.0 / sigma**2
        prior_gradient[c] += pr[row] / sigma
    return _Normal(
        camera_hessian=_per_pair(problem, camera_w @ camera),
        camera_gradient=_per_pair(problem, (camera_w @ r[:, :, None])[:, :, 0]),
        prior_hessian=prior_hessian,
        prior_gradient=prior_gradient,
        point_hessian=point_w @ point,
        point_gradient=(point_w @ r[:, :, None])[:, :, 0],
        cross=point_w @ camera,
    )


def _reduced(problem: _Problem, normal: _Normal, damping: float):
    """The system with points and motions eliminated: (S, g) over the free intrinsics, S dθ = -g, with Marquardt
    damping on every diagonal; and the back-substitution terms (point Hessian inverses, per-pair motion blocks)."""
    k = problem.k
    eye3 = np.eye(3)
    Hpp = normal.point_hessian * (1 + damping * eye3) + 1e-12 * eye3
    Hpp_inv = np.linalg.inv(Hpp)
    T = Hpp_inv @ normal.cross  # (N, 3, k + 6)
    Hc = normal.camera_hessian - _per_pair(problem, np.swapaxes(normal.cross, 1, 2) @ T)
    gc = normal.camera_gradient - _per_pair(problem, (np.swapaxes(T, 1, 2) @ normal.point_gradient[:, :, None])[..., 0])
    diagonal = np.einsum("pii->pi", normal.camera_hessian)
    Hc = Hc + damping * diagonal[:, :, None] * np.eye(k + 6)
    A = Hc[:, :k, :k].sum(axis=0) + normal.prior_hessian * (1 + damping)
    B = Hc[:, :k, k:]  # (P, k, 6)
    C_inv = np.linalg.inv(Hc[:, k:, k:] + 1e-12 * np.eye(6))
    BC = B @ C_inv
    S = A - np.sum(BC @ np.swapaxes(B, 1, 2), axis=0)
    g = gc[:, :k].sum(axis=0) + normal.prior_gradient - np.sum((BC @ gc[:, k:, None])[..., 0], axis=0)
    return S, g, (Hpp_inv, B, C_inv, gc)


def _step(problem: _Problem, normal: _Normal, damping: float) -> np.ndarray:
    """The damped Gauss-Newton step over all unknowns [intrinsics, motions, points]."""
    S, g, (Hpp_inv, B, C_inv, gc) = _reduced(problem, normal, damping)
    d_theta = -np.linalg.solve(S, g) if problem.k else np.zeros(0)
    d_motion = -(C_inv @ (gc[:, problem.k :] + np.swapaxes(B, 1, 2) @ d_theta)[..., None])[..., 0]  # (P, 6)
    d_camera = np.hstack([np.broadcast_to(d_theta, (len(normal.cross), problem.k)), d_motion[problem.pair_index]])
    coupled = normal.point_gradient + (normal.cross @ d_camera[:, :, None])[..., 0]
    d_point = -(Hpp_inv @ coupled[:, :, None])[..., 0]
    return np.concatenate([d_theta, d_motion.ravel(), d_point.ravel()])


def _adjust(problem: _Problem, x: np.ndarray, noise_px: float, iterations: int = 50, loss: str = "huber"):
    """Levenberg-Marquardt with points and motions eliminated, on the robust cost ``loss`` (:func:`_robust`) of
    residuals / noise. -> (x, cost, normal equations at the solution)."""

    def cost_of(x):
        r = problem.residuals(x)
        return _robust(r / noise_px, loss)[0] + 0.5 * float(np.sum(problem.prior_residuals(x) ** 2)), r

    cost, r = cost_of(x)
    damping = 1e-3
    for _ in range(iterations):
        normal = _normal_equations(problem, x, r, noise_px, loss)
        improved = converged = False
        while damping < 1e8:
            try:
                step = _step(problem, normal, damping)
            except np.linalg.LinAlgError:
                damping *= 10
                continue
            new_cost, new_r = cost_of(x + step)
            if np.isfinite(new_cost) and new_cost < cost:
                converged = cost - new_cost < TOLERANCE * cost
                x, cost, r = x + step, new_cost, new_r
                damping = max(damping / 3, 1e-9)
                improved = True
                break
            damping *= 4
        if not improved or converged:
            break
    return x, cost, _normal_equations(problem, x, r, noise_px, loss)


def _intrinsic_information(problem: _Problem, normal: _Normal) -> np.ndarray:
    """Information (inverse covariance) of the free intrinsics, points and motions eliminated, prior included."""
    return _reduced(problem, normal, 0.0)[0]


def _pair_scores(problem: _Problem, normal: _Normal) -> np.ndarray:
    """(P, k) each pair's efficient score for the free intrinsics: its gradient with its own points and motion
    eliminated (what the pair pulls on the intrinsics with; over all pairs they sum to minus the prior's pull at
    the optimum)."""
    _, _, (_, B, C_inv, gc) = _reduced(problem, normal, 0.0)
    k = problem.k
    return gc[:, :k] - (B @ C_inv @ gc[:, k:, None])[..., 0]


def _sandwich_covariance(problem: _Problem, normal: _Normal) -> np.ndarray:
    """Robust (sandwich) covariance of the free intrinsics: S^-1 (M + prior) S^-1, with S the reduced information,
    M the scatter of the pairs' efficient scores (times P / (P - 1) for P pairs) and the prior's own information:
    what the pairs' disagreement says, whatever the noise model. Infinite with fewer than 3 pairs."""
    scores = _pair_scores(problem, normal)[np.unique(problem.pair_index)]
    scores = scores - scores.mean(axis=0)
    P = len(scores)
    if P < 3:
        return np.full((problem.k, problem.k), np.inf)
    S_inv = _inverse(_intrinsic_information(problem, normal))
    return S_inv @ (scores.T @ scores * P / (P - 1) + normal.prior_hessian) @ S_inv


def _initial_motion(pair: FramePair, intrinsics) -> tuple[np.ndarray, float]:
    """Motion of frame i to frame j by PnP from frame i's triangulated points, and its mean squared residual
    (capped at 100 px^2 a point)."""
    fx, aspect, u0, v0 = intrinsics[:4]
    x, y, w = _points_from_pixels(intrinsics, pair.first).T
    X = np.stack([x / w, y / w, 1.0 / w], axis=1)
    K = np.array([[fx, 0, u0], [0, aspect * fx, v0], [0, 0, 1.0]])
    seen = pair.second[:, :2].copy()
    # RANSAC (threshold 1 % of the image width: the prior intrinsics may be far off), then all points refined.
    threshold = 0.01 * max(2.0 * abs(u0), 100.0)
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
    rng = np.random.default_rng(0)
    subset = []
    for p in pairs:
        keep = np.sort(rng.choice(len(p.first), min(PROFILE_POINTS, len(p.first)), replace=False))
        subset.append(replace(p))
        subset[-1].subset(keep)
    guess = _focal_guess(subset, intrinsics)
    up = int(math.log(PROFILE_RANGE[1]) / math.log1p(PROFILE_STEP))
    down = int(-math.log(PROFILE_RANGE[0]) / math.log1p(PROFILE_STEP))
    profile: dict[float, float] = {}
    for direction, steps in ((1, up), (-1, down)):
        x = None
        for n in range(steps + 1):
            f = guess * (1 + PROFILE_STEP) ** (direction * n)
            values = {**dict(zip(INTRINSICS, intrinsics)), **fixed, "fx": f}
            held = _problem(subset, [], values, {})
            if x is None:
                x = _initial_vector(held, subset, tuple(values[k] for k in INTRINSICS))
            x, cost, _ = _adjust(held, x, 1.0, iterations=10, loss="cauchy")
            profile[f] = cost
    return min(profile, key=profile.get)


def select_pairs(frames: Sequence[StereoFeatures], intrinsics) -> tuple[list[FramePair], int]:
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
            motion, _ = _initial_motion(pair, intrinsics)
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


def _problem(pairs: Sequence[FramePair], free, fixed, prior) -> _Problem:
    first = np.vstack([p.first for p in pairs])
    second = np.vstack([p.second for p in pairs])
    keys = np.vstack([p.keys for p in pairs])
    index = np.concatenate([np.full(len(p.first), k) for k, p in enumerate(pairs)])
    return _Problem(first, second, keys, index, len(pairs), free, fixed, prior)


def _initial_vector(problem: _Problem, pairs: Sequence[FramePair], intrinsics) -> np.ndarray:
    values = dict(zip(INTRINSICS, intrinsics))
    motions = np.concatenate([_initial_motion(p, intrinsics)[0] for p in pairs])
    points = _points_from_pixels(intrinsics, problem.first)
    return np.concatenate([[values[n] for n in problem.free], motions, points.ravel()])


def _subset(problem: _Problem, x: np.ndarray, keep: np.ndarray) -> tuple[_Problem, np.ndarray]:
    """The problem and unknowns restricted to the points ``keep``."""
    head = x[: problem.k + 6 * problem.n_pairs]
    points = x[problem.k + 6 * problem.n_pairs :].reshape(-1, 3)[keep]
    sub = _Problem(
        problem.first[keep],
        problem.second[keep],
        problem.keys[keep],
        problem.pair_index[keep],
        problem.n_pairs,
        problem.free,
        problem.fixed,
        problem.prior,
    )
    return sub, np.concatenate([head, points.ravel()])


def _noise(r: np.ndarray, parameters: int = 0) -> float:
    """Robust (MAD) standard deviation of the observations' noise [px] from the residuals ``r`` of a fit with
    ``parameters`` unknowns, at least 0.05 px. Fitted residuals are smaller than the noise: their variance is
    sigma^2 (n - p) / n, and each point's three parameters take 3 of its 8 coordinates (a factor 1.26 on sigma)."""
    n = r.size
    dof = math.sqrt(n / (n - parameters)) if 0 <= parameters < n else 1.0
    return max(1.4826 * float(np.median(np.abs(r))) * dof, 0.05)


def _inverse(information: np.ndarray) -> np.ndarray:
    """Covariance of an information matrix; directions it does not constrain get infinite variance."""
    if information.size == 0:
        return np.zeros_like(information)
    w, V = np.linalg.eigh((information + information.T) / 2)
    finite = w > 1e-12 * max(float(w.max()), 1e-300)
    cov = (V[:, finite] / w[finite]) @ V[:, finite].T
    unconstrained = (np.abs(V[:, ~finite]) > 1e-6).any(axis=1)
    cov[unconstrained, :] = np.inf
    cov[:, unconstrained] = np.inf
    return cov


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
    held = _problem(pairs, [], {**dict(zip(INTRINSICS, initial)), **fixed}, {})
    x, _, _ = _adjust(held, _initial_vector(held, pairs, initial), 1.0, loss="cauchy")
    x = np.concatenate([[dict(zip(INTRINSICS, initial))[n] for n in free], x])
    x, _, _ = _adjust(problem, x, 1.0, loss="cauchy")

    # Noise from the residuals; pairs that fit badly (a wrong motion or wrong matches) and outlying points are
    # dropped; then the final solve at that noise.
    r = problem.residuals(x)
    noise = _noise(r, x.size)
    per_pair = np.array([np.median(np.abs(r[problem.pair_index == p])) for p in range(problem.n_pairs)])
    bad_pairs = per_pair > BAD_PAIR_FACTOR * np.median(per_pair)
    inlier = np.all(np.abs(r) < OUTLIER_SIGMAS * noise, axis=1) & ~bad_pairs[problem.pair_index]
    problem, x = _subset(problem, x, inlier)
    x, _, _ = _adjust(problem, x, noise)
    r = problem.residuals(x)
    noise = _noise(r, x.size)
    x, _, normal = _adjust(problem, x, noise)
    r = problem.residuals(x)

    k = len(free)
    prior_information = np.zeros((k, k))
    for name, (_, s) in prior_terms.items():
        prior_information[free.index(name), free.index(name)] = 1.0 / s**2
    # A keypoint matched in two pairs enters twice with the same noise: the motion's information counts each
    # observation once by dividing by the mean reuse (between 1 and 2).
    reuse = problem.keys.size / len(np.unique(problem.keys))
    information = (_intrinsic_information(problem, normal) - prior_information) / reuse + prior_information
    posterior = _inverse(information)
    # What the motion alone says of each intrinsic: its marginal with its own prior taken out (the others' kept).
    data = np.diag([_inverse(information - np.diag(np.eye(k)[c] * np.diag(prior_information)))[c, c] for c in range(k)])
    # The formal covariance knows only the noise; wrong matches that survive, moving objects and a pair's own
    # quirks make the estimate scatter more. The sandwich measures that scatter from the pairs' disagreement; the
    # larger of the two, calibrated on rendered drives (SIGMA_SCALE, SIGMA_FLOOR_PX), is the statistical sigma.
    spread = np.diag(_sandwich_covariance(problem, normal)).copy()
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
