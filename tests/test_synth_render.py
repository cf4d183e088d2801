"""The synthetic renderer: exact stereo geometry, labels that obey the camera model, determinism, presets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError
from stereocalib.synth.presets import PRESETS, get_preset, sample_rig
from stereocalib.synth.render import episode_of, render_samples

SIZE = (96, 48)


@pytest.fixture(scope="module")
def driving():
    # Indices spread over episodes (so both towns, turns and various rigs appear).
    return render_samples("driving", 7, [0, 5, 13, 26, 40, 51], size=SIZE)


def _bilinear_row(img: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Sample image rows at float columns x (H, W) -> (H, W, 3), linear interpolation."""
    H, W = x.shape
    x0 = np.clip(np.floor(x).astype(int), 0, W - 2)
    w = np.clip(x - x0, 0.0, 1.0)[..., None]
    rows = np.arange(H)[:, None]
    return img[rows, x0] * (1 - w) + img[rows, x0 + 1] * w


def _visible(disp: np.ndarray) -> np.ndarray:
    """Left pixels seen by the right camera: no pixel of larger disparity lands within 1 px of them, and no
    disparity edge next to them (a forward z-buffer test on the left disparity only)."""
    H, W = disp.shape
    u = np.arange(W, dtype=float)
    xr = u[None, :] - disp
    nearer = disp[:, None, :] > disp[:, :, None] + 0.5  # [row, pixel, other]
    lands = np.abs(xr[:, None, :] - xr[:, :, None]) < 1.0
    occluded = (nearer & lands).any(-1)
    pad = np.pad(disp, 1, mode="edge")
    spread = np.max(
        [np.abs(pad[1 + dy : H + 1 + dy, 1 + dx : W + 1 + dx] - disp) for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0
    )
    return (disp > 0) & ~occluded & (spread < 1.0) & (xr > 3.0)


def test_right_view_is_left_view_warped_by_the_exact_disparity(driving):
    for s in driving:
        mask = _visible(s.disparity)
        assert mask.mean() > 0.3
        left = s.left.astype(float)
        u = np.arange(SIZE[0], dtype=float)[None, :]
        err = {
            shift: np.abs(_bilinear_row(s.right.astype(float), u - s.disparity - shift) - left)[mask].mean()
            for shift in (0.0, 2.0, -2.0, 0.5, -0.5)
        }
        # Noise, exposure and white balance differ between the cameras; geometry must not add to them:
        # already half a pixel off is measurably worse.
        assert err[0.0] < 0.45 * min(err[2.0], err[-2.0]), err
        assert err[0.0] < min(err[0.5], err[-0.5]), err
        assert err[0.0] < 8.0, err


def test_reference_pixel_lies_on_the_ground(driving):
    for s in driving:
        assert s.disparity[int(s.v_ref), int(s.u_ref)] == s.d_ref > 0
        X, Y, Z = s.rig.pixel_to_vehicle(s.u_ref, s.v_ref, s.d_ref)
        assert abs(float(Z)) < 0.02
        assert float(X) > s.rig.tx  # in front of the camera


def _ground_disparity(rig: StereoRig, W: int, H: int, baseline: float) -> np.ndarray:
    """Disparity of the plane Z = 0 at every pixel from the camera model alone (NaN above the horizon)."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    ray_cam = np.stack([np.ones_like(u), -(u - rig.u0) / rig.fx, -(v - rig.v0) / rig.fy], -1)
    dz = ray_cam @ rig.rotation()[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cam = np.where(dz < 0, -rig.tz / dz, np.nan)
    return rig.fx * baseline / x_cam


def test_labels_obey_the_camera_model_on_the_road(driving):
    """Road pixels (the plane Z = 0 of the vehicle frame) carry exactly the disparity the labels predict."""
    W, H = SIZE
    for s in driving:
        expected = _ground_disparity(s.rig, W, H, s.rig.baseline)
        rows = slice(int(0.75 * H), H)
        rel = np.abs(s.disparity[rows] - expected[rows]) / expected[rows]
        assert np.nanmean(rel < 1e-4) > 0.5  # most of the bottom quarter is road, exact to float precision
        x_cam, _, _ = s.rig.pixel_to_camera(s.u_ref, s.v_ref, s.d_ref)
        assert math.isclose(s.d_ref, s.rig.fx * s.rig.baseline / float(x_cam), rel_tol=1e-6)


def test_cvgl_disparity_is_the_rectified_equivalent_of_the_fixed_left_mount():
    pr = get_preset("cvgl")
    for s in render_samples("cvgl", 3, [0, 1290, 1800], size=(64, 64)):
        assert s.rig.u0 == s.rig.v0 == 32 and s.rig.baseline == s.rig.tx < 0
        left = StereoRig(
            fx=s.rig.fx,
            fy=s.rig.fy,
            u0=32,
            v0=32,
            tx=pr.mount[0],
            ty=0.0,
            tz=pr.mount[2] + pr.mount_origin_height,
            pitch=math.radians(-pr.mount[3]),
            yaw=0.0,
            roll=0.0,
        )
        expected = _ground_disparity(left, 64, 64, abs(s.rig.baseline))
        rel = np.abs(s.disparity[48:] - expected[48:]) / expected[48:]
        assert np.nanmean(rel < 1e-4) > 0.5
        assert math.isclose(s.d_ref, expected[int(s.v_ref), int(s.u_ref)], rel_tol=1e-4)


def test_a_sample_is_the_same_bytes_alone_or_in_any_batch():
    alone = render_samples("driving", 11, [14], size=(64, 32))[0]
    for batch in ([3, 14, 30], [14, 2]):
        other = next(
            s
            for s in render_samples("driving", 11, batch, size=(64, 32))
            if s.frame == alone.frame and s.episode == alone.episode
        )
        for name in ("left", "right", "disparity"):
            assert getattr(other, name).tobytes() == getattr(alone, name).tobytes()
        assert (other.u_ref, other.v_ref, other.d_ref, other.rig) == (alone.u_ref, alone.v_ref, alone.d_ref, alone.rig)
    assert alone.left.dtype == np.uint8 and alone.left.shape == (32, 64, 3)
    assert alone.disparity.dtype == np.float32 and alone.disparity.shape == (32, 64)


def test_views_differ_between_cameras_and_towns():
    a, b = render_samples("driving", 0, [0, PRESETS["driving"].frames_per_episode], size=(64, 32))
    assert (a.town, b.town) == (1, 2)
    assert np.abs(a.left.astype(int) - a.right.astype(int)).mean() > 1.0


def test_driving_rig_ranges():
    pr = get_preset("driving")
    W, H = pr.size
    rigs = [sample_rig(pr, 5, e).rig for e in range(400)]
    val = {k: np.array([getattr(r, k) for r in rigs]) for k in rigs[0].to_dict()}
    hfov = np.degrees(2 * np.arctan(W / (2 * val["fx"])))
    assert 40 <= hfov.min() and hfov.max() <= 120 and hfov.max() - hfov.min() > 60
    ratio = val["fy"] / val["fx"]
    assert 0.98 <= ratio.min() and ratio.max() <= 1.02
    assert np.abs(val["u0"] - (W - 1) / 2).max() <= 0.03 * W and np.abs(val["v0"] - (H - 1) / 2).max() <= 0.03 * H
    for name, (lo, hi) in {"baseline": (0.1, 0.8), "tx": (0, 2.5), "ty": (-0.5, 0.5), "tz": (1.0, 2.5)}.items():
        assert lo <= val[name].min() and val[name].max() <= hi and np.ptp(val[name]) > 0.8 * (hi - lo), name
    for name, (lo, hi) in {"pitch": (-8, 15), "yaw": (-5, 5), "roll": (-3, 3)}.items():
        deg = np.degrees(val[name])
        assert lo <= deg.min() and deg.max() <= hi and np.ptp(deg) > 0.8 * (hi - lo), name


def test_cvgl_configurations():
    pr = get_preset("cvgl")
    assert pr.size == (112, 112) and pr.configs == 50 and pr.frames_per_episode * 50 <= 5000
    rigs = [sample_rig(pr, 2, e).rig for e in range(50)]
    fx = np.array([r.fx for r in rigs])
    assert 15 <= fx.min() and fx.max() <= 120.1
    assert all(r.u0 == r.v0 == 56 and r.baseline == r.tx and r.yaw == r.roll == 0 for r in rigs)
    for name, (lo, hi) in {"tx": (-168, 0), "ty": (-5, 5), "tz": (-1.6, 0.4)}.items():
        v = np.array([getattr(r, name) for r in rigs])
        assert lo <= v.min() and v.max() < hi or (name != "tx" and v.max() <= hi), name
    pitch = np.degrees([r.pitch for r in rigs])
    assert -45 <= pitch.min() and pitch.max() <= 15
    assert sample_rig(pr, 2, 57).rig == rigs[7]  # episodes cycle the 50 configurations
    assert [pr.town_of(e) for e in (0, 24, 25, 49, 50)] == [1, 1, 2, 2, 1]


def test_preset_lookup_and_episode_layout():
    with pytest.raises(StereocalibError, match="cvgl, drive, driving"):
        get_preset("carla")
    fpe = PRESETS["driving"].frames_per_episode
    assert episode_of("driving", 2 * fpe + 3) == (2, 3)
    assert episode_of("cvgl", 61) == (1, 1)


def test_varied_preset_keeps_the_rigs_and_varies_the_towns():
    """`varied` draws its style and light variations from a stream of their own: the same rigs and drives as
    `driving`, other streets; variety 0 draws nothing and returns the town style itself."""
    from stereocalib.synth.world import TOWNS, build_episode, varied_style

    g = np.random.default_rng(0)
    state = g.bit_generator.state
    assert varied_style(TOWNS[1], g, 0.0) is TOWNS[1] and g.bit_generator.state == state
    for episode in range(6):
        a, b = build_episode("driving", 4, episode), build_episode("varied", 4, episode)
        assert a.style == TOWNS[a.town] and b.style != a.style and b.town == a.town
        st = b.style
        assert 1 <= st.floors[0] <= st.floors[1] and st.lanes in (2, 4) and min(st.lane_w + st.block) > 0
        assert all(0 <= c <= 1 for rgb in (*st.facades, st.ground) for c in rgb) and b.env.haze_m > 0
    open_land = [build_episode("varied", 4, e).style.open_lots for e in range(20)]
    assert TOWNS[1].open_lots == TOWNS[2].open_lots == 0 and 0 < sum(o > 0 for o in open_land) < 20
    assert max(open_land) < 1
    assert get_preset("varied").frames_per_episode == get_preset("driving").frames_per_episode
    for episode in (0, 1, 3):
        assert (
            sample_rig(get_preset("varied"), 4, episode, SIZE).rig
            == sample_rig(get_preset("driving"), 4, episode, SIZE).rig
        )
    left_d = render_samples("driving", 4, [13], size=SIZE)[0]
    left_v = render_samples("varied", 4, [13], size=SIZE)[0]
    assert left_d.rig == left_v.rig and not np.array_equal(left_d.left, left_v.left)


def test_plain_preset_has_the_driving_rigs_without_clutter():
    from stereocalib.synth.world import build_episode

    for episode in range(4):
        a, b = build_episode("driving", 4, episode), build_episode("plain", 4, episode)
        assert b.env.haze_m >= 1e6 and b.env.clouds == 0 and b.style.parking_prob == 0
        assert b.style.facade_styles == (1,) and b.town == a.town
        assert (
            sample_rig(get_preset("plain"), 4, episode, SIZE).rig
            == sample_rig(get_preset("driving"), 4, episode, SIZE).rig
        )
    # No trees (the only spheres) and fewer boxes (no parked cars) in the plain streets.
    plain, driving = build_episode("plain", 4, 0).static, build_episode("driving", 4, 0).static
    assert len(plain.spheres) == 0 < len(driving.spheres) and len(plain.boxes) < len(driving.boxes)


def test_prototype_preset_draws_a_level_rig_for_every_pair():
    from stereocalib.synth.world import build_episode

    preset = get_preset("prototype")
    rigs = [sample_rig(preset, 4, episode, SIZE).rig for episode in range(6)]
    assert all(r.yaw == 0.0 and r.roll == 0.0 and r.ty == 0.0 for r in rigs)
    assert len({r.fx for r in rigs}) == 6 and len({r.pitch for r in rigs}) == 6  # one rig per pair
    assert preset.frames_per_episode == 1 and build_episode("prototype", 4, 0).env.haze_m >= 1e6
