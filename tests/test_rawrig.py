"""Raw-rig calibration (stereocalib.refine.rawrig, issue 31): the raw model on the one bundle-adjustment core,
checked against OpenCV's projection, and the rig's pose recovered from exact drives of a raw rig."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereocalib.core.lens import Lens
from stereocalib.refine import adjustment
from stereocalib.refine.rawrig import calibrate_raw, initial_pose
from stereocalib.refine.selfcal import StereoFeatures
from test_selfcal import drive_views

W, H, BASELINE = 1240, 376, 0.54
LEFT = Lens("radtan", 700.0, 702.0, 612.0, 180.0, (-0.25, 0.08, 0.0005, -0.0003))
RIGHT = Lens("radtan", 690.0, 691.0, 625.0, 190.0, (-0.22, 0.06, -0.0004, 0.0002))
ROTATION = np.radians([0.3, -0.5, 0.2])  # right from left, rotation vector
T_METRES = np.array([-BASELINE, 0.004, 0.012])


def _rig(rotation=ROTATION):
    return cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))[0], T_METRES


def raw_drive(turn_deg=45.0, frames=12, noise=0.3, seed=0, points=1500, rotation=ROTATION, lenses=(LEFT, RIGHT),
              translation=T_METRES):  # fmt: skip
    """Raw stereo features of a drive through random 3D points seen by the LEFT and RIGHT lenses (pose x_right =
    R x_left + T), with Gaussian noise [px]; the rig turns by ``turn_deg`` over the middle third, 1.5 m a frame."""
    g, descriptors, views = drive_views(turn_deg, frames, seed, points)
    R, T = _rig(rotation)[0], translation
    out = []
    for X in views:
        Xr = X @ R.T + T
        front = (X[:, 2] > 2.0) & (Xr[:, 2] > 2.0)
        ul, ur = (lens.project(np.where(front[:, None], P, 1.0)) for lens, P in zip(lenses, (X, Xr)))
        inside = lambda p: (p[:, 0] > 0) & (p[:, 0] < W) & (p[:, 1] > 0) & (p[:, 1] < H)  # noqa: E731
        seen = np.flatnonzero(front & inside(ul) & inside(ur) & (np.hypot(X[:, 0], X[:, 1]) / X[:, 2] < 1.0))
        left = ul[seen] + g.normal(0, noise, (len(seen), 2))
        right = ur[seen] + g.normal(0, noise, (len(seen), 2))
        out.append(StereoFeatures(left, right, descriptors[seen]))
    return out


def test_the_raw_model_projects_as_opencv_does():
    model = adjustment.RawModel("radtan")
    R, T = _rig()
    values = model.values(LEFT, RIGHT, R, T)
    g = np.random.default_rng(1)
    X = np.column_stack([g.uniform(-5, 5, 50), g.uniform(-2, 2, 50), g.uniform(4, 40, 50)]) / BASELINE
    points = np.column_stack([X[:, 0] / X[:, 2], X[:, 1] / X[:, 2], 1 / X[:, 2]])
    motion = np.array([[0.01, -0.05, 0.002, 0.1, -0.02, -2.0]])
    first, second = model.project(values, motion, points, np.zeros(50, int))
    unit_T = T / np.linalg.norm(T)
    for observed, (rvec, tvec) in ((first, (np.zeros(3), np.zeros(3))), (second, (motion[0, :3], motion[0, 3:]))):
        Rm = cv2.Rodrigues(rvec)[0]
        left, _ = cv2.projectPoints(X, rvec, tvec, LEFT.K, LEFT.D)
        right_rvec = cv2.Rodrigues(R @ Rm)[0]
        right, _ = cv2.projectPoints(X, right_rvec, R @ tvec + unit_T, RIGHT.K, RIGHT.D)
        np.testing.assert_allclose(observed[:, :2], left.reshape(-1, 2), atol=1e-6)
        np.testing.assert_allclose(observed[:, 2:], right.reshape(-1, 2), atol=1e-6)
    # the start triangulates the points back from their own observations
    np.testing.assert_allclose(model.points(values, first), points, rtol=1e-6, atol=1e-9)


def test_the_essential_matrix_starts_the_pose_from_one_frame():
    R, T = _rig()
    R0, T0, inliers = initial_pose(raw_drive(frames=1), LEFT, RIGHT)
    angle = np.degrees(np.linalg.norm(cv2.Rodrigues(R0 @ R.T)[0]))
    assert angle < 0.05 and inliers > 100, angle
    assert np.degrees(np.arccos(T0 @ T / np.linalg.norm(T))) < 2.0  # one pair pins the direction loosely


@pytest.mark.parametrize("rotation_deg", [(0.3, -0.5, 0.2), (0.0, 1.5, 0.0), (0.0, 0.0, 0.0)])
def test_a_drive_recovers_the_rigs_pose_with_the_lenses_known(rotation_deg):
    """Lenses known (a rig whose cameras are calibrated, or a drifted one): R to 0.01 deg and T's direction to
    0.5 deg, each within 3 of its sigmas; also a pure toe-in (a turn of the right camera about the vertical axis,
    which one pair barely tells from a disparity offset) and no rotation at all."""
    rotation = np.radians(rotation_deg)
    known = [n for n in adjustment.RawModel("radtan").names if n.startswith(("left.", "right."))]
    r = calibrate_raw(raw_drive(rotation=rotation), LEFT, RIGHT, known=known)
    R, T = _rig(rotation)
    error_deg = np.degrees(np.linalg.norm(cv2.Rodrigues(r.R @ R.T)[0]))
    assert error_deg < 0.01 and error_deg < 3 * r.diagnostics["rotation_sigma_deg"], (error_deg, r.diagnostics)
    assert np.degrees(np.arccos(np.clip(r.T @ T / np.linalg.norm(T), -1, 1))) < 0.5
    for c, name in ((1, "ty"), (2, "tz")):
        assert abs(r.T[c] / -r.T[0] - T[c] / -T[0]) < 3 * r.sigma[name], (name, r.T, r.sigma)
    assert all(r.sigma[n] == 0 for n in known)


def test_a_rectified_rig_given_as_raw_is_said_to_be_rectified():
    from stereocalib.inference.raw import rectified_note

    pinhole = Lens("pinhole", 700.0, 700.0, 620.0, 188.0)
    frames = raw_drive(rotation=np.zeros(3), lenses=(pinhole, pinhole), translation=np.array([-BASELINE, 0.0, 0.0]))
    r = calibrate_raw(frames, pinhole, pinhole, known=[n for n in adjustment.RawModel("pinhole").names if "." in n])
    assert "looks rectified already" in (rectified_note(r) or ""), r.diagnostics
    turned = calibrate_raw(raw_drive(rotation=np.radians([0.0, 0.3, 0.0])), LEFT, RIGHT,
                           known=[n for n in adjustment.RawModel("radtan").names if "." in n])  # fmt: skip
    assert rectified_note(turned) is None
