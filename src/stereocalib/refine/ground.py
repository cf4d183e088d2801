"""Ground-plane fit of a rectified disparity map -> the left camera's pitch, roll and height tz.

Frames (docs/design.md section 1): camera x forward (optical axis), y left, z up; R = Rz(yaw) Ry(pitch) Rx(roll) maps
camera to vehicle, ground at Z = 0. A camera point p lies on the ground when e_z . (R p + t) = 0, i.e.
n . p + tz = 0 with the up normal in camera coordinates n = R^T e_z (the third row of R):

    n = (-sin(pitch), cos(pitch) sin(roll), cos(pitch) cos(roll)),  so  pitch = -asin(n_x),
    roll = atan2(n_y, n_z),  tz = the plane's distance below the camera.  Yaw (and tx, ty) are unobservable.

Back-projecting (u, v, d) with the current fx, fy, u0, v0, baseline b gives p = (fx b / d) r with
r = (1, -a, -c), a = (u - u0) / fx, c = (v - v0) / fy, so the ground is the plane in (a, c, d) space

    d = k0 + k1 a + k2 c,   (k0, k1, k2) = fx b (-m_x, m_y, m_z),   m = n / tz,

which is what RANSAC and the least-squares refit fit: disparity noise is roughly uniform in pixels, so the
residual there is the right one to threshold (a metric one over-weights far points). Every plane hypothesis
whose normal lies more than ``max_tilt`` from the prior's up direction is rejected ("upright camera" prior),
so a facade cannot win. The metric residual (m) of the inlier points is reported beside the pixel one.

On a street the road is often the smaller part of the view below the horizon: raised pavements, grass verges and
the sides of parked cars beside it hold as many points, and a plane through road and pavement (one kerb height
apart, nearly one plane far away) outscores the road alone, tilted. So the plane is fitted to the lane ahead: the
points within :data:`CORRIDOR_HALF_WIDTH` of the camera sideways, Y = b (u - u0) / d at the prior's baseline,
where the car is about to drive (docs/design.md section 6, "Ground plane"). It is judged by its support there.

Not every scene is a forward road view. :func:`classify_scene` fits both the upright ground and the dominant plane
at any orientation (``fit_ground(..., upright=False)``) and says which kind of view the disparity map shows: a road
(an upright ground below the horizon, and no other plane filling the view), a camera looking down at a plane that
fills the view (a stereo head over a table: its pose is that plane's, any pitch), or neither (indoor, close range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import GROUND_POSE

#: Model error added (in quadrature) to the fit's statistical sigma: roads are not exact planes. This is what
#: weighs the fit against the prior; what a real road adds to the reported sigma is :data:`ROAD_SIGMA`.
MODEL_SIGMA: dict[str, float] = {"pitch": math.radians(0.2), "roll": math.radians(0.2), "tz": 0.02}
#: What real roads add to a fit's reported sigma as an estimate of the mount pose, in two parts (:func:`road_sigma`).
#: Per frame: the road is uneven and the body pitches and rolls on its springs. Measured as the frame-to-frame
#: spread of the fits with the published intrinsics and baseline beyond MODEL_SIGMA (pooled std over KITTI 06, 17
#: frames, and Karlsruhe 0023, 22 frames: pitch 0.42, roll 0.40 deg, tz 2.6 cm with the lane-ahead fit; the
#: whole-region fit before issue 30 gave 0.36, 0.57 deg, 2.5 cm; `bench/ground_scatter.py`); it averages over the
#: frames of a sequence.
ROAD_SIGMA: dict[str, float] = {"pitch": math.radians(0.37), "roll": math.radians(0.35), "tz": 0.017}
#: Shared by every frame of a drive, so it does not average: the road's cross slope (camber) and grade under the
#: car differ from the plane the fit sees ahead. Two KITTI road pairs put the fit's roll +0.80 and +0.92 deg off
#: their annotated road planes (issue 29); 0.5 deg holds both within 2 sigma. Pitch 0.2 deg and tz 1 cm: a grade
#: change of a few tenths of a degree within the view.
SHARED_SIGMA: dict[str, float] = {"pitch": math.radians(0.2), "roll": math.radians(0.5), "tz": 0.01}


def road_sigma(sigma: dict[str, float], frames: int = 1) -> dict[str, float]:
    """Ground-plane sigmas (pitch, roll [rad], tz [m]; a fit's or a fusion's) as the sigmas of the mount pose on a
    real road: ROAD_SIGMA / sqrt(frames) and SHARED_SIGMA added in quadrature. A sigma of 0 (known) stays 0."""
    out = dict(sigma)
    for name, s in sigma.items():
        if name in ROAD_SIGMA and math.isfinite(s) and s > 0:
            out[name] = math.sqrt(s**2 + ROAD_SIGMA[name] ** 2 / max(frames, 1) + SHARED_SIGMA[name] ** 2)
    return out


#: Largest angle (deg) between a plane's normal and the prior's up for it to count as the road: the upright fit's own
#: tolerance (``fit_ground``'s ``max_tilt_deg``). On 44 road pairs (KITTI 00 and 06, Karlsruhe, 12 synthetic drives,
#: the bundled example) the dominant plane, where one was found, lay 0.3-6.1 deg from the network's up.
ROAD_TILT_DEG = 15.0
#: Share of the valid disparities on one tilted plane above which that plane fills the view: synthetic table tops
#: seen from above hold 1.0 of them (real ones carry objects, hence well below); the tilted dominant planes of the
#: indoor Middlebury pairs (walls, a motorcycle's side) 0.42-0.45. (A road may hold up to 0.87, but it is not tilted.)
PLANE_FILLS_VIEW = 0.6
#: Half-width (m) of the lane ahead the upright fit uses (a car is 1.8 m wide, a lane about 3.5 m; parked cars and
#: kerbs start about 3 m to the side). On KITTI 00 and 06 a 1.5, 2 and 3 m half-width gave median heights within 2 cm of
#: each other; at 3 m KITTI 00's pavement tilted the roll by 0.5 deg.
CORRIDOR_HALF_WIDTH = 2.0
#: Least share of the lane's points on the fitted plane for it to count as the road (the old whole-region inlier
#: ratio threshold, now where the road is: 0.81-0.96 of the lane on the 62 KITTI 00 and 06 pairs, 0.53-0.99 on
#: Karlsruhe 0023's 64).
MIN_ROAD_SUPPORT = 0.3
#: Largest height (m) above or below the lane's plane at which a point beside the lane joins the fit: well under a
#: kerb (10-15 cm).
GROWTH_HEIGHT = 0.05
#: Largest roll (deg) of a ground plane from the prior's: a camera on a car is mounted within a few degrees of level
#: and the body rolls 1-2 deg in a turn. The lane alone pins the roll loosely where disparities are a few px: without
#: this bound (and the growth), 18 of 186 fits of rendered `driving-episodes` test pairs (224x112, fx about 110 px,
#: baselines 0.10-0.52 m) came out 5-12 deg off in roll; such a fit falls back.
MAX_ROLL_DEG = 5.0


def up_normal(pitch: float, roll: float) -> np.ndarray:
    """The vehicle's up direction in camera coordinates, n = R^T e_z (unit; yaw-free)."""
    cp = math.cos(pitch)
    return np.array([-math.sin(pitch), cp * math.sin(roll), cp * math.cos(roll)])


