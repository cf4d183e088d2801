"""`stereocalib predict --raw` (issue 31): a drifted rig's pose re-estimated from real frames with its lenses known,
end to end with `rectify`; and its bad input. The real-data test skips without ../shared/data/real."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereocalib.core.lens import Lens, RawRig
from stereocalib.io import kitti
from stereocalib.io.opencv import read_raw, write_raw
from test_cli_basics import run_cli

KITTI_06 = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "kitti_odometry_06"


@pytest.mark.skipif(not KITTI_06.is_dir(), reason="needs ../shared/data/real/kitti_odometry_06")
def test_a_drifted_right_camera_is_found_and_rectify_uses_the_new_file(tmp_path):
    """KITTI 06's right camera turned by 0.3 deg about the vertical axis (a toe-in: what one pair confuses with a
    disparity offset): 8 frames with the old calibration (R = I) find the change within 0.02 deg."""
    rig = kitti.read(KITTI_06 / "calib.txt", cameras=(0, 1))
    lens = Lens("pinhole", rig.fx, rig.fy, rig.u0, rig.v0)
    turn = cv2.Rodrigues(np.radians([0.0, 0.3, 0.0]))[0]
    H = lens.K @ turn @ np.linalg.inv(lens.K)
    names = sorted(p.name for p in (KITTI_06 / "image_0").iterdir())[:8]
    for side in ("left", "right", "turned"):
        (tmp_path / side).mkdir()
    for name in names:
        left = cv2.imread(str(KITTI_06 / "image_0" / name))
        right = cv2.imread(str(KITTI_06 / "image_1" / name))
        cv2.imwrite(str(tmp_path / "left" / name), left)
        cv2.imwrite(str(tmp_path / "right" / name), right)
        turned = cv2.warpPerspective(right, H, right.shape[1::-1], flags=cv2.INTER_CUBIC)
        cv2.imwrite(str(tmp_path / "turned" / name), turned)
    width, height = left.shape[1], left.shape[0]
    write_raw(RawRig(lens, lens, np.eye(3), np.array([-rig.baseline, 0, 0]), width, height), tmp_path / "old.yml")
    changes = {}
    for right_dir, out in (("right", "same.yml"), ("turned", "new.yml")):
        r = run_cli("predict", "--raw", "--left-dir", str(tmp_path / "left"), "--right-dir", str(tmp_path / right_dir),
                    "--calib", str(tmp_path / "old.yml"), "--out", str(tmp_path / out), "--json")  # fmt: skip
        assert r.returncode == 0, r.stderr
        changes[right_dir] = np.array(json.loads(r.stdout)["rotation_change_deg"])
    # KITTI's own rectification keeps a residual rotation (about 0.09 deg): the turn is the difference
    change = changes["turned"] - changes["right"]
    assert np.abs(change - [0.0, 0.3, 0.0]).max() < 0.02, changes
    new = read_raw(tmp_path / "new.yml")
    assert new.baseline == pytest.approx(rig.baseline, rel=1e-9)  # |T| from the old file
    r = run_cli("rectify", "--calib", str(tmp_path / "new.yml"), "--left-dir", str(tmp_path / "left"),
                "--right-dir", str(tmp_path / "turned"), "--out", str(tmp_path / "rect"), "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert len(list((tmp_path / "rect" / "right").iterdir())) == len(names)


def test_raw_without_the_lenses_is_one_line(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3)).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    r = run_cli("predict", "--raw", str(tmp_path / "a.png"), str(tmp_path / "a.png"))
    assert r.returncode == 2 and "--raw needs --calib" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    lens = Lens("pinhole", 100.0, 100.0, 80.0, 60.0)
    write_raw(RawRig(lens, lens, np.eye(3), [-0.1, 0, 0], 320, 240), tmp_path / "rig.yml")
    r = run_cli(
        "predict", "--raw", str(tmp_path / "a.png"), str(tmp_path / "a.png"), "--calib", str(tmp_path / "rig.yml")
    )
    assert r.returncode == 2 and "another camera mode" in r.stderr and len(r.stderr.strip().splitlines()) == 1


KALIBR_RAW = """cam0:
  camera_model: pinhole
  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
cam1:
  T_cn_cnm1:
  - [0.9999972564779, 0.0022312146, 0.0003800, -0.1101]
  - [-0.0022317, 0.9999967, 0.0012563, 0.0003994]
  - [-0.0003772, -0.0012572, 0.9999991, -0.0008534]
  - [0.0, 0.0, 0.0, 1.0]
  camera_model: pinhole
  distortion_coeffs: [-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05]
  distortion_model: radtan
  intrinsics: [457.587, 456.134, 379.999, 255.238]
  resolution: [752, 480]
"""  # the layout of a Kalibr camchain of a EuRoC-like rig (numbers of that shape)


def test_a_kalibr_camchain_is_a_raw_rig_both_ways(tmp_path):
    from stereocalib.io import read_raw_rig, write_raw_rig

    (tmp_path / "camchain.yaml").write_text(KALIBR_RAW)
    chain = read_raw_rig(tmp_path / "camchain.yaml")  # recognised as Kalibr by its content
    assert chain.model == "radtan" and chain.left.coefficients[0] == -0.28340811 and chain.right.u0 == 379.999
    np.testing.assert_allclose(chain.T, [-0.1101, 0.0003994, -0.0008534])
    assert chain.R[0, 1] == 0.0022312146 and chain.baseline == pytest.approx(0.11010, abs=1e-4)
    R = cv2.Rodrigues(np.array([-0.00126, 0.00038, -0.00223]))[0]
    left = Lens("radtan", 458.654, 457.296, 367.215, 248.375, (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05))
    right = Lens("fisheye", 457.587, 456.134, 379.999, 255.238, (-0.01, 0.002, 0.0, 0.0))
    for rig in (RawRig(left, left, R, [-0.1101, 0.0004, -0.00085], 752, 480),
                RawRig(right, right, R, [-0.1101, 0.0004, -0.00085], 752, 480)):  # fmt: skip
        write_raw_rig(rig, tmp_path / "out.yaml", "kalibr")
        text = (tmp_path / "out.yaml").read_text()
        assert "T_cn_cnm1" in text and ("equidistant" in text) == (rig.model == "fisheye")
        back = read_raw_rig(tmp_path / "out.yaml")
        assert back.model == rig.model and (back.width, back.height) == (752, 480)
        np.testing.assert_allclose(back.R, rig.R, atol=1e-12)
        np.testing.assert_allclose(back.T, rig.T, atol=1e-12)
        np.testing.assert_allclose(back.left.K, rig.left.K) and np.testing.assert_allclose(back.left.D, rig.left.D)
    r = run_cli("rectify", "--calib", str(tmp_path / "out.yaml"), str(tmp_path / "a.png"), str(tmp_path / "a.png"),
                "--out", str(tmp_path / "x"))  # fmt: skip
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1  # a.png is missing: one line
