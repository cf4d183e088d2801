"""Real published pairs (../shared/data/real beside the checkout) through the matching loaders; skipped when absent."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import stereocalib.datasets as datasets
from stereocalib.errors import StereocalibError

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
KITTI = REAL / "kitti_odometry_00"
ARTROOM = REAL / "middlebury2021_artroom2"


def grey(x) -> np.ndarray:
    return (x.mean(0).numpy() * 255).astype(np.uint8)


@pytest.mark.skipif(not KITTI.is_dir(), reason=f"{KITTI} absent")
def test_kitti_odometry_sequence_00():
    ds = datasets.open("kitti-odometry", KITTI)  # the root is the sequence folder itself
    assert len(ds) == 5
    assert [ds[i]["meta"]["frame"] for i in range(5)] == [f"{i:06d}" for i in range(5)]
    s = ds[0]
    assert tuple(s["left"].shape) == (3, 376, 1241) and s["disparity"] is None
    rig = s["rig"]
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (718.856, 718.856, 607.1928, 185.2157)
    assert rig.baseline == pytest.approx(0.5323, abs=1e-4)
    assert all(math.isnan(getattr(rig, k)) for k in ("tx", "ty", "tz", "pitch", "yaw", "roll"))
    # Left/right really are KITTI's left/right: SGBM finds positive disparities, street depths.
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=7)
    d = sgbm.compute(grey(s["left"]), grey(s["right"])).astype(np.float32) / 16.0
    d = d[:, 64:][d[:, 64:] > 1]
    assert d.size > 0.3 * 376 * (1241 - 64)
    assert 4.0 < rig.fx * rig.baseline / np.median(d) < 40.0


@pytest.mark.skipif(not ARTROOM.is_dir(), reason=f"{ARTROOM} absent")
def test_middlebury_2021_artroom2():
    ds = datasets.open("middlebury", ARTROOM)
    assert len(ds) == 1
    s = ds[0]
    assert tuple(s["left"].shape) == (3, 1080, 1920) and s["disparity"] is None  # no disp0.pfm shipped
    rig = s["rig"]
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (1734.04, 1734.04, -133.21, 542.27)
    assert rig.baseline == pytest.approx(0.5295, abs=1e-12)
    assert s["meta"]["doffs"] == 0.0 and s["meta"]["scene"] == "middlebury2021_artroom2"
    with pytest.raises(StereocalibError, match="synth_right"):
        datasets.open("middlebury", ARTROOM, synth_right=True)
    # A real pair: SGBM disparities (half resolution) fall inside calib.txt's vmin..vmax = 55..160 px.
    small = [cv2.resize(grey(s[k]), (960, 540), interpolation=cv2.INTER_AREA) for k in ("left", "right")]
    d = cv2.StereoSGBM_create(minDisparity=16, numDisparities=80, blockSize=7).compute(*small) / 16.0
    assert 55 <= 2 * np.median(d[d > 16]) <= 160
