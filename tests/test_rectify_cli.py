"""`stereocalib rectify` (issue 31): a raw pair rectified with its rig's calibration, the rectified rig written for
`predict --calib`, and its bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereocalib.core.lens import Lens, RawRig
from stereocalib.io import read_calibration
from stereocalib.io.opencv import write_raw
from test_cli_basics import run_cli

W, H = 320, 240
LEFT = Lens("radtan", 300.0, 300.0, 162.0, 118.0, (-0.2, 0.05, 0.0, 0.0))
RIGHT = Lens("radtan", 295.0, 296.0, 158.0, 123.0, (-0.18, 0.04, 0.0, 0.0))
R = cv2.Rodrigues(np.radians([0.8, -1.5, 0.6]))[0]


def _raw_view(texture: np.ndarray, lens: Lens, rotation: np.ndarray) -> np.ndarray:
    """What a lens turned by ``rotation`` (x_cam = rotation x_world) sees of a scene at infinity whose direction
    d = (x, y, 1) shows texture(u = 150 x + 160, v = 150 y + 120): a textured sky, so every point has zero disparity."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = lens.rays(u.ravel(), v.ravel()) @ rotation  # camera ray -> world direction (rotation.T applied)
    x, y = rays[:, 0] / rays[:, 2], rays[:, 1] / rays[:, 2]
    map_x = (150 * x + 160).reshape(H, W).astype(np.float32)
    map_y = (150 * y + 120).reshape(H, W).astype(np.float32)
    return cv2.remap(texture, map_x, map_y, cv2.INTER_LINEAR)


@pytest.fixture(scope="module")
def raw_pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("raw")
    g = np.random.default_rng(0)
    texture = cv2.GaussianBlur(g.integers(0, 255, (H, W, 3)).astype(np.uint8), (0, 0), 1.5)
    left, right = _raw_view(texture, LEFT, np.eye(3)), _raw_view(texture, RIGHT, R)
    for name, image in (("left.png", left), ("right.png", right)):
        cv2.imwrite(str(folder / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    write_raw(RawRig(LEFT, RIGHT, R, R @ np.array([-0.3, 0.0, 0.0]), W, H), folder / "rig.yml")
    return folder


def test_a_raw_pair_comes_out_with_its_rows_aligned(raw_pair, tmp_path):
    r = run_cli("rectify", "--calib", str(raw_pair / "rig.yml"), str(raw_pair / "left.png"),
                str(raw_pair / "right.png"), "--out", str(tmp_path / "out"), "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    left = cv2.imread(str(tmp_path / "out" / "left" / "left.png")).astype(float)
    right = cv2.imread(str(tmp_path / "out" / "right" / "right.png")).astype(float)
    valid = (left.sum(2) > 0) & (right.sum(2) > 0)
    valid[:20], valid[-20:], valid[:, :20], valid[:, -20:] = False, False, False, False
    before = np.abs(cv2.imread(str(raw_pair / "left.png")).astype(float) - cv2.imread(str(raw_pair / "right.png")))
    after = np.abs(left - right)[valid]
    assert valid.mean() > 0.5 and after.mean() < 0.25 * before.mean(), (after.mean(), before.mean())
    rig = read_calibration(tmp_path / "out" / "calib.json")  # what predict --calib reads
    assert rig.fx == pytest.approx(rig.fy) and rig.baseline == pytest.approx(0.3, rel=1e-6)
    assert rig.extra["image_width"] == W and rig.extra["image_height"] == H


def test_a_calibration_for_another_image_size_is_one_line(raw_pair, tmp_path):
    small = cv2.resize(cv2.imread(str(raw_pair / "left.png")), (W // 2, H // 2))
    cv2.imwrite(str(tmp_path / "small.png"), small)
    r = run_cli("rectify", "--calib", str(raw_pair / "rig.yml"), str(tmp_path / "small.png"),
                str(tmp_path / "small.png"), "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 2 and "another camera mode or a resized image" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "out" / "calib.json").exists()
