"""Tests of stereocalib.refine: ground-plane geometry, SGBM disparity, essential matrix, fusion, refine().

Scenes are ray-cast here (independent of the synthetic renderer): a ground plane Z = 0 with a procedural
value-noise texture of (X, Y), optionally a textured facade X = const and a side wall Y = const, sky beyond.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stereocalib import StereoRig
from stereocalib.core.camera import _rx, _ry, _rz
from stereocalib.refine import (
    compute_disparity,
    disparity_proxy,
    estimate_relative_pose,
    fit_ground,
    fuse,
    fuse_many,
    pose_from_matches,
    refine,
)
from stereocalib.refine.essential import euler_from_rotation
from stereocalib.refine.ground import plane_from_coefficients, pose_from_normal, up_normal
from stereocalib.refine.stereo import left_right_check

W, H = 256, 128
RIG = StereoRig(
    fx=180.0,
    fy=182.0,
    u0=W / 2 + 2.5,
    v0=H / 2 - 4.0,
    baseline=0.54,
    tx=1.2,
    ty=0.1,
    tz=1.5,
    pitch=math.radians(3.0),
    yaw=math.radians(2.0),
    roll=math.radians(1.5),
)
DEG = math.pi / 180.0
_TABLE = np.random.default_rng(7).random((256, 256))


def _value_noise(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    xi, yi = np.floor(x), np.floor(y)
    fx, fy = x - xi, y - yi
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    i, j = xi.astype(np.int64) & 255, yi.astype(np.int64) & 255
    t = _TABLE
    top = t[i, j] * (1 - fx) + t[(i + 1) & 255, j] * fx
    bottom = t[i, (j + 1) & 255] * (1 - fx) + t[(i + 1) & 255, (j + 1) & 255] * fx
    return top * (1 - fy) + bottom * fy


def _texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Procedural texture in [0, 1] of two surface coordinates (m): three octaves of value noise."""
    return sum(w * _value_noise(x / s + 17.0 * w, y / s) for s, w in ((0.06, 0.5), (0.25, 0.3), (1.0, 0.2)))


