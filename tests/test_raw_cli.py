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
