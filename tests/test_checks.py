"""Sanity checks: each bad pair gets its one-line warning, a good pair none, and --strict turns warnings into exit 3."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.core.images import read_rgb
from stereocalib.inference.calibrator import Calibrator
from stereocalib.inference.checks import pair_warnings

KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "kitti_odometry_00"


@pytest.fixture(scope="module")
def pair():
    files = example_files()
    return read_rgb(files["left"]), read_rgb(files["right"])


def test_a_good_pair_has_no_warning(pair):
    warnings, facts = pair_warnings(*pair)
    assert warnings == [] and facts["matches"] > 100 and facts["median_vertical_offset_px"] < 0.5
    assert Calibrator.load().predict(*pair, refine=True).warnings == ()


def test_identical_images(pair):
    warnings, _ = pair_warnings(pair[0], pair[0].copy())
    assert len(warnings) == 1 and "the same" in warnings[0]


def test_swapped_pair_is_flagged_and_its_ground_fit_rejected(pair):
    result = Calibrator.load().predict(pair[1], pair[0], refine=True)
    assert any("swapped" in w for w in result.warnings)
    assert not result.diagnostics["refine"]["used"] and "swapped" in result.diagnostics["refine"]["reason"]
    assert result.rig.pitch == Calibrator.load().predict(pair[1], pair[0]).rig.pitch  # the network's, unrefined


def test_a_swapped_sequence_is_not_refined(pair):
    fused, _ = Calibrator.load().predict_sequence([(pair[1], pair[0])] * 2, progress=False, refine=True)
    assert (
        not fused.diagnostics["refine"]["used"] and "swapped on 2 of 2 frames" in fused.diagnostics["refine"]["reason"]
    )
    assert any("swapped" in w for w in fused.warnings)


def test_unrectified_pair_reports_the_vertical_offset(pair):
    rotated = np.asarray(Image.fromarray(pair[1]).rotate(2, resample=Image.BICUBIC))
    warnings, facts = pair_warnings(pair[0], rotated)
    assert any("not rectified" in w for w in warnings) and facts["median_vertical_offset_px"] > 1.0
    shifted = np.roll(pair[1], 4, axis=0)  # a 4-row vertical shift
    warnings, facts = pair_warnings(pair[0], shifted)
    assert any("not rectified" in w for w in warnings) and facts["median_vertical_offset_px"] == pytest.approx(
        4, abs=0.6
    )


def test_textureless_pair():
    ramp = np.repeat(np.repeat(np.linspace(0, 255, 240)[None, :, None], 120, 0), 3, 2).astype(np.uint8)  # 1 grey/px
    warnings, _ = pair_warnings(ramp, np.roll(ramp, -3, axis=1))
    assert any("too little texture" in w for w in warnings)


def test_exif_orientation_is_honoured(tmp_path):
    image = np.zeros((40, 60, 3), np.uint8)
    image[:, :10] = 255  # a white band on the left
    pil = Image.fromarray(image)
    exif = pil.getexif()
    exif[0x0112] = 6  # "rotate 90 CW to view"
    pil.save(tmp_path / "r.jpg", exif=exif, quality=95)
    upright = read_rgb(tmp_path / "r.jpg")
    assert upright.shape == (60, 40, 3) and upright[:10].mean() > 200  # the band is now on top


def test_strict_turns_warnings_into_exit_3(capsys):
    files = example_files()
    assert main(["predict", files["left"], files["right"], "--json", "--strict"]) == 0
    capsys.readouterr()
    assert main(["predict", files["right"], files["left"], "--json", "--strict"]) == 3
    captured = capsys.readouterr()
    assert "swapped" in json.dumps(json.loads(captured.out)["warnings"]) and "warning: left and right" in captured.err


@pytest.mark.skipif(not KITTI.is_dir(), reason="real KITTI frames not beside the checkout")
def test_real_kitti_pairs_with_their_calibration_have_no_warning():
    cal = Calibrator.load()
    from stereocalib.inference.known import known_from_file

    known = known_from_file(KITTI / "calib.txt")
    for frame in ("000000", "000003"):
        result = cal.predict(KITTI / "image_2" / f"{frame}.png", KITTI / "image_3" / f"{frame}.png", known=known,
                             refine=True)  # fmt: skip
        assert result.warnings == (), result.warnings


def test_rectification_health_measures_the_residual_rotation(pair):
    from stereocalib.inference.checks import rectification_health
    from stereocalib.io import cityscapes

    truth = cityscapes.read(example_files()["camera"])
    args = (truth.fx, truth.u0, truth.v0)
    clean, warnings = rectification_health([pair], *args)
    assert clean["rotation_deg"] < 0.05 and warnings == []
    shifted, warnings = rectification_health([(pair[0], np.roll(pair[1], 1, axis=0))], *args)
    assert shifted["tilt_deg"] == pytest.approx(-math.degrees(1 / truth.fx), rel=0.2) and warnings  # 1 px = 0.16 deg
    right = np.asarray(Image.fromarray(pair[1]).rotate(0.3, resample=Image.BICUBIC, center=(truth.u0, truth.v0)))
    rotated, warnings = rectification_health([(pair[0], right)], *args)
    # ORB locates keypoints to about a pixel: a 0.3 deg roll (at most 1.2 px at this width) reads as 0.2-0.3 deg.
    assert 0.15 < abs(rotated["roll_deg"]) < 0.35 and abs(rotated["tilt_deg"]) < 0.05 and "drifted" in warnings[0]


def test_a_sequence_reports_its_rectification_health(pair):
    left, right = pair
    fused, frames = Calibrator.load().predict_sequence([(left, right), (left, right)], progress=False)
    assert (
        fused.diagnostics["rectification"]["frames"] == 2 and fused.diagnostics["rectification"]["rotation_deg"] < 0.05
    )
    drifted = np.roll(right, 1, axis=0)
    fused, _ = Calibrator.load().predict_sequence([(left, drifted), (left, drifted)], progress=False)
    assert any("rectification has drifted" in w for w in fused.warnings)


def test_a_self_calibrated_sequence_measures_its_health_from_the_same_sift_matches(pair):
    """Four frames or more: the rectification health comes from the self-calibration's SIFT features (ungated
    matches), and a 1 px vertical shift of the right image (0.16 deg of tilt here) still reads as drift."""
    left, right = pair
    fused, _ = Calibrator.load().predict_sequence([(left, right)] * 4, progress=False)
    report = fused.diagnostics["rectification"]
    assert report["matcher"] == "sift" and report["frames"] == 4 and report["rotation_deg"] < 0.05
    drifted = np.roll(right, 1, axis=0)
    fused, _ = Calibrator.load().predict_sequence([(left, drifted)] * 4, progress=False)
    report = fused.diagnostics["rectification"]
    assert report["matcher"] == "sift" and any("rectification has drifted" in w for w in fused.warnings)
    assert abs(report["tilt_deg"] + 0.16) < 0.05