def _cast(
    rig: StereoRig,
    R: np.ndarray,
    centre: np.ndarray,
    shape,
    facade: float | None,
    wall: float | None,
    supersample: int = 1,
):
    """Ray-cast the scene from a camera (R: vehicle-from-camera, centre in the vehicle frame).

    Returns the grey image in [0, 1] (averaged over s x s samples per pixel) and, for s = 1, the depth x_cam
    in m (NaN for sky), each (H, W)."""
    h, w = shape
    s = supersample
    v, u = np.mgrid[0 : h * s, 0 : w * s]
    u, v = (u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5
    ray = np.stack([np.ones_like(u), -(u - rig.u0) / rig.fx, -(v - rig.v0) / rig.fy], axis=-1)
    dirs = ray @ R.T  # x_cam = 1 along each ray, so the ray parameter is the depth x_cam
    depth = np.full(u.shape, np.inf)
    grey = np.full(u.shape, 0.8)  # sky
    with np.errstate(divide="ignore", invalid="ignore"):
        surfaces = [(-centre[2] / dirs[..., 2], lambda p: _texture(p[..., 0], p[..., 1]))]
        if facade is not None:
            surfaces.append(((facade - centre[0]) / dirs[..., 0], lambda p: _texture(p[..., 1], p[..., 2])))
        if wall is not None:
            surfaces.append(((wall - centre[1]) / dirs[..., 1], lambda p: _texture(p[..., 0] + 9.0, p[..., 2])))
    for t, tex in surfaces:
        p = centre + t[..., None] * dirs
        hit = (t > 0) & (t < 200.0) & (t < depth) & (p[..., 2] > -1e-9) & (p[..., 2] < 12.0)
        depth = np.where(hit, t, depth)
        grey = np.where(hit, tex(p), grey)
    grey = grey.reshape(h, s, w, s).mean(axis=(1, 3))
    return grey, np.where(np.isfinite(depth), depth, np.nan) if s == 1 else None


def render_pair(
    rig: StereoRig = RIG,
    facade: float | None = None,
    wall: float | None = None,
    R_rel: np.ndarray | None = None,
    c_rel: np.ndarray | None = None,
):
    """uint8 left and right images; the right camera at c_rel with rotation R_rel in the left camera frame
    (rectified by default: R_rel = I, c_rel = (0, -baseline, 0))."""
    R = rig.rotation()
    R_rel = np.eye(3) if R_rel is None else R_rel
    c_rel = np.array([0.0, -rig.baseline, 0.0]) if c_rel is None else c_rel
    t = rig.translation()
    images = [
        _cast(rig, R, t, (H, W), facade, wall, supersample=3)[0],
        _cast(rig, R @ R_rel, t + R @ c_rel, (H, W), facade, wall, supersample=3)[0],
    ]
    return [np.clip(np.rint(g * 255), 0, 255).astype(np.uint8) for g in images]


def true_disparity(rig: StereoRig = RIG, facade: float | None = None) -> np.ndarray:
    """Exact left disparity fx * b / x_cam of the scene, NaN for sky."""
    _, depth = _cast(rig, rig.rotation(), rig.translation(), (H, W), facade, None)
    return rig.fx * rig.baseline / depth


def _pose_error(est, rig: StereoRig = RIG) -> tuple[float, float, float]:
    return abs(est.pitch - rig.pitch) / DEG, abs(est.roll - rig.roll) / DEG, abs(est.tz - rig.tz)


# --- ground-plane geometry ---------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_up_normal_is_rotated_z_axis(seed):
    rng = np.random.default_rng(seed)
    pitch, yaw, roll = rng.uniform(-0.4, 0.4, size=3)
    rig = StereoRig(pitch=pitch, yaw=yaw, roll=roll)
    n = up_normal(pitch, roll)
    np.testing.assert_allclose(n, rig.rotation().T @ np.array([0.0, 0.0, 1.0]), atol=1e-12)
    p_rec, r_rec = pose_from_normal(3.0 * n)
    assert p_rec == pytest.approx(pitch, abs=1e-12) and r_rec == pytest.approx(roll, abs=1e-12)


def test_disparity_plane_coefficients_match_rig_projection():
    # Three ground points through StereoRig.vehicle_to_pixel define the disparity plane exactly.
    X, Y = np.array([6.0, 9.0, 14.0]), np.array([-1.0, 2.0, 0.5])
    u, v, d = RIG.vehicle_to_pixel(X, Y, np.zeros(3))
    A = np.stack([np.ones(3), (u - RIG.u0) / RIG.fx, (v - RIG.v0) / RIG.fy], axis=-1)
    n, h = plane_from_coefficients(np.linalg.solve(A, d), RIG.fx, RIG.baseline)
    np.testing.assert_allclose(n, up_normal(RIG.pitch, RIG.roll), atol=1e-9)
    assert h == pytest.approx(RIG.tz, abs=1e-9)


def test_ground_fit_exact_disparity():
    est = fit_ground(true_disparity(), RIG.replace(pitch=0.0, roll=0.0))
    assert est.reliable, est.reason
    dp, dr, dh = _pose_error(est)
    assert dp < 0.01 and dr < 0.01 and dh < 1e-3
    assert est.inlier_ratio > 0.99 and est.residual < 1e-3
    assert est.sigma["pitch"] < 1 * DEG and est.sigma["tz"] < 0.05


def test_ground_fit_noisy_quantised_disparity():
    rng = np.random.default_rng(1)
    d = true_disparity()
    noisy = np.round((d + rng.normal(0, 0.15, d.shape)) * 16) / 16
    outliers = rng.random(d.shape) < 0.1
    noisy[outliers] = rng.uniform(1, 30, outliers.sum())
    est = fit_ground(noisy, RIG.replace(pitch=math.nan, roll=math.nan))
    assert est.reliable, est.reason
    dp, dr, dh = _pose_error(est)
    assert dp < 0.05 and dr < 0.05 and dh < 0.005
    assert 0.8 < est.inlier_ratio < 0.95


def test_upright_prior_rejects_facade():
    d = true_disparity(facade=RIG.tx + 5.0)
    below = np.arange(H)[:, None] > RIG.v0 - RIG.fy * math.tan(RIG.pitch)
    facade_px = below & (np.nan_to_num(d) != np.nan_to_num(true_disparity()))
    assert facade_px.sum() > 0.5 * (np.isfinite(d) & below).sum()  # the facade dominates the lower image
    est = fit_ground(d, RIG.replace(pitch=0.0, roll=0.0))
    assert est.reliable, est.reason
    dp, dr, dh = _pose_error(est)
    assert dp < 0.05 and dr < 0.05 and dh < 0.005
    unconstrained = fit_ground(d, RIG.replace(pitch=0.0, roll=0.0), max_tilt_deg=180.0)
    assert abs(unconstrained.pitch - RIG.pitch) > 10 * DEG or not unconstrained.reliable


def street_disparity(rig: StereoRig, lane: float = 2.8, kerb: float = 0.15, facade: float = 8.0) -> np.ndarray:
    """Exact left disparity (px, NaN for sky) of a street: the road Z = 0 for |Y| <= ``lane``, raised pavements
    Z = ``kerb`` from the kerbs to the facades |Y| = ``facade`` (12 m high), and four cars (1.8 x 1.5 m boxes) parked
    at the kerbs on both sides."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    dirs = np.stack([np.ones_like(u), -(u - rig.u0) / rig.fx, -(v - rig.v0) / rig.fy], axis=-1) @ rig.rotation().T
    c = rig.translation()
    depth = np.full(u.shape, np.inf)  # x_cam of the nearest surface along each ray (x_cam = 1 along dirs)

    def take(t: np.ndarray, hit: np.ndarray) -> None:
        np.copyto(depth, t, where=hit & (t > 0) & (t < depth))

    def at(t: np.ndarray) -> np.ndarray:
        return c + t[..., None] * dirs

    with np.errstate(divide="ignore", invalid="ignore"):
        t = -c[2] / dirs[..., 2]
        take(t, np.abs(at(t)[..., 1]) <= lane)
        t = (kerb - c[2]) / dirs[..., 2]
        take(t, (np.abs(at(t)[..., 1]) > lane) & (np.abs(at(t)[..., 1]) <= facade))
        for side in (-1.0, 1.0):
            for y, z_from, z_to in ((lane, 0.0, kerb), (facade, kerb, 12.0)):  # kerb faces, facades
                t = (side * y - c[1]) / dirs[..., 1]
                take(t, (at(t)[..., 2] >= z_from) & (at(t)[..., 2] <= z_to))
        for x_from, x_to, side in ((6.0, 11.0, 1.0), (13.0, 18.0, -1.0), (20.0, 25.0, 1.0), (9.0, 14.0, -1.0)):
            y_near, y_far = sorted((side * (lane - 1.8), side * lane))
            t0 = (np.array([x_from, y_near, 0.0]) - c) / dirs  # slab method: a box between two corners
            t1 = (np.array([x_to, y_far, 1.5]) - c) / dirs
            t_in, t_out = np.minimum(t0, t1).max(axis=-1), np.maximum(t0, t1).min(axis=-1)
            take(t_in, t_in <= t_out)
    return rig.fx * rig.baseline / np.where(np.isfinite(depth), depth, np.nan)


def test_parked_cars_and_pavements_do_not_capture_the_ground():
    # A narrow street: the pavements (15 cm up) and the parked cars' sides hold as many points below the horizon as
    # the road. A plane through road and pavements scores best over all of them (before issue 30 the fit came out
    # 1.2 deg and 7 cm off here); the lane ahead holds only road.
    rig = RIG.replace(fx=120.0, fy=120.0, pitch=2.0 * DEG, roll=1.0 * DEG, yaw=0.0, ty=0.0, tz=1.65)
    rng = np.random.default_rng(0)
    d = street_disparity(rig)
    d = np.round((d + rng.normal(0, 0.15, d.shape)) * 16) / 16
    est = fit_ground(d, rig.replace(pitch=0.0, roll=0.0))
    assert est.reliable, est.reason
    dp, dr, dh = _pose_error(est, rig)
    assert dp < 0.1 and dr < 0.1 and dh < 0.01
    assert est.road_support > est.inlier_ratio + 0.2  # the lane ahead is mostly road, the rest of the view is not


# --- SGBM on a rendered pair ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def textured_pair():
    return render_pair()


def test_left_right_check():
    dl = np.full((2, 10), 2.0, dtype=np.float32)
    dr = np.full((2, 10), 2.0, dtype=np.float32)
    dr[0, 3] = 5.0  # the match of left pixel 5 in row 0
    out = left_right_check(dl, dr, tolerance=1.0)
    assert np.isnan(out[0, 5]) and np.isnan(out[:, :2]).all()  # inconsistent, and matches outside the image
    assert np.isfinite(out[1, 2:]).all() and np.isfinite(out[0, 6:]).all()


def test_sgbm_disparity_matches_truth(textured_pair):
    left, right = textured_pair
    d = compute_disparity(left, right, max_disparity=RIG.fx * RIG.baseline / 3.0)
    truth = true_disparity()
    both = np.isfinite(d) & np.isfinite(truth)
    assert both.sum() > 0.3 * np.isfinite(truth).sum()
    err = np.abs(d[both] - truth[both])
    assert np.median(err) < 0.25 and np.mean(err < 1.0) > 0.9
    u, v = 150, 110
    assert disparity_proxy(d, u, v) == pytest.approx(truth[v, u], abs=0.3)
    # The sample-dict layout (torch float (3, H, W) in [0, 1]) gives the same map as uint8 arrays.
    as_tensor = [torch.from_numpy(np.repeat(im[None], 3, axis=0) / 255.0).float() for im in (left, right)]
    d_rgb = compute_disparity(
        np.repeat(left[..., None], 3, -1), np.repeat(right[..., None], 3, -1), max_disparity=RIG.fx * RIG.baseline / 3.0
    )
    np.testing.assert_array_equal(compute_disparity(*as_tensor, max_disparity=RIG.fx * RIG.baseline / 3.0), d_rgb)


def test_refine_recovers_pitch_roll_height(textured_pair):
    prior = RIG.replace(pitch=math.nan, roll=math.nan, tz=math.nan)
    res = refine(*textured_pair, prior, ref=(150.0, 110.0))
    assert not res.warnings, res.warnings
    dp, dr, dh = _pose_error(res.rig)
    assert dp < 0.2 and dr < 0.2 and dh < 0.02  # measured: 0.016 deg, 0.010 deg, 3 mm
    for k in ("fx", "fy", "u0", "v0", "baseline", "tx", "ty", "yaw"):
        assert getattr(res.rig, k) == getattr(prior, k)
    assert math.isfinite(res.sigma["pitch"]) and math.isnan(res.sigma["fx"])
    assert res.diagnostics["disparity"] == pytest.approx(true_disparity()[110, 150], abs=0.3)


def test_refine_fuses_with_prior_by_sigma(textured_pair):
    prior = RIG.replace(pitch=RIG.pitch + 2 * DEG, tz=RIG.tz + 0.3)
    sigma = {"pitch": 1 * DEG, "roll": 1 * DEG, "tz": 0.1}
    res = refine(*textured_pair, prior, sigma)
    g = res.diagnostics["ground"]
    w = sigma["pitch"] ** -2 / (sigma["pitch"] ** -2 + g["sigma"]["pitch"] ** -2)
    assert res.rig.pitch == pytest.approx(w * prior.pitch + (1 - w) * g["pitch"], rel=1e-9)
    assert abs(res.rig.pitch - RIG.pitch) < 0.6 * DEG and res.sigma["pitch"] < sigma["pitch"]


# --- degenerate input --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["constant", "sky", "noise-at-infinity", "tiny"])
def test_degenerate_pairs_fall_back_to_prior(kind):
    rng = np.random.default_rng(0)
    if kind == "constant":
        left = right = np.full((H, W, 3), 128, dtype=np.uint8)
    elif kind == "sky":
        left = right = np.repeat(np.linspace(230, 150, H)[:, None], W, axis=1).astype(np.uint8)
    elif kind == "noise-at-infinity":  # texture identical in both views: everything at infinite depth
        left = right = rng.integers(0, 256, (H, W)).astype(np.uint8)
    else:
        left, right = rng.integers(0, 256, (2, 8, 8)).astype(np.uint8)
    prior = RIG.replace(pitch=0.01, roll=0.0, tz=1.4)
    res = refine(left, right, prior, {"pitch": 0.02})
    assert res.warnings and "kept from the prior" in res.warnings[0]
    assert (res.rig.pitch, res.rig.roll, res.rig.tz) == (0.01, 0.0, 1.4)
    assert res.sigma["pitch"] == 0.02 and not res.diagnostics["ground"]["reliable"]
    unrectified = refine(left, right, prior, rectified=False)
    assert any("essential-matrix pose not used" in w for w in unrectified.warnings)
    assert not unrectified.diagnostics["essential"]["reliable"] and unrectified.rig.tz == 1.4


def test_refine_rejects_prior_without_intrinsics():
    from stereocalib.errors import StereocalibError

    with pytest.raises(StereocalibError, match="fx"):
        refine(np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8), StereoRig(baseline=0.5))


# --- essential matrix ----------------------------------------------------------------------------------------
def _rel(pitch_deg, yaw_deg, roll_deg):
    return _rz(yaw_deg * DEG) @ _ry(pitch_deg * DEG) @ _rx(roll_deg * DEG)


def _project(rig: StereoRig, p_cam: np.ndarray) -> np.ndarray:
    return np.stack([rig.u0 - rig.fx * p_cam[:, 1] / p_cam[:, 0], rig.v0 - rig.fy * p_cam[:, 2] / p_cam[:, 0]], 1)


@pytest.mark.parametrize("seed", range(3))
def test_euler_from_rotation_inverts_rig_rotation(seed):
    pitch, yaw, roll = np.random.default_rng(seed).uniform(-1.0, 1.0, 3)
    assert euler_from_rotation(StereoRig(pitch=pitch, yaw=yaw, roll=roll).rotation()) == pytest.approx(
        (pitch, yaw, roll), abs=1e-12
    )


def test_pose_from_synthetic_correspondences():
    rng = np.random.default_rng(3)
    angles = (2.0, -3.0, 1.5)  # pitch, yaw, roll of the right camera, degrees
    R_rel, c_rel = _rel(*angles), np.array([0.08, -0.5, 0.04])
    p = np.c_[rng.uniform(4, 40, 400), rng.uniform(-15, 15, 400), rng.uniform(-1.5, 6, 400)]
    left = _project(RIG, p) + rng.normal(0, 0.3, (400, 2))
    right = _project(RIG, (p - c_rel) @ R_rel) + rng.normal(0, 0.3, (400, 2))
    right[:40] = rng.uniform(0, W, (40, 2))  # 10 % outliers
    pose = pose_from_matches(left, right, RIG.intrinsic_matrix(), baseline=float(np.linalg.norm(c_rel)))
    assert pose.reliable and pose.n_inliers > 300
    assert np.allclose(np.degrees([pose.pitch, pose.yaw, pose.roll]), angles, atol=0.5)
    assert math.degrees(math.acos(pose.direction() @ c_rel / np.linalg.norm(c_rel))) < 3.0
    np.testing.assert_allclose(np.linalg.norm(pose.translation), np.linalg.norm(c_rel))


def test_pose_from_too_few_matches_falls_back():
    pose = pose_from_matches(np.zeros((4, 2)), np.zeros((4, 2)), RIG.intrinsic_matrix(), baseline=0.5)
    assert not pose.reliable and "too few" in pose.reason
    np.testing.assert_allclose(pose.translation, [0.0, -0.5, 0.0])


def test_essential_feature_path_on_rendered_pair():
    angles = (1.5, 2.0, -1.0)
    R_rel, c_rel = _rel(*angles), np.array([0.0, -RIG.baseline, 0.0])
    left, right = render_pair(facade=RIG.tx + 25.0, wall=RIG.ty + 4.0, R_rel=R_rel, c_rel=c_rel)
    pose = estimate_relative_pose(left, right, RIG)
    assert pose.reliable, pose.reason
    assert np.allclose(np.degrees([pose.pitch, pose.yaw, pose.roll]), angles, atol=0.5)
    assert pose.direction() @ np.array([0.0, -1.0, 0.0]) > math.cos(10 * DEG)
    res = refine(left, right, RIG, rectified=False)
    assert res.diagnostics["right_camera"]["ty"] == pytest.approx(-RIG.baseline, abs=0.1)
    assert any("rectified pair" in w for w in res.warnings)


# --- fusion ------------------------------------------------------------------------------------------------
def test_fuse_inverse_variance_by_hand():
    values, sigma = fuse(
        {"pitch": 0.02, "tz": 1.6}, {"pitch": 0.01, "tz": 0.1}, {"pitch": 0.01, "tz": 1.5}, {"pitch": 0.005, "tz": 0.1}
    )
    # weights 1e4 and 4e4: (0.02 * 1e4 + 0.01 * 4e4) / 5e4 = 0.012; sigma = 5e4 ** -0.5
    assert values["pitch"] == pytest.approx(0.012) and sigma["pitch"] == pytest.approx(0.0044721359549995)
    assert values["tz"] == pytest.approx(1.55) and sigma["tz"] == pytest.approx(0.1 / math.sqrt(2))


def test_fuse_missing_nan_and_exact():
    values, sigma = fuse(
        {"pitch": 0.3, "roll": math.nan, "tz": 1.0},
        {"tz": 0.0},
        {"pitch": 0.1, "roll": 0.02, "tz": 2.0},
        {"pitch": 0.5, "roll": 0.1, "tz": 0.1},
    )
    assert values["pitch"] == 0.1 and sigma["pitch"] == 0.5  # prior without sigma is uninformative
    assert values["roll"] == 0.02  # NaN value ignored
    assert values["tz"] == 1.0 and sigma["tz"] == 0.0  # zero sigma is exact
    values, sigma = fuse({"pitch": 0.3}, {}, {}, {})
    assert values["pitch"] == 0.3 and sigma["pitch"] == math.inf


def test_fuse_many_sequence():
    values, sigma = fuse_many([{"tz": 1.0}, {"tz": 2.0}, {"tz": 4.0}], [{"tz": 1.0}, {"tz": 2.0}, {"tz": 2.0}])
    # weights 1, 1/4, 1/4: (1 + 0.5 + 1) / 1.5 = 5/3; sigma = 1.5 ** -0.5
    assert values["tz"] == pytest.approx(5 / 3) and sigma["tz"] == pytest.approx(1.5**-0.5)
    with pytest.raises(ValueError):
        fuse_many([{"tz": 1.0}], [])