def pose_from_normal(n: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) in rad of the camera whose up direction in camera coordinates is ``n`` (any length)."""
    n = np.asarray(n, dtype=np.float64) / np.linalg.norm(n)
    return -math.asin(float(np.clip(n[0], -1.0, 1.0))), math.atan2(float(n[1]), float(n[2]))


def plane_from_coefficients(k: np.ndarray, fx: float, baseline: float) -> tuple[np.ndarray, np.ndarray]:
    """Disparity-plane coefficients (..., 3) -> (up normal (..., 3), height (...)) in the camera frame."""
    k = np.asarray(k, dtype=np.float64)
    m = np.stack([-k[..., 0], k[..., 1], k[..., 2]], axis=-1) / (fx * baseline)
    norm = np.linalg.norm(m, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return m / norm[..., None], 1.0 / norm


def _pose_of(k: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    n, h = plane_from_coefficients(k, fx, baseline)
    return np.array([*pose_from_normal(n), h])


@dataclass(frozen=True)
class GroundEstimate:
    """Result of :func:`fit_ground`. Angles in rad, tz and residual in m; the prior's values if not reliable.

    inlier_ratio: the plane's points / valid points in the ground region (diagnostic); road_support: the plane's
    points / valid points in the lane ahead (the criterion); residual: RMS point-to-plane distance of the
    inliers in the lane (m); residual_px: RMS disparity residual (px); n_points: valid points in the region; sigma:
    1-sigma of pitch, roll, tz (from the fit's covariance plus :data:`MODEL_SIGMA`; NaN if not reliable);
    reason: why the fit is not reliable ("" if it is); inliers: HxW mask of the ground inliers (None if not
    reliable).
    """

    pitch: float
    roll: float
    tz: float
    reliable: bool
    reason: str
    inlier_ratio: float = float("nan")
    road_support: float = float("nan")
    residual: float = float("nan")
    residual_px: float = float("nan")
    n_points: int = 0
    n_inliers: int = 0
    sigma: dict[str, float] = field(default_factory=lambda: dict.fromkeys(MODEL_SIGMA, float("nan")))
    inliers: np.ndarray | None = field(default=None, compare=False, repr=False)

    def values(self) -> dict[str, float]:
        return {"pitch": self.pitch, "roll": self.roll, "tz": self.tz}


def _fallback(prior: StereoRig, reason: str, **stats) -> GroundEstimate:
    return GroundEstimate(prior.pitch, prior.roll, prior.tz, reliable=False, reason=reason, **stats)


def _finite_or_zero(x: float) -> float:
    return x if math.isfinite(x) else 0.0


def _inlier_mask(k: np.ndarray, A: np.ndarray, d: np.ndarray, tol_px: float, tol_rel: float) -> np.ndarray:
    """(H, 3) hypotheses x (N, 3) design -> (H, N) inlier masks; tolerance tol_px + tol_rel * model."""
    model = k @ A.T
    return np.abs(d - model) <= tol_px + tol_rel * np.abs(model)


def _ransac_plane(
    A: np.ndarray,
    dv: np.ndarray,
    fx: float,
    baseline: float,
    up0: np.ndarray | None,
    cos_tilt: float,
    max_height: float,
    tol_px: float,
    tol_rel: float,
    min_tol_px: float,
    iterations: int,
    sample_size: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float] | None:
    """RANSAC plane of points (design rows A = (1, a, c), disparities dv), then least-squares refits on its inliers
    with the tolerance tightened towards 3 robust sigmas -> (coefficients k, the tolerances' final scale); None if
    no hypothesis lies within ``max_height`` m below the camera and, with an ``up0``, within acos(``cos_tilt``) of it.
    """
    n = len(dv)
    sub = rng.choice(n, size=min(sample_size, n), replace=False)
    triples = rng.integers(0, len(sub), size=(iterations, 3))
    As, ds = A[sub][triples], dv[sub][triples]
    good = np.abs(np.linalg.det(As)) > 1e-9
    k = np.linalg.solve(As[good], ds[good][..., None])[..., 0]
    normals, heights = plane_from_coefficients(k, fx, baseline)
    accepted = (heights > 0) & (heights <= max_height)
    if up0 is not None:
        accepted &= normals @ up0 >= cos_tilt
    if not accepted.any():
        return None
    k = k[accepted]
    best = k[int(np.argmax(_inlier_mask(k, A[sub], dv[sub], tol_px, tol_rel).sum(axis=1)))]
    scale = 1.0
    inl = _inlier_mask(best[None], A, dv, tol_px, tol_rel)[0]
    for _ in range(5):  # least-squares refit on the inliers; tighten the tolerance to the measured noise
        if inl.sum() < 3:
            break
        best = np.linalg.lstsq(A[inl], dv[inl], rcond=None)[0]
        robust_sigma = 1.4826 * float(np.median(np.abs(dv[inl] - A[inl] @ best)))
        scale = min(1.0, max(3.0 * robust_sigma / tol_px, min_tol_px / tol_px))
        inl = _inlier_mask(best[None], A, dv, scale * tol_px, scale * tol_rel)[0]
    return best, scale


def fit_ground(
    disparity: np.ndarray,
    rig: StereoRig,
    *,
    corridor_half_width: float = CORRIDOR_HALF_WIDTH,
    upright: bool = True,
    **options,
) -> GroundEstimate:
    """RANSAC ground plane of a disparity map (px, HxW, NaN invalid) with ``rig``'s fx, fy, u0, v0, baseline.

    ``rig``'s pitch and roll (0 where NaN) are the upright prior and place the ground region: the rows more
    than ``horizon_margin`` * H below its horizon. Hypotheses tilted more than ``max_tilt_deg`` from the
    prior's up direction, or more than ``max_height`` m below the camera, are rejected, and so is a fitted plane
    rolled more than ``max_roll_deg`` from the prior. The plane is fitted to the points of the lane ahead, those
    within ``corridor_half_width`` m (at the rig's baseline) of the camera sideways, |b (u - u0) / d|: where the car
    drives, which parked cars, walls, kerbs and pavements beside it do not reach (all points when the lane holds
    fewer than ``min_points``); it then grows to the region's points on it within ``growth_height`` m and is
    refitted once. Inliers are within ``tol_px`` + ``tol_rel`` * d of the plane, a tolerance the least-squares
    refits shrink towards 3 robust sigmas of their residual (not below ``min_tol_px``), so points where another
    surface meets the ground do not tilt the fit. The covariance of the least-squares refit is inflated by
    ``correlated_pixels`` (matching windows make neighbouring disparities dependent). Weak evidence (few
    points or inliers, fewer than ``min_road_support`` of the lane's points on the plane, no upright plane,
    sigma(pitch) over ``max_sigma_pitch_deg``, an RMS residual over ``max_residual`` m) returns
    the prior's pitch, roll and tz with ``reliable`` False and the reason. When the lane ahead gives no reliable
    plane (a car or a wall right ahead), the whole region is fitted instead and judged the same way; the lane's
    reason is kept if that fails too. ``options``: the keywords above (tolerances, limits, ``seed``).

    ``upright`` False fits the dominant plane at any orientation instead: every valid pixel of the image takes part,
    no tilt is rejected, no corridor is used, and the pose is that of a camera whose ground that plane is (a table
    seen from above: pitch near 90 deg); ``inlier_ratio`` is then its share of all valid pixels (see
    :func:`classify_scene`).
    """
    lane = _fit_plane(disparity, rig, corridor_half_width=corridor_half_width, upright=upright, **options)
    if lane.reliable or not upright or not math.isfinite(corridor_half_width):
        return lane
    wide = _fit_plane(disparity, rig, corridor_half_width=math.inf, upright=True, **options)
    return wide if wide.reliable else lane


def _fit_plane(
    disparity: np.ndarray,
    rig: StereoRig,
    *,
    max_tilt_deg: float = 15.0,
    horizon_margin: float = 0.05,
    tol_px: float = 0.5,
    tol_rel: float = 0.01,
    min_tol_px: float = 0.05,
    iterations: int = 300,
    sample_size: int = 4000,
    min_points: int = 300,
    min_inliers: int = 200,
    corridor_half_width: float = CORRIDOR_HALF_WIDTH,
    min_road_support: float = MIN_ROAD_SUPPORT,
    growth_height: float = GROWTH_HEIGHT,
    max_roll_deg: float = MAX_ROLL_DEG,
    max_height: float = 10.0,
    max_sigma_pitch_deg: float = 2.0,
    max_residual: float = 0.75,
    correlated_pixels: float = 25.0,
    seed: int = 0,
    upright: bool = True,
) -> GroundEstimate:
    """One fit of :func:`fit_ground` (its arguments), to the lane ahead or, with an infinite
    ``corridor_half_width``, to the whole region."""
    disparity = np.asarray(disparity, dtype=np.float64)
    H, W = disparity.shape
    fx, fy, u0, v0, b = rig.fx, rig.fy, rig.u0, rig.v0, rig.baseline
    pitch0, roll0 = _finite_or_zero(rig.pitch), _finite_or_zero(rig.roll)
    up0 = up_normal(pitch0, roll0)
    cos_tilt = math.cos(math.radians(max_tilt_deg))

    v_horizon = v0 - fy * math.tan(pitch0)
    row0 = int(min(H, max(0, math.ceil(v_horizon + horizon_margin * H)))) if upright else 0
    region = "below the horizon" if upright else "in the image"
    vv, uu = np.mgrid[row0:H, 0:W]
    d = disparity[row0:H]
    valid = np.isfinite(d) & (d > 0)
    n_points = int(valid.sum())
    if n_points < min_points:
        return _fallback(
            rig,
            f"too few valid disparities {region} ({n_points} < {min_points}): no textured ground visible",
            n_points=n_points,
        )
    a = (uu[valid] - u0) / fx
    c = (vv[valid] - v0) / fy
    dv = d[valid]
    A = np.stack([np.ones_like(a), a, c], axis=-1)
    lateral = np.abs(b * (uu[valid] - u0) / dv)  # m sideways of the camera (small-angle: yaw and roll ignored)
    corridor = lateral <= corridor_half_width if upright else np.ones(n_points, dtype=bool)
    if corridor.sum() < min_points:
        corridor = np.ones(n_points, dtype=bool)
    n_corridor = int(corridor.sum())

    rng = np.random.default_rng(seed)
    tolerances = (tol_px, tol_rel, min_tol_px)
    found = _ransac_plane(A[corridor], dv[corridor], fx, b, up0 if upright else None, cos_tilt, max_height,
                          *tolerances, iterations, sample_size, rng)  # fmt: skip
    if found is None:
        what = f"within {max_tilt_deg:g} deg of the upright prior" if upright else f"within {max_height:g} m"
        return _fallback(rig, f"no plane {what}: no ground visible", n_points=n_points)
    best, scale = found
    tolerance = (scale * tol_px, scale * tol_rel)
    # Grown from the lane to the points of the region on its plane within GROWTH_HEIGHT of it, refitted once: the
    # road's full width pins the roll, which the lane alone leaves loose at low resolution; far away, where a
    # pavement is within the disparity tolerance of the road, the heights are too uncertain to join.
    rays = np.stack([np.ones(n_points), -a, -c], axis=-1) * (fx * b / dv)[:, None]  # camera points (m)

    def on_plane(k: np.ndarray) -> np.ndarray:
        normal, height = plane_from_coefficients(k, fx, b)
        return _inlier_mask(k[None], A, dv, *tolerance)[0] & (np.abs(rays @ normal + height) <= growth_height)

    inl = on_plane(best) | (_inlier_mask(best[None], A, dv, *tolerance)[0] & corridor)
    if inl.sum() >= 3:
        best = np.linalg.lstsq(A[inl], dv[inl], rcond=None)[0]
        inl = on_plane(best) | (_inlier_mask(best[None], A, dv, *tolerance)[0] & corridor)
    on_lane = inl & corridor
    n_inliers = int(inl.sum())
    ratio = n_inliers / n_points
    support = int(on_lane.sum()) / n_corridor
    if n_inliers < max(min_inliers, 4) or not on_lane.any() or np.linalg.matrix_rank(A[inl]) < 3:
        return _fallback(
            rig,
            f"too few ground inliers ({n_inliers}, need {min_inliers} not on one line)",
            n_points=n_points,
            n_inliers=n_inliers,
            inlier_ratio=ratio,
            road_support=support,
        )

    normal, height = plane_from_coefficients(best, fx, b)
    pitch, roll = pose_from_normal(normal)
    res_px = dv[inl] - A[inl] @ best
    pts = rays[on_lane]
    stats = {
        "n_points": n_points,
        "n_inliers": n_inliers,
        "inlier_ratio": ratio,
        "road_support": support,
        "residual_px": float(np.sqrt(np.mean(res_px**2))),
        "residual": float(np.sqrt(np.mean((pts @ normal + height) ** 2))),
    }

    # Covariance of the coefficients, propagated to (pitch, roll, tz) by central differences.
    var = float(res_px @ res_px) / max(n_inliers - 3, 1) * correlated_pixels
    cov_k = var * np.linalg.inv(A[inl].T @ A[inl])
    steps = 1e-6 * (np.abs(best) + 1.0)
    J = np.stack(
        [(_pose_of(best + s * e, fx, b) - _pose_of(best - s * e, fx, b)) / (2 * s) for s, e in zip(steps, np.eye(3))],
        axis=-1,
    )
    stat = np.sqrt(np.diag(J @ cov_k @ J.T))
    sigma = {name: float(math.hypot(s, MODEL_SIGMA[name])) for name, s in zip(GROUND_POSE, stat)}

    if (upright and normal @ up0 < cos_tilt) or not 0 < height <= max_height:
        return _fallback(
            rig, f"refitted plane leaves the upright prior or lies {height:.1f} m below the camera", **stats
        )
    if upright and abs(roll - roll0) > math.radians(max_roll_deg):
        return _fallback(
            rig,
            f"ground plane rolled {math.degrees(roll - roll0):+.1f} deg from the prior (> {max_roll_deg:g})",
            **stats,
        )
    if support < min_road_support:
        where = "of the lane ahead" if n_corridor < n_points else region
        return _fallback(rig, f"little road support ({support:.2f} < {min_road_support:g} {where})", **stats)
    if sigma["pitch"] > math.radians(max_sigma_pitch_deg):
        return _fallback(
            rig,
            f"ground fit poorly conditioned (sigma pitch {math.degrees(sigma['pitch']):.2f} "
            f"deg > {max_sigma_pitch_deg:g})",
            **stats,
        )
    if stats["residual"] > max_residual:  # e.g. a swapped pair: a "plane" through scattered points
        return _fallback(
            rig,
            f"poor ground fit (RMS residual {stats['residual'] * 100:.0f} cm > {max_residual * 100:.0f} cm)",
            **stats,
        )
    mask = np.zeros((H, W), dtype=bool)
    mask[vv[valid][inl], uu[valid][inl]] = True
    return GroundEstimate(pitch, roll, float(height), reliable=True, reason="", sigma=sigma, inliers=mask, **stats)


@dataclass(frozen=True)
class SceneView:
    """What kind of view a disparity map shows (:func:`classify_scene`).

    kind: "road" (an upright ground plane below the horizon, and no tilted plane filling the view), "looking down"
    (a plane fills the view, tilted more than :data:`ROAD_TILT_DEG` from the prior's up, nearer at the bottom of the
    image: a camera looking down at a table or the floor) or "no road" (no upright ground found: indoor, close
    range, or a wall filling the view); reason: one phrase saying why ("" for a road); ground: the upright fit;
    plane: the dominant plane at any orientation, its pose that of a camera whose ground it is; plane_tilt_deg: the
    angle between its normal and the prior's up (deg; NaN if no plane); plane_fill: its share of the valid
    disparities.
    """

    kind: str
    reason: str
    ground: GroundEstimate
    plane: GroundEstimate
    plane_tilt_deg: float
    plane_fill: float

    @property
    def road(self) -> bool:
        return self.kind == "road"

    def facts(self) -> dict[str, float | str]:
        """Plain values for ``diagnostics`` (angles in deg, the plane's height in m at the prior's baseline)."""
        return {
            "scene": self.kind,
            "ground_found": float(self.ground.reliable),
            "ground_inlier_ratio": self.ground.inlier_ratio,
            "plane_tilt_deg": self.plane_tilt_deg,
            "plane_fill": self.plane_fill,
            "plane_pitch_deg": math.degrees(self.plane.pitch) if self.plane.reliable else math.nan,
            "plane_roll_deg": math.degrees(self.plane.roll) if self.plane.reliable else math.nan,
            "plane_height_m": self.plane.tz if self.plane.reliable else math.nan,
        }


def classify_scene(disparity: np.ndarray, rig: StereoRig, **options) -> SceneView:
    """The kind of view a disparity map (px, HxW, NaN invalid) shows, seen with ``rig``'s intrinsics, baseline and
    (upright prior) pitch and roll; ``options``: keywords of :func:`fit_ground` for both fits.

    The upright fit looks for the road below the prior's horizon; the dominant plane is fitted over the whole image
    at any orientation and any distance. A plane that fills the view (:data:`PLANE_FILLS_VIEW`), lies more than
    :data:`ROAD_TILT_DEG` from the prior's up and is nearer at the image bottom (its up normal has a positive z_cam
    component, so disparity grows downwards, as on any ground below a camera pitched less than 90 deg) is a ground
    the camera looks down at; one that is not (a wall) or no upright ground at all means "no road".
    """
    ground = fit_ground(disparity, rig, **options)
    plane = fit_ground(disparity, rig, **{**options, "upright": False, "max_height": math.inf})
    up = up_normal(_finite_or_zero(rig.pitch), _finite_or_zero(rig.roll))
    tilt, fill, normal = math.nan, 0.0, np.zeros(3)
    if plane.reliable:
        normal = up_normal(plane.pitch, plane.roll)
        tilt = math.degrees(math.acos(float(np.clip(normal @ up, -1.0, 1.0))))
        fill = plane.inlier_ratio
    fills = plane.reliable and fill >= PLANE_FILLS_VIEW and tilt > ROAD_TILT_DEG
    if fills and normal[2] > 0:
        kind = "looking down"
        reason = f"one plane holds {fill:.0%} of the view, {tilt:.0f} deg from the road's up, nearer at the bottom"
    elif fills:
        kind, reason = "no road", f"one plane holds {fill:.0%} of the view, {tilt:.0f} deg from the road's up (a wall)"
    elif not ground.reliable:
        kind, reason = "no road", f"no ground plane below the horizon ({ground.reason})"
    else:
        kind, reason = "road", ""
    return SceneView(kind, reason, ground, plane, tilt, fill)
