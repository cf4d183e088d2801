"""One bundle-adjustment core for a stereo rig over a drive (docs/design.md section 6): the unknowns are a rig
model's parameters (shared by every frame), one motion per frame pair and three parameters per point; the solver is
Levenberg-Marquardt with the points and then the motions eliminated by their Schur complements, so each step solves
a system over the rig's parameters alone; its covariance is the reduced information, checked by the sandwich of the
pairs' scores.

A rig model says how a point [x, y, w] (normalised left coordinates and inverse depth in frame i, lengths in
baselines) appears in both views of frames i and j: ``names`` (its parameters, in order), ``project(values, motions,
points, pair_index)`` -> two (N, 4) arrays [u_left, v_left, u_right, v_right], and ``points(values, observations)``
-> (N, 3) start values from frame-i observations. :class:`RectifiedModel` is the rectified rig (one pinhole shared
by both cameras, the right one a baseline along x, a disparity offset).

Solver: central-difference Jacobians (one pair of residual evaluations per column kind, whatever the number of
points). scipy's ``least_squares`` (trf, sparse Jacobian, lsmr) stopped 1.6 % off in fx on an exact drive, pyceres
with Python cost functions was 300x slower (docs/design.md section 6): this solver stays, for speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stereocalib.core.lens import Lens

#: Distortion coefficients of each lens model a raw rig's cameras may have (OpenCV's D order; pinhole: none).
LENS_COEFFICIENTS = {"pinhole": (), "radtan": ("k1", "k2", "p1", "p2"), "fisheye": ("k1", "k2", "k3", "k4")}

#: Huber threshold of the adjustment, in noise sigmas.
HUBER = 2.0
#: Cauchy scale of the first solves [px of a point's RMS residual]: points far beyond it barely count.
CAUCHY = 1.0
#: The adjustment stops when a step lowers the cost by less than this fraction.
TOLERANCE = 1e-7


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


def cartesian(points: np.ndarray) -> np.ndarray:
    """(N, 3) point parameters [x, y, w] (normalised left coordinates, inverse depth) -> optical-frame points."""
    x, y, w = points.T
    return np.stack([x / w, y / w, 1.0 / w], axis=1)


def moved(points: np.ndarray, motions: np.ndarray, pair_index: np.ndarray) -> np.ndarray:
    """Frame-i points ([x, y, w]) in frame j's left optical frame: R X + t with each point's pair's motion
    ((P, 6): rotation vector, translation [baselines])."""
    R = rotation_matrices(motions[:, :3])[pair_index]
    return np.einsum("nab,nb->na", R, cartesian(points)) + motions[pair_index, 3:]


def _safe_depth(z: np.ndarray) -> np.ndarray:
    """Depths kept off zero (a point passing through a camera's plane gives large residuals, not infinities)."""
    return np.where(np.abs(z) < 1e-9, 1e-9, z)


class RectifiedModel:
    """The rectified rig: one pinhole (fx, fy = aspect fx, u0, v0) shared by both cameras, the right camera one
    baseline along the optical x axis, its pixels shifted by the disparity offset doffs [px]."""

    names = ("fx", "aspect", "u0", "v0", "doffs")

    def pixels(self, intrinsics, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (u, v) of normalised coordinates (x, y) = (X / Z, Y / Z): fx, fy = aspect fx, the principal point."""
        fx, aspect, u0, v0 = intrinsics[:4]
        return fx * x + u0, aspect * fx * y + v0

    def normalised(self, intrinsics, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of :meth:`pixels`."""
        fx, aspect, u0, v0 = intrinsics[:4]
        return (u - u0) / fx, (v - v0) / (aspect * fx)

    def points(self, intrinsics, first: np.ndarray) -> np.ndarray:
        """Point parameters (N, 3) [x, y, w]: normalised left coordinates and inverse depth w = 1 / Z [1 / baselines]
        from frame-i observations (N, 4) [u_left, v_left, u_right, v_right] (w from the rectified disparity, with the
        disparity offset ``doffs`` of the intrinsics removed)."""
        doffs = intrinsics[4]
        x, y = self.normalised(intrinsics, first[:, 0], (first[:, 1] + first[:, 3]) / 2)
        x_right, _ = self.normalised(intrinsics, first[:, 2] - doffs, (first[:, 1] + first[:, 3]) / 2)
        return np.stack([x, y, np.maximum(x - x_right, 1e-4)], axis=1)

    def ideal_left(self, intrinsics, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The left camera matrix K and left pixels (N, 2) as a pinhole with K sees them (for PnP): as they are."""
        fx, aspect, u0, v0 = intrinsics[:4]
        return np.array([[fx, 0, u0], [0, aspect * fx, v0], [0, 0, 1.0]]), np.array(uv, dtype=np.float64)

    def project(self, intrinsics, motions: np.ndarray, points: np.ndarray, pair_index: np.ndarray):
        """Predicted observations of points ([x, y, w] in frame i: :meth:`points`) in frames i and j:
        two (N, 4) arrays [u_left, v_left, u_right, v_right]. intrinsics: (fx, aspect, u0, v0, doffs); the right
        camera sits one baseline along the optical x axis, its pixels shifted by doffs; motions: (P, 6) rotation
        vector and translation [baselines] from frame i's optical frame to frame j's."""
        doffs = intrinsics[4]
        x, y, w = points.T
        Xj = moved(points, motions, pair_index)
        z = _safe_depth(Xj[:, 2])
        xj, yj, wj = Xj[:, 0] / z, Xj[:, 1] / z, 1.0 / z
        out = []
        for xs, ys, ws in ((x, y, w), (xj, yj, wj)):
            u_left, v_left = self.pixels(intrinsics, xs, ys)
            u_right, v_right = self.pixels(intrinsics, xs - ws, ys)
            out.append(np.stack([u_left, v_left, u_right + doffs, v_right], axis=1))
        return out[0], out[1]


RECTIFIED = RectifiedModel()


class RawModel:
    """A raw rig: two lenses of one model (core.lens), each its own fx, aspect = fy / fx, u0, v0 and distortion,
    and the right camera's pose x_right = R x_left + T (OpenCV's convention) with R a rotation vector (rx, ry, rz)
    [rad] and T of unit length (the baseline is the unit) along (-1, ty, tz) / |(-1, ty, tz)|: a horizontal rig,
    the right camera to the right. Parameter names: ``left.fx``, ``left.aspect``, ``left.u0``, ``left.v0``,
    ``left.k1`` ..., ``right.*``, ``rx ry rz``, ``ty tz``."""

    def __init__(self, lens: str = "radtan") -> None:
        if lens not in LENS_COEFFICIENTS:
            raise ValueError(f"lens model {lens!r}: one of {', '.join(LENS_COEFFICIENTS)}")
        self.lens = lens
        camera = ("fx", "aspect", "u0", "v0", *LENS_COEFFICIENTS[lens])
        self.camera_names = camera
        self.names = (*(f"left.{n}" for n in camera), *(f"right.{n}" for n in camera), "rx", "ry", "rz", "ty", "tz")

    def rig(self, values) -> tuple[Lens, Lens, np.ndarray, np.ndarray]:
        """(left lens, right lens, R (3, 3), T (3,) of unit length) of a parameter tuple in :attr:`names` order."""
        c = len(self.camera_names)
        lenses = [
            Lens(
                self.lens,
                values[o],
                values[o] * values[o + 1],
                values[o + 2],
                values[o + 3],
                tuple(values[o + 4 : o + c]),
            )
            for o in (0, c)
        ]
        rx, ry, rz, ty, tz = values[2 * c :]
        R = rotation_matrices(np.array([[rx, ry, rz]], dtype=np.float64))[0]
        T = np.array([-1.0, ty, tz]) / math.sqrt(1.0 + ty * ty + tz * tz)
        return lenses[0], lenses[1], R, T

    def values(self, left: Lens, right: Lens, R: np.ndarray, T: np.ndarray) -> tuple[float, ...]:
        """The parameter tuple of a rig (T's length is dropped: it is the unit)."""
        import cv2

        T = np.asarray(T, dtype=np.float64).reshape(3)
        rotation = cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()
        cameras = [(lens.fx, lens.fy / lens.fx, lens.u0, lens.v0, *lens.coefficients) for lens in (left, right)]
        return (*cameras[0], *cameras[1], *rotation, T[1] / -T[0], T[2] / -T[0])

    @staticmethod
    def _pixels(lens: Lens, X: np.ndarray) -> np.ndarray:
        z = _safe_depth(X[:, 2])
        xd, yd = lens.distort(X[:, 0] / z, X[:, 1] / z)
        return np.stack([lens.fx * xd + lens.u0, lens.fy * yd + lens.v0], axis=1)

    def points(self, values, first: np.ndarray) -> np.ndarray:
        """Point parameters (N, 3) [x, y, w] from frame-i observations (N, 4) [u_left, v_left, u_right, v_right]:
        both rays undistorted and the left one's depth triangulated (least squares); far or untriangulable
        points get w = 1e-4 (10,000 baselines)."""
        left, right, R, T = self.rig(values)
        xl, yl = left.normalized(first[:, 0], first[:, 1])
        xr, yr = right.normalized(first[:, 2], first[:, 3])
        d = np.stack([xl, yl, np.ones_like(xl)], axis=1) @ R.T  # the left ray in the right frame
        r = np.stack([xr, yr, np.ones_like(xr)], axis=1)
        # Z d + T = lam r: the normal equations of [d, -r] [Z, lam] = -T.
        a, b, c = np.sum(d * d, 1), -np.sum(d * r, 1), np.sum(r * r, 1)
        e, f = -(d @ T), r @ T
        depth = (e * c - b * f) / (a * c - b * b)
        w = np.where(np.isfinite(depth) & (depth > 1e-4), 1.0 / np.where(depth > 1e-4, depth, 1.0), 1e-4)
        return np.stack([np.nan_to_num(xl), np.nan_to_num(yl), np.minimum(w, 1e4)], axis=1)

    def ideal_left(self, values, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The left camera matrix K and left pixels (N, 2) undistorted, as a pinhole with K sees them (for PnP;
        NaN outside the lens's domain)."""
        left = self.rig(values)[0]
        x, y = left.normalized(uv[:, 0], uv[:, 1])
        return left.K, np.stack([left.fx * x + left.u0, left.fy * y + left.v0], axis=1)

    def project(self, values, motions: np.ndarray, points: np.ndarray, pair_index: np.ndarray):
        """Predicted observations of points ([x, y, w] in frame i's left camera: :meth:`points`) in frames i and j:
        two (N, 4) arrays [u_left, v_left, u_right, v_right] [px]."""
        left, right, R, T = self.rig(values)
        out = []
        for X in (cartesian(points), moved(points, motions, pair_index)):
            out.append(np.hstack([self._pixels(left, X), self._pixels(right, X @ R.T + T)]))
        return out[0], out[1]


@dataclass
class Problem:
    """The stacked observations of the frame pairs, which intrinsics are free, and their priors.

    The unknowns x = [free intrinsics (k), motions (P x 6), points (N x 3: u, v, d in frame i)]."""

    first: np.ndarray  # (N, 4) observations in frame i
    second: np.ndarray  # (N, 4) observations in frame j
    keys: np.ndarray  # (N, 2) observation keys (FramePair.keys)
    pair_index: np.ndarray  # (N,) which pair each point belongs to
    n_pairs: int
    free: list[str]  # the model's parameters optimised, in its order
    fixed: dict[str, float]
    prior: dict[str, tuple[float, float]]  # name -> (value, sigma) for free intrinsics with a prior
    model: RectifiedModel | RawModel = RECTIFIED  # how the rig's parameters project a point

    @property
    def k(self) -> int:
        return len(self.free)

    def split(self, x: np.ndarray):
        values = dict(self.fixed)
        values.update(zip(self.free, x[: self.k]))
        motions = x[self.k : self.k + 6 * self.n_pairs].reshape(-1, 6)
        points = x[self.k + 6 * self.n_pairs :].reshape(-1, 3)
        return tuple(values[n] for n in self.model.names), motions, points

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(N, 8) data residuals [px]: predicted minus observed, frame i then frame j."""
        intrinsics, motions, points = self.split(x)
        a, b = self.model.project(intrinsics, motions, points, self.pair_index)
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


def robust(r: np.ndarray, loss: str) -> tuple[float, np.ndarray]:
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


def per_pair(problem: Problem, values: np.ndarray) -> np.ndarray:
    """Sums of per-point arrays (N, ...) over each pair's points -> (P, ...); zero for a pair without points."""
    starts = problem.pair_starts()
    counts = np.diff(np.append(starts, len(values)))
    sums = np.zeros((problem.n_pairs, *values.shape[1:]), dtype=values.dtype)
    if len(values):  # segments between the starts of the non-empty pairs only: an empty pair has no segment
        sums[counts > 0] = np.add.reduceat(values, starts[counts > 0], axis=0)
    return sums


@dataclass
class Normal:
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


def normal_equations(
    problem: Problem, x: np.ndarray, residuals_px: np.ndarray, noise_px: float, loss: str = "huber"
) -> Normal:
    """Normal equations of the robust cost of residuals / noise (IRLS weights, :func:`robust`), prior included."""
    camera, point = (j / noise_px for j in problem.jacobians(x))
    r = residuals_px / noise_px
    _, w = robust(r, loss)
    point_w = np.swapaxes(point * w[:, :, None], 1, 2)  # (N, 3, 8)
    camera_w = np.swapaxes(camera * w[:, :, None], 1, 2)  # (N, k + 6, 8)
    k = problem.k
    prior_hessian, prior_gradient = np.zeros((k, k)), np.zeros(k)
    pr = problem.prior_residuals(x)
    for row, (name, (_, sigma)) in enumerate(problem.prior.items()):
        c = problem.free.index(name)
        prior_hessian[c, c] += 1.0 / sigma**2
        prior_gradient[c] += pr[row] / sigma
    return Normal(
        camera_hessian=per_pair(problem, camera_w @ camera),
        camera_gradient=per_pair(problem, (camera_w @ r[:, :, None])[:, :, 0]),
        prior_hessian=prior_hessian,
        prior_gradient=prior_gradient,
        point_hessian=point_w @ point,
        point_gradient=(point_w @ r[:, :, None])[:, :, 0],
        cross=point_w @ camera,
    )


def reduced(problem: Problem, normal: Normal, damping: float):
    """The system with points and motions eliminated: (S, g) over the free intrinsics, S dθ = -g, with Marquardt
    damping on every diagonal; and the back-substitution terms (point Hessian inverses, per-pair motion blocks)."""
    k = problem.k
    eye3 = np.eye(3)
    Hpp = normal.point_hessian * (1 + damping * eye3) + 1e-12 * eye3
    Hpp_inv = np.linalg.inv(Hpp)
    T = Hpp_inv @ normal.cross  # (N, 3, k + 6)
    Hc = normal.camera_hessian - per_pair(problem, np.swapaxes(normal.cross, 1, 2) @ T)
    gc = normal.camera_gradient - per_pair(problem, (np.swapaxes(T, 1, 2) @ normal.point_gradient[:, :, None])[..., 0])
    diagonal = np.einsum("pii->pi", normal.camera_hessian)
    Hc = Hc + damping * diagonal[:, :, None] * np.eye(k + 6)
    A = Hc[:, :k, :k].sum(axis=0) + normal.prior_hessian * (1 + damping)
    B = Hc[:, :k, k:]  # (P, k, 6)
    C_inv = np.linalg.inv(Hc[:, k:, k:] + 1e-12 * np.eye(6))
    BC = B @ C_inv
    S = A - np.sum(BC @ np.swapaxes(B, 1, 2), axis=0)
    g = gc[:, :k].sum(axis=0) + normal.prior_gradient - np.sum((BC @ gc[:, k:, None])[..., 0], axis=0)
    return S, g, (Hpp_inv, B, C_inv, gc)


def lm_step(problem: Problem, normal: Normal, damping: float) -> np.ndarray:
    """The damped Gauss-Newton step over all unknowns [intrinsics, motions, points]."""
    S, g, (Hpp_inv, B, C_inv, gc) = reduced(problem, normal, damping)
    d_theta = -np.linalg.solve(S, g) if problem.k else np.zeros(0)
    d_motion = -(C_inv @ (gc[:, problem.k :] + np.swapaxes(B, 1, 2) @ d_theta)[..., None])[..., 0]  # (P, 6)
    d_camera = np.hstack([np.broadcast_to(d_theta, (len(normal.cross), problem.k)), d_motion[problem.pair_index]])
    coupled = normal.point_gradient + (normal.cross @ d_camera[:, :, None])[..., 0]
    d_point = -(Hpp_inv @ coupled[:, :, None])[..., 0]
    return np.concatenate([d_theta, d_motion.ravel(), d_point.ravel()])


def adjust(problem: Problem, x: np.ndarray, noise_px: float, iterations: int = 50, loss: str = "huber"):
    """Levenberg-Marquardt with points and motions eliminated, on the robust cost ``loss`` (:func:`robust`) of
    residuals / noise. -> (x, cost, normal equations at the solution)."""

    def cost_of(x):
        r = problem.residuals(x)
        return robust(r / noise_px, loss)[0] + 0.5 * float(np.sum(problem.prior_residuals(x) ** 2)), r

    cost, r = cost_of(x)
    damping = 1e-3
    for _ in range(iterations):
        normal = normal_equations(problem, x, r, noise_px, loss)
        improved = converged = False
        while damping < 1e8:
            try:
                step = lm_step(problem, normal, damping)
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
    return x, cost, normal_equations(problem, x, r, noise_px, loss)


def intrinsic_information(problem: Problem, normal: Normal) -> np.ndarray:
    """Information (inverse covariance) of the free intrinsics, points and motions eliminated, prior included."""
    return reduced(problem, normal, 0.0)[0]


def pair_scores(problem: Problem, normal: Normal) -> np.ndarray:
    """(P, k) each pair's efficient score for the free intrinsics: its gradient with its own points and motion
    eliminated (what the pair pulls on the intrinsics with; over all pairs they sum to minus the prior's pull at
    the optimum)."""
    _, _, (_, B, C_inv, gc) = reduced(problem, normal, 0.0)
    k = problem.k
    return gc[:, :k] - (B @ C_inv @ gc[:, k:, None])[..., 0]


def sandwich_covariance(problem: Problem, normal: Normal) -> np.ndarray:
    """Robust (sandwich) covariance of the free intrinsics: S^-1 (M + prior) S^-1, with S the reduced information,
    M the scatter of the pairs' efficient scores (times P / (P - 1) for P pairs) and the prior's own information:
    what the pairs' disagreement says, whatever the noise model. Infinite with fewer than 3 pairs."""
    scores = pair_scores(problem, normal)[np.unique(problem.pair_index)]
    scores = scores - scores.mean(axis=0)
    P = len(scores)
    if P < 3:
        return np.full((problem.k, problem.k), np.inf)
    S_inv = covariance_of(intrinsic_information(problem, normal))
    with np.errstate(invalid="ignore"):  # unconstrained directions are inf in S^-1: they stay inf (or NaN -> inf)
        cov = S_inv @ (scores.T @ scores * P / (P - 1) + normal.prior_hessian) @ S_inv
    return np.where(np.isnan(cov), np.inf, cov)


def restricted(problem: Problem, x: np.ndarray, keep: np.ndarray) -> tuple[Problem, np.ndarray]:
    """The problem and unknowns restricted to the points ``keep``."""
    head = x[: problem.k + 6 * problem.n_pairs]
    points = x[problem.k + 6 * problem.n_pairs :].reshape(-1, 3)[keep]
    sub = Problem(
        problem.first[keep],
        problem.second[keep],
        problem.keys[keep],
        problem.pair_index[keep],
        problem.n_pairs,
        problem.free,
        problem.fixed,
        problem.prior,
        problem.model,
    )
    return sub, np.concatenate([head, points.ravel()])


def noise_sigma(r: np.ndarray, parameters: int = 0) -> float:
    """Robust (MAD) standard deviation of the observations' noise [px] from the residuals ``r`` of a fit with
    ``parameters`` unknowns, at least 0.05 px. Fitted residuals are smaller than the noise: their variance is
    sigma^2 (n - p) / n, and each point's three parameters take 3 of its 8 coordinates (a factor 1.26 on sigma)."""
    n = r.size
    dof = math.sqrt(n / (n - parameters)) if 0 <= parameters < n else 1.0
    return max(1.4826 * float(np.median(np.abs(r))) * dof, 0.05)


def covariance_of(information: np.ndarray) -> np.ndarray:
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
