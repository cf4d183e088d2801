"""The ground plane on real KITTI streets (../shared/data/real beside the checkout; skipped when absent).

Published intrinsics and baseline, a level prior; the camera sits about 1.65 m above the road (KITTI set-up). No
per-frame pitch is published, so the pitch is checked for consistency from frame to frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereocalib.io import kitti
from stereocalib.refine import compute_disparity, fit_ground
from stereocalib.refine.stereo import max_disparity_from_rig

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
KITTI_HEIGHT = 1.65


def _fits(drive: str, frames: tuple[int, ...], prior_pitch_deg: float = 0.0):
    folder = REAL / drive
    if not folder.is_dir():
        pytest.skip(f"{folder} absent")
    rig = kitti.read(folder / "calib.txt", cameras=(0, 1)).replace(
        pitch=math.radians(prior_pitch_deg), roll=0.0, tz=1.9
    )
    fits = []
    for frame in frames:
        left, right = (
            np.array(Image.open(folder / cam / f"{frame:06d}.png").convert("RGB")) for cam in ("image_0", "image_1")
        )
        fits.append(fit_ground(compute_disparity(left, right, max_disparity=max_disparity_from_rig(rig)), rig))
    return fits


@pytest.mark.parametrize("prior_pitch_deg", [0.0, 7.7])
@pytest.mark.parametrize(
    "drive, frames, consistent_pitch",
    [
        # Parked cars on both sides, a pavement and grass on the left (before issue 30: height 1.694 m at frame 0,
        # its roll 1.3 deg from the pavement). The car sets off here: its travel tilts by 0.6 deg over these frames
        # (poses.txt), so the pitch is not expected to stay put.
        ("kitti_odometry_00", (0, 5, 10), False),
        # Grass verge and a raised pavement beside a narrow road (before: frame 0 at 1.732 m, pitch 1.56 deg against
        # 0.9 at frames 3 and 6; the travel's tilt changes by 0.03 deg over them).
        ("kitti_odometry_06", (0, 3, 6), True),
    ],
)
def test_kitti_street_height_and_consistent_pitch(drive, frames, consistent_pitch, prior_pitch_deg):
    # A prior pitched 7.7 deg down (the shipped network's on KITTI 06 frame 0, intrinsics and baseline known) puts the
    # region's top row 60 px above the true horizon, into trees and facades: before issue 30 the fit of frames 0, 3
    # and 6 was then rejected ("low ground inlier ratio 0.25-0.27 < 0.3") and the network's 1.9-2.1 m height kept.
    fits = _fits(drive, frames, prior_pitch_deg)
    assert all(f.reliable for f in fits), [f.reason for f in fits]
    assert max(abs(f.tz - KITTI_HEIGHT) for f in fits) < 0.03
    pitch = [math.degrees(f.pitch) for f in fits]
    assert max(pitch) - min(pitch) < 0.3 or not consistent_pitch
