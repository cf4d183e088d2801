"""Sequence self-calibration (stereocalib.refine.selfcal): exact matches of a known drive first, then rendered
frames through Calibrator.predict_sequence."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stereocalib.refine.selfcal import StereoFeatures, self_calibrate

TRUTH = {"fx": 700.0, "fy": 700.0, "u0": 610.0, "v0": 185.0}
W, H, BASELINE = 1240, 376, 0.54
PRIOR = {"fx": 455.0, "fy": 455.0, "u0": 622.0, "v0": 191.0}  # the network's kind of error: fx 35 % low
PRIOR_SIGMA = {"fx": 250.0, "fy": 250.0, "u0": 30.0, "v0": 20.0}


def drive_views(turn_deg: float, frames: int = 12, seed: int = 0, points: int = 1500):
    """A drive through random 3D points: (the generator, one random descriptor a point, the points in each frame's
    optical frame). The rig turns by ``turn_deg`` in total over the middle third of the frames, 1.5 m per frame."""
    g = np.random.default_rng(seed)
    world = np.column_stack([g.uniform(-30, 30, points), g.uniform(-8, 1.6, points), g.uniform(-20, 80, points)])
    descriptors = g.normal(size=(points, 128)).astype(np.float32)
    turning = range(frames // 3, 2 * frames // 3)
    heading, centre, views = 0.0, np.zeros(3), []
    for k in range(frames):
        if k:
            heading += math.radians(turn_deg) / len(turning) if k in turning else 0.0
            centre = centre + 1.5 * np.array([math.sin(heading), 0.0, math.cos(heading)])
        c, s = math.cos(heading), math.sin(heading)
        views.append((world - centre) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))
    return g, descriptors, views


def drive(turn_deg: float, frames: int = 12, noise: float = 0.3, seed: int = 0, points: int = 1500, doffs=0.0):
    """Stereo features of a drive (:func:`drive_views`), projected exactly (plus Gaussian noise [px]) by the
    TRUTH camera. Each 3D point carries one random descriptor, so matching works as on images. ``doffs`` [px]
    shifts every right keypoint (a rectification with a residual toe-in)."""
    g, descriptors, views = drive_views(turn_deg, frames, seed, points)
    out = []
    for X in views:
        Z = np.maximum(X[:, 2], 1e-6)
        u = TRUTH["fx"] * X[:, 0] / Z + TRUTH["u0"]
        v = TRUTH["fy"] * X[:, 1] / Z + TRUTH["v0"]
        ur = u - TRUTH["fx"] * BASELINE / Z + doffs
        seen = np.flatnonzero((X[:, 2] > 1.5) & (u > 0) & (u < W) & (v > 0) & (v < H) & (ur > 0))
        left = np.column_stack([u[seen], v[seen]]) + g.normal(0, noise, (len(seen), 2))
        right = np.column_stack([ur[seen], v[seen]]) + g.normal(0, noise, (len(seen), 2))
        out.append(StereoFeatures(left, right, descriptors[seen]))
    return out


@pytest.fixture(scope="module")
def turning():
    return self_calibrate(drive(45.0), PRIOR, PRIOR_SIGMA, W)


def test_a_turning_drive_gives_the_intrinsics(turning):
    r = turning
    assert abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.003  # from a prior 35 % off
    assert abs(r.values["u0"] - TRUTH["u0"]) < 1.0 and abs(r.values["v0"] - TRUTH["v0"]) < 1.5
    assert all(r.constrained.values()) and r.warnings == []
    statistical = r.diagnostics["statistical_sigma"]["fx"]  # what an exact drive's errors follow
    assert abs(r.values["fx"] - TRUTH["fx"]) < 4 * statistical < 0.01 * TRUTH["fx"]
    assert r.sigma["fx"] > statistical  # the reported sigma adds what real drives showed
    assert r.data_sigma["fx"] < 0.01 * TRUTH["fx"]
    assert r.diagnostics["rotation_deg"]["max"] > 5.0


def test_a_disparity_offset_is_measured_and_does_not_bias_the_principal_point():
    """A real rig's residual toe-in adds a constant to every disparity (Karlsruhe: 1.6 px). Held at 0 it biased u0
    by +22 px on both real turns of issue 30; measured, it comes back and u0 stays right."""
    r = self_calibrate(drive(45.0, doffs=1.5), PRIOR, PRIOR_SIGMA, W)
    offset = r.diagnostics["disparity_offset_px"]
    assert abs(offset["value"] - 1.5) < max(3 * offset["sigma"], 0.05), offset
    assert abs(r.values["u0"] - TRUTH["u0"]) < 1.5 and abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.005
    held = self_calibrate(drive(45.0, doffs=1.5), PRIOR, PRIOR_SIGMA, W, doffs_sigma=0.0)
    assert abs(held.values["u0"] - TRUTH["u0"]) > 3 * abs(r.values["u0"] - TRUTH["u0"])  # the old model's bias


def test_a_frozen_frame_is_named_and_left_out():
    """Bad input of issue 30: a sequence with a frame repeated (a frozen camera) says so and still calibrates."""
    frames = drive(45.0)
    frames = frames[:6] + [frames[5], frames[5]] + frames[6:]
    r = self_calibrate(frames, PRIOR, PRIOR_SIGMA, W)
    assert any("repeat the frame before them" in w and "frames 6, 7" in w for w in r.warnings), r.warnings
    assert r.constrained["fx"] and abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.005


def test_frames_out_of_order_still_calibrate():
    """Bad input of issue 30: frames are paired by the points they share, not by their names, so a shuffled drive
    whose frames still overlap gives the same intrinsics (one that breaks apart is warned, see the two-drives test)."""
    frames = drive(45.0, frames=12)
    shuffled = [frames[k] for k in (0, 6, 1, 11, 7, 2, 10, 5, 8, 3, 9, 4)]
    r = self_calibrate(shuffled, PRIOR, PRIOR_SIGMA, W)
    assert r.constrained["fx"] and abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.005
    assert abs(r.values["u0"] - TRUTH["u0"]) < 2.0


@pytest.mark.parametrize("turn_deg", [0.0, 6.0])  # 6 deg over 4 frames: 1.5 deg a pair, adjusted, then refused
def test_a_straight_drive_warns_and_keeps_the_prior(turn_deg):
    r = self_calibrate(drive(turn_deg), PRIOR, PRIOR_SIGMA, W)
    assert r.values == PRIOR and r.sigma == PRIOR_SIGMA
    assert not any(r.constrained.values())
    assert len(r.warnings) == 1 and "nearly straight" in r.warnings[0]
    assert ("noise_px" in r.diagnostics) == (turn_deg > 0)  # the straight one is not even adjusted


def test_known_values_are_held_and_square_pixels_tie_fy_to_fx():
    r = self_calibrate(drive(45.0), PRIOR, PRIOR_SIGMA, W, known={"fx": 700.0}, square_pixels=True)
    assert r.values["fx"] == 700.0 and r.sigma["fx"] == 0.0 and r.values["fy"] == 700.0
    assert abs(r.values["u0"] - TRUTH["u0"]) < 1.0 and abs(r.values["v0"] - TRUTH["v0"]) < 1.5


def test_too_few_usable_frames_and_textureless_frames_fall_back_with_a_warning():
    r = self_calibrate(drive(45.0)[:2], PRIOR, PRIOR_SIGMA, W)
    assert r.values == PRIOR and "self-calibration skipped" in r.warnings[0]
    empty = StereoFeatures(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    r = self_calibrate([empty] * 6, PRIOR, PRIOR_SIGMA, W)
    assert r.values == PRIOR and "self-calibration skipped" in r.warnings[0]


def test_a_sequence_of_two_drives_is_reported_and_the_longer_used():
    first, second = drive(45.0, seed=1), drive(45.0, frames=6, seed=2)
    r = self_calibrate(first + second, PRIOR, PRIOR_SIGMA, W)
    assert "breaks into 2 parts" in r.warnings[0]
    assert abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.005


def test_a_rendered_turning_drive_through_the_calibrator():
    """Frames of the engine's `drive` preset (every episode turns): the self-calibrated fx beats the network's."""
    from stereocalib.inference.calibrator import Calibrator
    from stereocalib.synth.presets import get_preset
    from stereocalib.synth.render import render_sample

    fpe = get_preset("drive").frames_per_episode
    samples = [render_sample("drive", 3, k, size=(480, 240)) for k in range(5, fpe - 7)]  # the turn: frames 9-13
    truth = samples[0].rig
    calibrator = Calibrator.load()
    pairs = [(str(k), s.left, s.right) for k, s in enumerate(samples)]
    network, _ = calibrator.predict_sequence(pairs, progress=False, self_calibrate=False)
    result, _ = calibrator.predict_sequence(pairs, progress=False)
    report = result.diagnostics["self_calibration"]
    assert report["constrained"]["fx"], result.warnings
    assert result.diagnostics["source"]["fx"] == "drive (self-calibration)"
    error = abs(result.rig.fx / truth.fx - 1)
    assert error < 0.03 and error < abs(network.rig.fx / truth.fx - 1)
    assert abs(result.rig.u0 - truth.u0) < 10 and abs(result.rig.v0 - truth.v0) < 10
    json.dumps(result.to_json(), allow_nan=False)


def test_predict_on_a_rendered_sequence_folder_with_refine(tmp_path):
    """The command line in sequence mode with --refine and a known baseline: exit 0, a readable summary, JSON."""
    import subprocess
    import sys

    from PIL import Image

    from stereocalib.synth.render import render_sample

    for side in ("L", "R"):
        (tmp_path / side).mkdir()
    for k in range(9, 13):  # across the turn of drive 3
        s = render_sample("drive", 3, k, size=(256, 128))
        Image.fromarray(s.left).save(tmp_path / "L" / f"{k:06d}.png")
        Image.fromarray(s.right).save(tmp_path / "R" / f"{k:06d}.png")
    out = tmp_path / "calib.json"
    cmd = [sys.executable, "-m", "stereocalib", "predict", "--left-dir", tmp_path / "L", "--right-dir", tmp_path / "R"]
    r = subprocess.run([*map(str, cmd), "--refine", "--known", f"baseline={s.rig.baseline}", "--out", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode in (0, 3), r.stderr
    assert "Traceback" not in r.stderr and "stereocalib predict:" in r.stderr
    result = json.loads(out.read_text())
    assert result["diagnostics"]["refine"]["frames"] >= 1
    assert "self_calibration" in result["diagnostics"]


def test_wrong_matches_are_dropped_and_do_not_move_the_intrinsics():
    """10 % of each frame's keypoints moved to random places (wrong matches, in both views): the matcher's gates,
    the robust losses and the outlier cut keep fx within 0.5 % and the principal point within 2 px, and what is
    left fits at the keypoints' noise (0.3 px)."""
    frames = drive(45.0)
    g = np.random.default_rng(3)
    for f in frames:
        bad = g.random(len(f.left)) < 0.1
        f.left[bad] += g.uniform(-40, 40, (bad.sum(), 2))
        f.right[bad] = f.left[bad] - g.uniform(0, 60, (bad.sum(), 1)) * [1, 0]
    r = self_calibrate(frames, PRIOR, PRIOR_SIGMA, W)
    assert abs(r.values["fx"] / TRUTH["fx"] - 1) < 0.005, r.values
    assert abs(r.values["u0"] - TRUTH["u0"]) < 2.0 and abs(r.values["v0"] - TRUTH["v0"]) < 2.0, r.values
    assert r.diagnostics["outliers"] > 0 and r.diagnostics["rms_px"] < 0.4, r.diagnostics
