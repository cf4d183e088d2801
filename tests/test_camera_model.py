"""StereoRig and stereocalib.core.geometry against independent formulas and real calibration numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from stereocalib import StereoRig
from stereocalib.core import geometry
from stereocalib.core.params import RIG_FIELDS
from stereocalib.io import cityscapes

#: A real Cityscapes camera file (the values published with the dataset's camera JSONs).
CITYSCAPES = {
    "extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1, "yaw": -0.0195, "z": 1.22},
    "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137},
}

rigs = st.builds(
    StereoRig,
    fx=st.floats(50, 3000),
    fy=st.floats(50, 3000),
    u0=st.floats(0, 2000),
    v0=st.floats(0, 1000),
    baseline=st.floats(0.05, 2.0),
    tx=st.floats(-3, 3),
    ty=st.floats(-1, 1),
    tz=st.floats(0.5, 3),
    pitch=st.floats(-0.5, 0.5),
    yaw=st.floats(-0.3, 0.3),
    roll=st.floats(-0.2, 0.2),
)


def rig_kwargs(rig: StereoRig, dtype=torch.float64) -> dict[str, torch.Tensor]:
    return {k: torch.tensor(v, dtype=dtype) for k, v in rig.to_dict().items()}


@settings(max_examples=200, deadline=None)
@given(rig=rigs, u=st.floats(0, 2000), v=st.floats(0, 1000), d=st.floats(0.5, 300))
def test_pixel_vehicle_pixel_round_trip(rig, u, v, d):
    X, Y, Z = rig.pixel_to_vehicle(u, v, d)
    u2, v2, d2 = rig.vehicle_to_pixel(X, Y, Z)
    assert u2 == pytest.approx(u, abs=1e-9, rel=1e-12)
    assert v2 == pytest.approx(v, abs=1e-9, rel=1e-12)
    assert d2 == pytest.approx(d, abs=1e-9, rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(rig=rigs, u=st.floats(0, 2000), v=st.floats(0, 1000), d=st.floats(0.5, 300))
def test_torch_geometry_agrees_with_rig(rig, u, v, d):
    p = rig_kwargs(rig)
    uvd = [torch.tensor(x, dtype=torch.float64) for x in (u, v, d)]
    X, Y, Z = geometry.pixel_to_vehicle(*uvd, **p)
    np.testing.assert_allclose([X, Y, Z], rig.pixel_to_vehicle(u, v, d), rtol=1e-12, atol=1e-9)
    u2, v2, d2 = geometry.vehicle_to_pixel(X, Y, Z, **p)
    np.testing.assert_allclose([u2, v2, d2], [u, v, d], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(geometry.rotation_matrix(p["pitch"], p["yaw"], p["roll"]), rig.rotation(), atol=1e-15)


def test_paper_equations_term_by_term():
    """Hand-computed case of paper Eq. 4a-5c (yaw = roll = 0)."""
    fx, fy, u0, v0, b = 100.0, 110.0, 60.0, 50.0, 0.5
    u, v, d = 80.0, 70.0, 10.0
    tx, ty, tz, p = 1.5, -0.2, 1.3, math.radians(10)
    x_cam = fx * b / d  # Eq. 4a: 5.0
    y_cam = -(x_cam / fx) * (u - u0)  # Eq. 4b: -1.0
    z_cam = (x_cam / fy) * (v0 - v)  # Eq. 4c: -100/110
    assert (x_cam, y_cam) == (5.0, -1.0)
    X = x_cam * math.cos(p) + z_cam * math.sin(p) + tx  # Eq. 5a
    Y = y_cam + ty  # Eq. 5b
    Z = -x_cam * math.sin(p) + z_cam * math.cos(p) + tz  # Eq. 5c
    rig = StereoRig(fx=fx, fy=fy, u0=u0, v0=v0, baseline=b, tx=tx, ty=ty, tz=tz, pitch=p, yaw=0.0, roll=0.0)
    np.testing.assert_allclose(rig.pixel_to_camera(u, v, d), (x_cam, y_cam, z_cam), rtol=1e-15)
    np.testing.assert_allclose(rig.pixel_to_vehicle(u, v, d), (X, Y, Z), rtol=1e-14)
    t = {k: torch.tensor(val, dtype=torch.float64) for k, val in rig.to_dict().items()}
    cam = geometry.pixel_to_camera(
        *(torch.tensor(x, dtype=torch.float64) for x in (u, v, d)), t["fx"], t["fy"], t["u0"], t["v0"], t["baseline"]
    )
    np.testing.assert_allclose([c.item() for c in cam], (x_cam, y_cam, z_cam), rtol=1e-15)


def test_positive_pitch_looks_down():
    rig = StereoRig(fx=100, fy=100, u0=50, v0=50, baseline=0.3, tx=0, ty=0, tz=1.5, pitch=0.1, yaw=0, roll=0)
    axis = rig.rotation() @ np.array([1.0, 0.0, 0.0])
    assert axis[2] < 0 and axis[0] > 0


def test_cityscapes_ground_point_20m():
    rig = cityscapes.from_dict(CITYSCAPES)
    assert cityscapes.to_dict(rig) == CITYSCAPES
    u, v, d = rig.vehicle_to_pixel(20.0, 0.0, 0.0)
    # Independent check: the point in the camera frame by hand, then the pinhole formulas.
    p = np.array([20.0 - 1.7, -0.1, -1.22])
    cy, sy, cp, sp = math.cos(-0.0195), math.sin(-0.0195), math.cos(0.038), math.sin(0.038)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    x, y, z = (Rz @ Ry).T @ p
    assert u == pytest.approx(1096.98 - 2262.52 * y / x, rel=1e-12)
    assert v == pytest.approx(513.137 - 2265.3017905988554 * z / x, rel=1e-12)
    assert d == pytest.approx(2262.52 * 0.209313 / x, rel=1e-12)
    assert v > 513.137  # the ground ahead is below the principal point
    np.testing.assert_allclose(rig.pixel_to_vehicle(u, v, d), (20.0, 0.0, 0.0), atol=1e-9)


def test_cityscapes_file_round_trip(tmp_path):
    import json

    src = tmp_path / "aachen_000000_000019_camera.json"
    src.write_text(json.dumps(CITYSCAPES, indent=4))
    rig = cityscapes.read(src)
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (2262.52, 2265.3017905988554, 1096.98, 513.137)
    assert (rig.baseline, rig.tx, rig.ty, rig.tz) == (0.209313, 1.7, 0.1, 1.22)
    assert (rig.pitch, rig.roll, rig.yaw) == (0.038, 0.0, -0.0195)
    out = tmp_path / "out.json"
    cityscapes.write(rig, out)
    assert json.loads(out.read_text()) == CITYSCAPES
    assert cityscapes.read(out) == rig


def test_scaled_matches_projection_at_both_resolutions():
    """2048x1024 -> 256x128: the scaled rig predicts where the same 3D point lands in the small image."""
    rig = cityscapes.from_dict(CITYSCAPES)
    small = rig.resized((2048, 1024), (256, 128))
    s = 256 / 2048
    assert small.fx == pytest.approx(2262.52 * s)
    assert small.u0 == pytest.approx((1096.98 + 0.5) * s - 0.5)
    for X, Y, Z in [(20.0, 0.0, 0.0), (35.0, -4.0, 2.5), (8.0, 1.0, 0.3)]:
        u, v, d = rig.vehicle_to_pixel(X, Y, Z)
        us, vs, ds = small.vehicle_to_pixel(X, Y, Z)
        # Pixel centres at integers: the continuous image coordinate u + 0.5 scales by s.
        assert us == pytest.approx((u + 0.5) * s - 0.5, abs=1e-9)
        assert vs == pytest.approx((v + 0.5) * s - 0.5, abs=1e-9)
        assert ds == pytest.approx(d * s, rel=1e-12)


def test_cropped_shifts_principal_point():
    rig = cityscapes.from_dict(CITYSCAPES)
    crop = rig.cropped(100, 40)
    u, v, d = rig.vehicle_to_pixel(20.0, 1.0, 0.0)
    uc, vc, dc = crop.vehicle_to_pixel(20.0, 1.0, 0.0)
    assert (uc, vc, dc) == pytest.approx((u - 100, v - 40, d))


def test_fov_and_nan_fields():
    rig = StereoRig(fx=718.856, fy=718.856, u0=607.1928, v0=185.2157, baseline=0.5323)
    assert math.degrees(rig.hfov(1241)) == pytest.approx(2 * math.degrees(math.atan(1241 / (2 * 718.856))))
    assert math.isnan(rig.pitch) and rig.known()["fx"] and not rig.known()["tz"]
    X, Y, Z = rig.pixel_to_vehicle(600.0, 200.0, 20.0)  # unknown pose propagates as NaN
    assert all(math.isnan(float(a)) for a in (X, Y, Z))
    np.testing.assert_allclose(rig.pixel_to_camera(600.0, 200.0, 20.0)[0], 718.856 * 0.5323 / 20.0)
    fx = geometry.hfov_to_fx(geometry.fx_to_hfov(torch.tensor(718.856), 1241), 1241)
    assert fx.item() == pytest.approx(718.856, rel=1e-6)
    assert set(rig.to_dict()) == set(RIG_FIELDS)


def test_nonpositive_disparity():
    rig = StereoRig(fx=100, fy=100, u0=50, v0=50, baseline=0.3, tx=0, ty=0, tz=1.5, pitch=0, yaw=0, roll=0)
    assert all(np.isnan(rig.pixel_to_vehicle(10.0, 10.0, 0.0)))
    t = rig_kwargs(rig)
    args = [torch.tensor(x, dtype=torch.float64) for x in (10.0, 10.0, 0.0)]
    with pytest.raises(ValueError, match="disparity must be > 0"):
        geometry.pixel_to_camera(*args, t["fx"], t["fy"], t["u0"], t["v0"], t["baseline"])
    x, _, _ = geometry.pixel_to_camera(*args, t["fx"], t["fy"], t["u0"], t["v0"], t["baseline"], min_disparity=1e-3)
    assert torch.isfinite(x)


def test_gradcheck_back_projection():
    g = torch.Generator().manual_seed(0)
    shape = (4,)

    def rand(lo, hi):
        return (lo + (hi - lo) * torch.rand(shape, generator=g, dtype=torch.float64)).requires_grad_()

    inputs = (
        rand(0, 200),
        rand(0, 100),
        rand(2, 50),
        rand(80, 300),
        rand(80, 300),
        rand(80, 120),
        rand(40, 60),
        rand(0.1, 0.8),
        rand(0, 2),
        rand(-0.5, 0.5),
        rand(1, 2),
        rand(-0.2, 0.2),
        rand(-0.1, 0.1),
        rand(-0.05, 0.05),
    )
    assert torch.autograd.gradcheck(lambda *a: geometry.pixel_to_vehicle(*a), inputs)


def test_batch_shapes_and_float32():
    B, N = 3, 5
    u = torch.rand(B, N) * 200
    v = torch.rand(B, N) * 100
    d = torch.rand(B, N) * 20 + 1
    params = dict(
        fx=torch.full((B, 1), 150.0),
        fy=torch.full((B, 1), 150.0),
        u0=torch.full((B, 1), 100.0),
        v0=torch.full((B, 1), 50.0),
        baseline=torch.full((B, 1), 0.5),
        tx=torch.zeros(B, 1),
        ty=torch.zeros(B, 1),
        tz=torch.full((B, 1), 1.5),
        pitch=torch.full((B, 1), 0.05),
        yaw=torch.zeros(B, 1),
        roll=torch.full((B, 1), 0.01),
    )
    X, Y, Z = geometry.pixel_to_vehicle(u, v, d, **params)
    assert X.shape == (B, N) and X.dtype == torch.float32
    u2, v2, d2 = geometry.vehicle_to_pixel(X, Y, Z, **params)
    torch.testing.assert_close(u2, u, atol=2e-3, rtol=1e-4)
    torch.testing.assert_close(d2, d, atol=1e-4, rtol=1e-4)


def test_disparity_to_points_masks_invalid():
    rig = StereoRig(fx=100, fy=100, u0=31.5, v0=15.5, baseline=0.4, tx=1.0, ty=0.0, tz=1.5, pitch=0.02, yaw=0, roll=0)
    disp = torch.full((2, 16, 32), 8.0, dtype=torch.float64)
    disp[0, 0, 0] = 0.0
    disp[1, 3, 4] = float("nan")
    t = rig_kwargs(rig)
    pts, valid = geometry.disparity_to_points(disp, **t)
    assert pts.shape == (2, 16, 32, 3)
    assert not valid[0, 0, 0] and not valid[1, 3, 4] and valid.sum() == 2 * 16 * 32 - 2
    assert torch.isnan(pts[0, 0, 0]).all() and torch.isfinite(pts[valid]).all()
    np.testing.assert_allclose(pts[0, 5, 7].numpy(), rig.pixel_to_vehicle(7.0, 5.0, 8.0), atol=1e-12)
    cam, _ = geometry.disparity_to_points(disp, t["fx"], t["fy"], t["u0"], t["v0"], t["baseline"])
    np.testing.assert_allclose(cam[1, 2, 3].numpy(), rig.pixel_to_camera(3.0, 2.0, 8.0), atol=1e-12)
