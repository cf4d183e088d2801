"""Raw camera models (core/lens.py) against OpenCV's and COLMAP's own implementations, on random lenses and points."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stereocalib.core.lens import Lens, RawRig
from stereocalib.errors import StereocalibError

W, H = 752, 480
EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


def _radtan(g: np.random.Generator, k3: bool) -> Lens:
    """A random machine-vision lens at 752x480 (EuRoC-like) whose distortion is one-to-one over the image."""
    k1 = g.uniform(-0.4, 0.1)
    k = [k1, 0.45 * k1**2 + g.uniform(0.0, 0.1), *g.uniform(-2e-3, 2e-3, 2)]
    return Lens("radtan", g.uniform(420, 520), g.uniform(420, 520), g.uniform(340, 410), g.uniform(210, 270),
                tuple(k + ([g.uniform(0.0, 0.02)] if k3 else [])))  # fmt: skip


def _fisheye(g: np.random.Generator) -> Lens:
    k = (g.uniform(-0.05, 0.05), g.uniform(-0.02, 0.02), g.uniform(-0.01, 0.01), g.uniform(-0.003, 0.003))
    return Lens("fisheye", g.uniform(380, 420), g.uniform(380, 420), g.uniform(360, 390), g.uniform(230, 250), k)


def _points(g: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """Optical-frame points in front of the camera, within +-spread of the axis in normalised coordinates."""
    z = g.uniform(2.0, 40.0, n)
    return np.stack([g.uniform(-spread, spread, n) * z, g.uniform(-spread, spread, n) * z, z], -1)


def _pixels() -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0:H:7, 0:W:7].astype(float)
    return u.ravel(), v.ravel()


@pytest.mark.parametrize("k3", [False, True])
def test_radtan_projection_is_opencvs(k3):
    g = np.random.default_rng(1 + k3)
    for _ in range(5):
        lens = _radtan(g, k3)
        points = _points(g, 500, 0.8)
        rvec, tvec = g.normal(0, 0.1, 3), g.normal(0, 0.3, 3)
        expected, _ = cv2.projectPoints(points, rvec, tvec, lens.K, lens.D)
        moved = points @ cv2.Rodrigues(rvec)[0].T + tvec
        np.testing.assert_allclose(lens.project(moved), expected[:, 0], atol=1e-9)


def test_fisheye_projection_is_opencvs():
    g = np.random.default_rng(3)
    for _ in range(5):
        lens = _fisheye(g)
        points = _points(g, 500, 3.0)  # up to 77 deg off the axis
        expected, _ = cv2.fisheye.projectPoints(points[:, None], np.zeros(3), np.zeros(3), lens.K, lens.D)
        np.testing.assert_allclose(lens.project(points), expected[:, 0], atol=1e-9)
    assert np.isnan(lens.project([[1.0, 0.0, -1.0], [0.0, 0.0, 0.0]])).all()  # behind the camera


@pytest.mark.parametrize("kind", ["radtan", "radtan-k3", "fisheye"])
def test_rays_are_opencvs_undistortion_over_the_image(kind):
    g = np.random.default_rng(5)
    u, v = _pixels()
    for _ in range(3):
        lens = _fisheye(g) if kind == "fisheye" else _radtan(g, kind == "radtan-k3")
        undistort = cv2.fisheye.undistortPoints if kind == "fisheye" else cv2.undistortPoints
        expected = undistort(np.stack([u, v], -1)[:, None], lens.K, lens.D, criteria=EXACT)[:, 0]
        rays = lens.rays(u, v)
        assert not np.isnan(rays).any()
        np.testing.assert_allclose(rays[:, :2], expected, atol=1e-8)
        np.testing.assert_array_equal(rays[:, 2], 1.0)
        np.testing.assert_allclose(np.linalg.norm(lens.rays(u, v, unit=True), axis=-1), 1.0, atol=1e-12)
        # Every pixel's ray projects back onto the pixel (1e-10 normalised is ~1e-7 px).
        np.testing.assert_allclose(lens.project(rays * g.uniform(1, 50, (len(u), 1))), np.stack([u, v], -1), atol=1e-6)


def test_distort_of_undistort_is_the_identity_over_the_image():
    g = np.random.default_rng(7)
    u, v = _pixels()
    for lens in [_radtan(g, True) for _ in range(3)] + [_fisheye(g) for _ in range(3)]:
        xd, yd = (u - lens.u0) / lens.fx, (v - lens.v0) / lens.fy
        x, y = lens.undistort(xd, yd)
        back = lens.distort(x, y)
        assert max(np.abs(back[0] - xd).max(), np.abs(back[1] - yd).max()) < 1e-10
        assert np.abs(np.hypot(x, y) - np.hypot(xd, yd)).max() > 0.01  # the lens does distort


def test_undistortion_refuses_points_beyond_the_fold():
    lens = Lens("radtan", 400.0, 400.0, 300.0, 200.0, (-0.4, 0.0, 0.0, 0.0))
    fold = lens.max_radius  # r (1 - 0.4 r²) peaks at r² = 1 / 1.2
    assert math.isclose(fold, math.sqrt(1 / 1.2), rel_tol=1e-12)
    peak = fold * (1 - 0.4 * fold**2)
    x, y = lens.undistort([0.5 * peak, 0.999 * peak, 1.01 * peak], [0.0, 0.0, 0.0])
    assert np.isfinite(x[:2]).all() and np.isnan(x[2]) and np.isnan(y[2])
    assert x[1] < fold  # the root on the one-to-one side, not the one beyond the fold
    assert Lens("radtan", 1.0, 1.0, 0.0, 0.0, (-0.1, 0.3, 0.0, 0.0)).max_radius == math.inf
    fisheye = Lens("fisheye", 300.0, 300.0, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0))
    assert fisheye.max_radius == math.inf and np.isnan(fisheye.undistort([math.pi / 2 + 0.01], [0.0])[0]).all()


def test_colmap_models_are_colmaps():
    pycolmap = pytest.importorskip("pycolmap")
    g = np.random.default_rng(9)
    lenses = [_radtan(g, False), _radtan(g, True), _fisheye(g), Lens("pinhole", 500.0, 510.0, 370.0, 240.0)]
    for lens, name in zip(lenses, ("OPENCV", "FULL_OPENCV", "OPENCV_FISHEYE", "PINHOLE")):
        assert lens.colmap_model == name
        assert Lens.from_colmap(lens.colmap_model, lens.colmap_params) == lens
        camera = pycolmap.Camera(model=name, width=W, height=H, params=list(lens.colmap_params))
        points = _points(g, 300, 0.6)
        colmap_px = np.array([camera.img_from_cam(p).ravel() for p in points])
        np.testing.assert_allclose(lens.project(points), colmap_px - 0.5, atol=1e-8)  # COLMAP's centres at +0.5
    assert Lens.from_colmap("SIMPLE_RADIAL", [400, 300.5, 200.5, -0.1]) == Lens(
        "radtan", 400, 400, 300, 200, (-0.1, 0, 0, 0)
    )
    assert Lens.from_colmap("SIMPLE_PINHOLE", [400, 300.5, 200.5]) == Lens("pinhole", 400, 400, 300, 200)


def test_resized_and_cropped_lenses_see_the_same_points_in_the_resized_and_cropped_images():
    g = np.random.default_rng(13)
    lens, points = _radtan(g, True), _points(g, 200, 0.6)
    uv = lens.project(points)
    np.testing.assert_allclose(lens.cropped(30, 12).project(points), uv - [30, 12], atol=1e-9)
    half = lens.resized((W, H), (W // 2, H // 2))
    np.testing.assert_allclose(half.project(points), (uv + 0.5) / 2 - 0.5, atol=1e-9)  # design.md 1.3
    assert half.coefficients == lens.coefficients and lens.scaled(0.5) == half


def test_opencv_vectors_round_trip():
    lens = Lens("radtan", 400, 401, 300, 200, (-0.3, 0.1, 1e-3, -1e-3, 0.02))
    assert Lens.from_opencv(lens.K, lens.D) == lens
    assert Lens.from_opencv(lens.K, np.r_[lens.D, 0, 0, 0]) == lens  # an 8-term vector with zero rational terms
    assert Lens.from_opencv(lens.K, np.zeros(5), "pinhole") == Lens("pinhole", 400, 401, 300, 200)
    assert Lens("pinhole", 400, 401, 300, 200).D.tolist() == [0.0] * 5


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Lens("fisheye", 300, 300, 10, 10, (0.1, 0, 0, 0, 0)), "lens fisheye: takes 4 distortion"),
        (lambda: Lens("radtan", -300, 300, 10, 10, (0, 0, 0, 0)), "fx must be a positive focal length"),
        (lambda: Lens("radtan", 300, 300, float("nan"), 10, (0, 0, 0, 0)), "u0 must be a finite principal point"),
        (lambda: Lens("OPENCV", 300, 300, 10, 10), "use Lens.from_colmap"),
        (lambda: Lens("pinhole", 300, 300, 10, 10, (0.1, 0, 0, 0)), "lens pinhole: takes 0"),
        (lambda: Lens.from_opencv(np.eye(3), [0.1, 0, 0, 0], "pinhole"), "lens pinhole takes no distortion"),
        (lambda: Lens.from_opencv(np.eye(3), np.r_[0.1, 0, 0, 0, 0, 0.2, 0, 0]), "rational and thin-prism"),
        (lambda: Lens.from_colmap("FULL_OPENCV", [1, 1, 0, 0] + [0] * 5 + [0.1, 0, 0]), "rational terms"),
        (lambda: Lens.from_colmap("OPENCV", [1, 1, 0, 0]), "takes 8 parameters, got 4"),
        (lambda: Lens.from_colmap("THIN_PRISM_FISHEYE", [1] * 12), "supported are"),
    ],
)
def test_bad_lenses_are_one_line_errors(make, message):
    with pytest.raises(StereocalibError, match=message) as info:
        make()
    assert "\n" not in str(info.value)


def test_rig_rectification_puts_a_point_on_one_row_in_both_cameras():
    g = np.random.default_rng(11)
    for model in ("radtan", "fisheye"):
        left, right = (_fisheye(g), _fisheye(g)) if model == "fisheye" else (_radtan(g, True), _radtan(g, False))
        R = cv2.Rodrigues(np.radians(g.uniform(-3, 3, 3)))[0]
        rig = RawRig(left, right, R, [-0.3, 0.01, -0.02], W, H)
        points = _points(g, 400, 0.4)
        raw_left, raw_right = left.project(points), right.project(points @ R.T + rig.T)
        rect = rig.stereo_rectify()
        undistort = cv2.fisheye.undistortPoints if model == "fisheye" else cv2.undistortPoints
        rows = [
            undistort(raw[:, None], lens.K, lens.D, R=rect[r], P=rect[p], criteria=EXACT)[:, 0, 1]
            for raw, lens, r, p in ((raw_left, left, "R1", "P1"), (raw_right, right, "R2", "P2"))
        ]
        assert np.abs(rows[0] - rows[1]).max() < 1e-4, model
        assert math.isclose(rig.baseline, math.sqrt(0.09 + 0.0001 + 0.0004))
        (lx, ly), (rx, ry) = rig.rectify_maps()
        assert lx.shape == (H, W) and lx.dtype == np.float32 and np.isfinite(ry).all()


def test_bad_rigs_are_one_line_errors():
    lens = Lens("pinhole", 300, 300, 10, 10)
    with pytest.raises(StereocalibError, match="not a rotation matrix"):
        RawRig(lens, lens, np.diag([1.0, 1.0, -1.0]), [-0.1, 0, 0], 20, 20)
    with pytest.raises(StereocalibError, match="both cameras need one model"):
        RawRig(lens, Lens("fisheye", 300, 300, 10, 10, (0, 0, 0, 0)), np.eye(3), [-0.1, 0, 0], 20, 20)
    with pytest.raises(StereocalibError, match="3 finite values in metres"):
        RawRig(lens, lens, np.eye(3), [-0.1, 0], 20, 20)
