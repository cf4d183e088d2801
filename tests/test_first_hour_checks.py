"""Issue 29, items 8-11a: scenes that are no forward road view, false "not rectified", a grey image beside a colour one.

Pairs are synthesised with exact disparity: a left view, and its right view forward-warped by the plane-induced
disparity d = fx b / x_cam (:func:`stereocalib.synth.warp.synthesize_right`), so a rectified pair is rectified
exactly; the real indoor pairs are the bundled Middlebury Motorcycle (scikit-image) and artroom2 beside the checkout.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereocalib import viz
from stereocalib.assets import example_files
from stereocalib.core.camera import StereoRig
from stereocalib.core.images import read_rgb
from stereocalib.inference.calibrator import Calibrator
from stereocalib.inference.checks import SCENE_SIGMA_FACTOR, pair_warnings
from stereocalib.refine import refine
from stereocalib.synth.warp import synthesize_right

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
#: skimage.data.stereo_motorcycle docstring: Middlebury 2014 Motorcycle, baseline 193.001 mm.
MOTORCYCLE_BASELINE = 0.193001


@pytest.fixture(scope="module")
def cal() -> Calibrator:
    return Calibrator.load()


def tabletop_pair(pitch_deg: float = 74.0, height: float = 0.8, W: int = 640, H: int = 400, seed: int = 0):
    """A rectified pair (fx = 500 px, baseline 12 cm) pitched ``pitch_deg`` down at ``height`` m over a textured
    table top (the plane Z = 0, texture in table coordinates); its rig."""
    rig = StereoRig(fx=500.0, fy=500.0, u0=(W - 1) / 2, v0=(H - 1) / 2, baseline=0.12, tx=0.0, ty=0.0, tz=height,
                    pitch=math.radians(pitch_deg), yaw=0.0, roll=0.0)  # fmt: skip
    margin = int(math.ceil(rig.fx * rig.baseline / (0.5 * height)))  # left columns the right view sees beyond W
    v, u = np.mgrid[0:H, 0 : W + margin].astype(np.float64)
    d = rig.ground_disparity(u, v)
    X, Y, _ = rig.pixel_to_vehicle(u, v, d)
    g = np.random.default_rng(seed)
    texture = np.zeros(u.shape + (3,))
    for cell, weight in ((0.004, 0.3), (0.015, 0.35), (0.06, 0.35)):  # texel (m), weight: three octaves of noise
        table = g.random((512, 512, 3)).astype(np.float32)
        mx, my = (X / cell % 512).astype(np.float32), (Y / cell % 512).astype(np.float32)
        texture += weight * cv2.remap(table, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    wide = np.clip(255 * (0.1 + 0.8 * texture), 0, 255)
    right, _ = synthesize_right(wide, d)
    noisy = [np.clip(x[:, :W] + g.normal(0, 1.0, (H, W, 3)), 0, 255).astype(np.uint8) for x in (wide, right)]
    return noisy[0], noisy[1], rig


def tiled_wall(period: int, objects: int, W: int = 1241, H: int = 376, seed: int = 0):
    """A rectified grey pair of an indoor wall with little texture: a grid of identical dots (tiles, a pegboard)
    and a few plain boxes, at a disparity of 24 px; repeated dots give ORB near-equal candidates."""
    g = np.random.default_rng(seed)
    wall = np.full((H, W), 150, np.float32)
    for y in range(period // 2, H, period):
        for x in range(period // 2, W + 64, period):
            cv2.circle(wall, (x, y), period // 6, 90, -1, cv2.LINE_AA)
    for _ in range(objects):
        x, y = int(g.integers(0, W)), int(g.integers(0, H))
        size = (int(g.integers(5, 30)), int(g.integers(5, 30)))
        cv2.rectangle(wall, (x, y), (x + size[0], y + size[1]), float(g.integers(40, 220)), -1)
    wall = cv2.GaussianBlur(wall, (0, 0), 1.0)
    right, _ = synthesize_right(wall, np.full((H, W), 24.0))
    views = [np.clip(x + g.normal(0, 1.0, x.shape), 0, 255).astype(np.uint8) for x in (wall, right)]
    return [np.repeat(x[..., None], 3, axis=2) for x in views]


def _named(warnings, phrase: str) -> list[str]:
    return [w for w in warnings if phrase in w]


# --- 8: a camera looking down -------------------------------------------------------------------------------------
def test_a_camera_looking_down_at_a_table_is_said_and_measured_from_the_table(cal):
    left, right, truth = tabletop_pair()
    known = {"fx": truth.fx, "fy": truth.fy, "u0": truth.u0, "v0": truth.v0, "baseline": truth.baseline}
    result = cal.predict(left, right, refine=True, known=known)
    assert _named(result.warnings, "not a forward road view"), result.warnings
    assert result.diagnostics["checks"]["scene"] == "looking down"
    # The table is fitted at any orientation: pitch, roll and height are the table's, not a car's.
    assert math.degrees(result.rig.pitch) == pytest.approx(74.0, abs=0.5)
    assert math.degrees(result.rig.roll) == pytest.approx(0.0, abs=0.5)
    assert result.rig.tz == pytest.approx(0.8, abs=0.02)
    assert result.diagnostics["refine"]["used"] and result.diagnostics["source"]["pitch"].startswith("ground plane")
    # Its horizon lies far above the image: none drawn.
    assert viz.horizon_line(result.rig, left.shape[1], left.shape[0]) is None


def test_the_network_alone_on_a_table_warns_and_draws_no_horizon(cal):
    left, right, _ = tabletop_pair()
    result = cal.predict(left, right)
    assert _named(result.warnings, "a camera looking down"), result.warnings
    assert not viz.horizon_meaningful(result)  # the network's road-view pitch says nothing about a table
    image = viz.overlay(left, right, result)
    red = (image[..., 0] > 200) & (image[..., 1] < 110) & (image[..., 2] < 110)
    was_red = (left[..., 0] > 200) & (left[..., 1] < 110) & (left[..., 2] < 110)
    assert not (red & ~was_red).any()
    # With refine, the network's prior goes, the table's pose comes (at the network's baseline, so its height
    # is scaled by it): a steep pitch, not a car's few degrees.
    refined = cal.predict(left, right, refine=True)
    assert math.degrees(refined.rig.pitch) > 45 and _named(refined.warnings, "looks down at a plane")


def test_refine_alone_fits_the_table_whatever_the_prior_pitch():
    left, right, truth = tabletop_pair(pitch_deg=60.0, height=0.6, seed=1)
    prior = truth.replace(pitch=math.radians(2.0), tz=1.6)  # a car's pose, the intrinsics and baseline right
    result = refine(left, right, prior, {"pitch": 0.05, "roll": 0.03, "tz": 0.3})
    assert math.degrees(result.rig.pitch) == pytest.approx(60.0, abs=0.5) and result.rig.tz == pytest.approx(0.6, 0.03)
    assert _named(result.warnings, "not a forward road view") and result.diagnostics["scene"]["scene"] == "looking down"


def test_a_road_pair_is_a_road_view(cal):
    files = example_files()
    result = cal.predict(read_rgb(files["left"]), read_rgb(files["right"]), refine=True)
    assert result.warnings == () and result.diagnostics["checks"]["scene"] == "road"
    assert "uncertainty_widened" not in result.diagnostics
    assert result.diagnostics["refine"]["used"]


# --- 9: false "not rectified" -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("period", "objects"), [(24, 0), (24, 5), (32, 5), (48, 5)])
def test_a_rectified_low_texture_repeated_pattern_is_not_called_unrectified(period, objects):
    left, right = tiled_wall(period, objects)
    warnings, facts = pair_warnings(left, right)
    assert not _named(warnings, "not rectified"), (warnings, facts)
    assert facts.get("median_vertical_offset_px", 0.0) < 0.5


def test_a_shifted_low_texture_pair_is_still_unrectified_and_the_text_points_to_the_command_line():
    left, right = tiled_wall(32, 20)
    warnings, facts = pair_warnings(left, np.roll(right, 4, axis=0))
    found = _named(warnings, "not rectified")
    assert found and facts["median_vertical_offset_px"] == pytest.approx(4, abs=0.6)
    assert "stereocalib predict --raw LEFT RIGHT" in found[0] and "not available yet" in found[0]
    assert "stereoRectify" in found[0] and "refine(" not in found[0]


# --- 10: out of domain, said aloud --------------------------------------------------------------------------------
def test_an_indoor_pair_is_no_road_view_and_its_baseline_sigma_is_widened(cal):
    stereo_motorcycle = pytest.importorskip("skimage.data").stereo_motorcycle
    left, right, _ = stereo_motorcycle()
    result = cal.predict(left, right)
    found = _named(result.warnings, "not a forward road view")
    assert len(found) == 1 and "trained on streets" in found[0] and f"widened by {SCENE_SIGMA_FACTOR:g}x" in found[0]
    assert result.diagnostics["uncertainty_widened"] == {"baseline": SCENE_SIGMA_FACTOR, "tz": SCENE_SIGMA_FACTOR}
    parts = result.diagnostics["uncertainty_parts"]
    for name in ("baseline", "tz"):
        total = math.sqrt(sum(parts[p][name] ** 2 for p in ("validation", "domain", "mirror")))
        assert result.sigma[name] == pytest.approx(total)
    # The measurement behind the factor: the network's baseline (about 3.8x the truth) is now within 1 sigma.
    assert abs(result.rig.baseline - MOTORCYCLE_BASELINE) < result.sigma["baseline"]
    # A known baseline stays exact; the height is still widened.
    known = cal.predict(left, right, known={"baseline": MOTORCYCLE_BASELINE})
    assert known.sigma["baseline"] == 0.0 and known.diagnostics["uncertainty_widened"] == {"tz": SCENE_SIGMA_FACTOR}


@pytest.mark.skipif(not (REAL / "middlebury2021_artroom2").is_dir(), reason="artroom2 not beside the checkout")
def test_artroom2_is_no_road_view(cal):
    folder = REAL / "middlebury2021_artroom2"
    result = cal.predict(folder / "im0.png", folder / "im1.png")
    assert _named(result.warnings, "not a forward road view") and result.diagnostics["checks"]["scene"] == "no road"
    assert abs(result.rig.baseline - 0.5295) < result.sigma["baseline"]  # calib.txt: baseline 529.50 mm


# --- 11a: a grey image beside a colour one ------------------------------------------------------------------------
def test_a_grey_image_beside_a_colour_one_is_warned():
    files = example_files()
    left, right = read_rgb(files["left"]), read_rgb(files["right"])
    grey = np.repeat(cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)
    warnings, facts = pair_warnings(left, grey)
    found = _named(warnings, "same way")
    assert len(found) == 1 and "right image is grey" in found[0] and facts["colour_spread_right"] == 0.0
    assert _named(pair_warnings(grey, left)[0], "left image is grey")
    grey_left = np.repeat(cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)
    assert not _named(pair_warnings(grey_left, grey)[0], "same way")
    assert not _named(pair_warnings(left, right)[0], "same way")


def test_a_ground_plane_sigma_holds_what_real_roads_add_and_a_drive_keeps_the_shared_part():
    """Issue 29 (11): roll +0.80 / +0.92 deg off KITTI's road planes with a sigma of 0.19 deg. The reported sigma
    of a ground-plane pose now holds the measured frame-to-frame spread of real roads (which a sequence averages)
    and a part every frame shares (camber, grade), which no number of frames removes."""
    import math

    from stereocalib.refine.ground import ROAD_SIGMA, SHARED_SIGMA, road_sigma

    fit = {"pitch": math.radians(0.05), "roll": math.radians(0.05), "tz": 0.005, "baseline": 0.01}
    one = road_sigma(fit)
    assert one["baseline"] == fit["baseline"]
    # The two offsets (measured with the whole-region fit) are within 2 sigma of a single pair's roll.
    for offset in (0.80, 0.92):
        assert offset < 2 * math.degrees(one["roll"])
    many = road_sigma(fit, frames=10_000)
    for name in ("pitch", "roll", "tz"):
        assert many[name] == pytest.approx(math.hypot(fit[name], SHARED_SIGMA[name]), rel=1e-3)
        assert one[name] == pytest.approx(math.sqrt(fit[name] ** 2 + ROAD_SIGMA[name] ** 2 + SHARED_SIGMA[name] ** 2))
    assert road_sigma({"tz": 0.0})["tz"] == 0.0  # a known value stays exact
