"""Calibration files: KITTI (both layouts), OpenCV YAML, COLMAP cameras.txt and the format registry."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stereocalib import StereocalibError, StereoRig
from stereocalib.core.params import RIG_FIELDS
from stereocalib.io import (
    FORMATS,
    colmap,
    dumps_calibration,
    guess_format,
    kitti,
    opencv,
    read_calibration,
    write_calibration,
)

# KITTI raw 2011_09_26/calib_cam_to_cam.txt in its published layout. The values asserted below are those
# of P_rect_02, P_rect_03 (and P_rect_01, S_rect_02); the other rows are there for the layout and to be
# tolerated by the reader.
KITTI_RAW_2011_09_26 = """\
calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_00: 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00
T_00: 2.573699e-16 -1.059758e-16 1.614870e-16
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_01: 1.392000e+03 5.120000e+02
K_01: 9.895267e+02 0.000000e+00 7.020000e+02 0.000000e+00 9.878386e+02 2.455590e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_01: -3.644661e-01 1.790019e-01 1.148107e-03 -6.298563e-04 -5.314062e-02
R_01: 9.993513e-01 1.860866e-02 -3.083487e-02 -1.887662e-02 9.997863e-01 -8.421873e-03 3.067156e-02 8.998467e-03 9.994890e-01
T_01: -5.370000e-01 4.822061e-03 -1.252488e-02
S_rect_01: 1.242000e+03 3.750000e+02
R_rect_01: 9.996878e-01 -8.976826e-03 2.331651e-02 8.876121e-03 9.999508e-01 4.418952e-03 -2.335503e-02 -4.210612e-03 9.997184e-01
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_02: 1.392000e+03 5.120000e+02
K_02: 9.597910e+02 0.000000e+00 6.960217e+02 0.000000e+00 9.569251e+02 2.241806e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02
R_02: 9.999758e-01 -5.267463e-03 -4.552439e-03 5.251945e-03 9.999804e-01 -3.413835e-03 4.570332e-03 3.389843e-03 9.999838e-01
T_02: 5.956621e-02 2.900141e-04 2.577209e-03
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_03: 1.392000e+03 5.120000e+02
K_03: 9.037596e+02 0.000000e+00 6.957519e+02 0.000000e+00 9.019653e+02 2.242509e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_03: -3.639558e-01 1.788651e-01 6.029694e-04 -3.922424e-04 -5.382460e-02
R_03: 9.995599e-01 1.699522e-02 -2.431313e-02 -1.704422e-02 9.998531e-01 -1.809756e-03 2.427880e-02 2.223358e-03 9.997028e-01
T_03: -4.731050e-01 5.551470e-03 -5.250882e-03
S_rect_03: 1.242000e+03 3.750000e+02
R_rect_03: 9.998321e-01 -7.193136e-03 1.685599e-02 7.232804e-03 9.999712e-01 -2.293585e-03 -1.683901e-02 2.415116e-03 9.998553e-01
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""  # noqa: E501 (the published layout has long lines)

# The same rectified projections in the object/odometry calib.txt layout (%.12e, P0..P3 then R0_rect and
# the velodyne/IMU transforms, which the reader must tolerate).
KITTI_ODOMETRY_2011_09_26 = """\
P0: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 0.000000000000e+00 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.875744000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.745884000000e-03
P3: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 -3.395242000000e+02 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.199936000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.729905000000e-03
R0_rect: 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_to_cam: 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_to_velo: 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
"""  # noqa: E501

KITTI_ODOMETRY_00 = Path("/work/shared/data/real/kitti_odometry_00/calib.txt")

# A real Cityscapes rig (aachen), the project's native calibration.
CITYSCAPES = StereoRig(
    fx=2262.52,
    fy=2265.3017905988554,
    u0=1096.98,
    v0=513.137,
    baseline=0.209313,
    tx=1.7,
    ty=0.1,
    tz=1.22,
    pitch=0.038,
    yaw=-0.0195,
    roll=0.0,
)


def assert_same_rig(a: StereoRig, b: StereoRig, fields=RIG_FIELDS, tol=1e-9):
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        assert (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tol * max(1.0, abs(x)), (name, x, y)


rigs = st.builds(
    StereoRig,
    fx=st.floats(50, 5000),
    fy=st.floats(50, 5000),
    u0=st.floats(-100, 3000),
    v0=st.floats(-100, 2000),
    baseline=st.floats(0.01, 2.0),
    tx=st.floats(-5, 5),
    ty=st.floats(-5, 5),
    tz=st.floats(0, 5),
    pitch=st.floats(-0.5, 0.5),
    yaw=st.floats(-0.5, 0.5),
    roll=st.floats(-0.5, 0.5),
)


# --- KITTI -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text", [KITTI_RAW_2011_09_26, KITTI_ODOMETRY_2011_09_26], ids=["raw", "odometry"])
def test_kitti_2011_09_26_from_both_layouts(text):
    rig = kitti.loads(text)
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (721.5377, 721.5377, 609.5593, 172.854)
    # baseline = (P2[0,3] - P3[0,3]) / P2[0,0] = (44.85728 + 339.5242) / 721.5377 = 384.38148 / 721.5377
    assert rig.baseline == pytest.approx(384.38148 / 721.5377, rel=1e-12)
    assert rig.baseline == pytest.approx(0.5327, abs=1e-4)
    assert all(math.isnan(getattr(rig, k)) for k in ("tx", "ty", "tz", "pitch", "yaw", "roll"))
    # The left camera's offset from cam0 in metres: t_z = P2[2,3], t_x = (P2[0,3] - u0 t_z) / fx.
    left = rig.extra["kitti_offset_m"]["left_xyz"]
    assert left[2] == 2.745884e-03
    assert left[0] == pytest.approx((44.85728 - 609.5593 * 2.745884e-03) / 721.5377, rel=1e-12)


def test_kitti_layouts_agree_and_raw_keeps_image_size():
    raw, odometry = kitti.loads(KITTI_RAW_2011_09_26), kitti.loads(KITTI_ODOMETRY_2011_09_26)
    assert_same_rig(raw, odometry, tol=0.0)
    assert (raw.extra["image_width"], raw.extra["image_height"]) == (1242, 375)
    assert "image_width" not in odometry.extra


def test_kitti_grey_pair_option():
    rig = kitti.loads(KITTI_RAW_2011_09_26, cameras=(0, 1))
    assert rig.baseline == pytest.approx(387.5744 / 721.5377, rel=1e-12)  # (0 - (-387.5744)) / fx


@pytest.mark.skipif(not KITTI_ODOMETRY_00.exists(), reason="real KITTI odometry calib.txt not present")
def test_kitti_odometry_00_real_file():
    rig = read_calibration(KITTI_ODOMETRY_00)  # format guessed from the content
    assert (rig.fx, rig.u0, rig.v0) == (718.856, 607.1928, 185.2157)
    assert rig.baseline == pytest.approx(0.5323, abs=1e-4)


@pytest.mark.parametrize("text", [KITTI_RAW_2011_09_26, KITTI_ODOMETRY_2011_09_26], ids=["raw", "odometry"])
def test_kitti_file_written_back_keeps_the_projections(text):
    rig = kitti.loads(text)
    style = "raw" if "P_rect" in text else "odometry"
    back = kitti.parse_fields(kitti.dumps(rig, style=style))
    original = kitti.parse_fields(text)
    for key in ("P_rect_02", "P_rect_03") if style == "raw" else ("P2", "P3"):
        np.testing.assert_allclose(
            np.array(back[key], dtype=float), np.array(original[key], dtype=float), rtol=1e-12, atol=1e-12
        )
    if style == "raw":
        assert back["S_rect_02"] == ["1242.0", "375.0"]


def test_kitti_write_rule_without_offsets():
    rig = CITYSCAPES
    p2, p3 = kitti.projections(rig)
    np.testing.assert_array_equal(p2[:, :3], rig.intrinsic_matrix())
    np.testing.assert_array_equal(p2[:, 3], [0.0, 0.0, 0.0])  # unknown offset -> 0
    assert p3[0, 3] == -rig.fx * rig.baseline  # P3[0,3] = P2[0,3] - fx * baseline


@settings(max_examples=40, deadline=None)
@given(rig=rigs, style=st.sampled_from(kitti.STYLES))
def test_kitti_round_trip(rig, style):
    back = kitti.loads(kitti.dumps(rig, style=style))
    assert_same_rig(rig, back, fields=("fx", "fy", "u0", "v0", "baseline"))
    if style == "odometry":  # the mount pose travels in our marked Tr line (vehicle -> cam0)
        assert back.to_dict() == pytest.approx(rig.to_dict(), rel=1e-9, abs=1e-9)
    else:
        assert math.isnan(back.pitch)


def test_kitti_tr_maps_vehicle_points_into_the_left_camera():
    """Our Tr: a vehicle-frame point -> the left camera's optical frame, whose projection by P0 is the rig's."""
    rig = StereoRig(fx=700, fy=690, u0=600, v0=180, baseline=0.54, tx=1.2, ty=0.3, tz=1.65, pitch=0.03, yaw=-0.02,
                    roll=0.01)  # fmt: skip
    fields = kitti.parse_fields(kitti.dumps(rig))
    tr = np.array([float(x) for x in fields["Tr"]]).reshape(3, 4)
    p0 = np.array([float(x) for x in fields["P0"]]).reshape(3, 4)
    point = np.array([12.0, -1.5, 0.2, 1.0])
    uvw = p0 @ np.append(tr @ point, 1.0)
    u, v, _ = rig.vehicle_to_pixel(*point[:3])
    assert uvw[:2] / uvw[2] == pytest.approx([u, v], rel=1e-9)
    # KITTI's own Tr (Velodyne -> cam0, no mark) is never read as a mount pose.
    assert math.isnan(kitti.loads(KITTI_ODOMETRY_2011_09_26 + "Tr: " + " ".join(["0"] * 12) + "\n").tz)


def test_kitti_round_trip_of_a_resized_read_rig():
    rig = kitti.loads(KITTI_RAW_2011_09_26).scaled(0.5)
    assert_same_rig(rig, kitti.loads(kitti.dumps(rig, style="raw")), fields=("fx", "fy", "u0", "v0", "baseline"))


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda t: t.replace("P3: 7.215377000000e+02 ", "P3: "), "P3"),  # 11 numbers
        (lambda t: t.replace("P2: 7.215377000000e+02", "P2: seven"), "P2"),
        (lambda t: "\n".join(line for line in t.splitlines() if not line.startswith("P3")), "P3"),
        (lambda t: t.replace("P3: 7.215377000000e+02", "P3: 7.000000000000e+02"), "P3"),  # K differs
        (lambda t: t.replace("0.000000000000e+00 1.000000000000e+00 2.7", "0.000000000000e+00 0.5 2.7"), "P2"),
    ],
    ids=["count", "non-number", "missing", "different-K", "not-K-form"],
)
def test_kitti_malformed_names_file_and_field(tmp_path, mutate, field):
    path = tmp_path / "calib.txt"
    path.write_text(mutate(KITTI_ODOMETRY_2011_09_26))
    with pytest.raises(StereocalibError) as info:
        kitti.read(path)
    message = str(info.value)
    assert str(path) in message and f"'{field}'" in message and "\n" not in message


def test_kitti_garbage_line(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("P2 1 2 3\n")
    with pytest.raises(StereocalibError, match="line 1"):
        kitti.read(path)


def test_kitti_needs_intrinsics_and_baseline():
    with pytest.raises(StereocalibError, match="baseline"):
        kitti.dumps(CITYSCAPES.replace(baseline=math.nan))


# --- OpenCV ------------------------------------------------------------------------------------------------
def test_opencv_round_trip_lossless_with_pose_and_size(tmp_path):
    path = tmp_path / "rig.yml"
    opencv.write(CITYSCAPES, path, width=2048, height=1024)
    back = opencv.read(path)
    assert_same_rig(CITYSCAPES, back, tol=0.0)
    assert (back.extra["image_width"], back.extra["image_height"]) == (2048, 1024)
    assert path.read_text().startswith("%YAML")  # cv2.FileStorage writes it (1.0 or 1.2 by OpenCV version)


def test_opencv_file_is_readable_by_cv2(tmp_path):
    path = tmp_path / "rig.yml"
    opencv.write(CITYSCAPES, path, width=2048, height=1024)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), CITYSCAPES.intrinsic_matrix())
    np.testing.assert_array_equal(fs.getNode("T").mat(), [[-0.209313], [0.0], [0.0]])
    np.testing.assert_array_equal(fs.getNode("R").mat(), np.eye(3))
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat(), np.zeros((1, 5)))
    assert fs.getNode("image_width").real() == 2048
    assert fs.getNode("mount_pitch_rad").real() == 0.038
    fs.release()


def test_opencv_unknown_pose_is_nan():
    rig = kitti.loads(KITTI_ODOMETRY_2011_09_26)
    back = opencv.loads(opencv.dumps(rig))
    assert_same_rig(rig, back, tol=0.0)
    assert "image_width" not in back.extra


@settings(max_examples=25, deadline=None)
@given(rig=rigs)
def test_opencv_round_trip(rig):
    assert_same_rig(rig, opencv.loads(opencv.dumps(rig)), tol=0.0)


def test_opencv_reads_stereo_rectify_output_written_by_cv2(tmp_path):
    # A rectified horizontal pair through cv2.stereoRectify; the file is written by OpenCV itself.
    k = np.array([[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]])
    t = np.array([[-0.3], [0.0], [0.0]])
    r1, r2, p1, p2, *_ = cv2.stereoRectify(
        k, np.zeros(5), k, np.zeros(5), (640, 480), np.eye(3), t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0
    )
    path = tmp_path / "extrinsics.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, m in (("R", np.eye(3)), ("T", t), ("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2)):
        fs.write(name, m)
    fs.release()
    rig = read_calibration(path)
    assert rig.fx == p1[0, 0] and rig.u0 == p1[0, 2]
    assert rig.baseline == pytest.approx(0.3, rel=1e-12)  # (P1[0,3] - P2[0,3]) / fx with P2[0,3] = -fx b


@pytest.mark.parametrize(
    "text, field",
    [
        ("%YAML:1.0\n---\nT: [1, 2\n", "not an OpenCV FileStorage"),
        ("%YAML:1.0\n---\nimage_width: 640\n", "camera_matrix"),
        (
            "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            "   data: [ 1., 0., 2., 0., 1., 3., 0., 0., 1. ]\n"
            "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
            "   data: [ -0.3, 0.1, 0., 0., 0. ]\n",
            "distortion_coefficients",
        ),
        (
            "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n"
            "   data: [ 1., 0., 0., 1. ]\n",
            "camera_matrix",
        ),
        ("%YAML:1.0\n---\ncamera_matrix: 5\n", "camera_matrix"),
        ("%YAML:1.0\n---\ncamera_matrix:\n  a: 1\n", "camera_matrix"),
    ],
    ids=["syntax", "missing-K", "distortion", "K-shape", "K-scalar", "K-map"],
)
def test_opencv_malformed_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(StereocalibError) as info:
        opencv.read(path)
    message = str(info.value)
    assert str(path) in message and field in message and "\n" not in message


# --- COLMAP ------------------------------------------------------------------------------------------------
def test_colmap_pixel_centre_shift_and_layout():
    rig = StereoRig(fx=700.0, fy=710.0, u0=319.5, v0=239.5, baseline=0.3)
    text = colmap.dumps(rig, width=640, height=480)
    lines = text.splitlines()
    assert lines[0] == "# Camera list with one line of data per camera:"
    # Our centred principal point (W - 1) / 2 = 319.5 is COLMAP's W / 2 = 320.
    assert lines[3:] == ["1 PINHOLE 640 480 700.0 710.0 320.0 240.0", "2 PINHOLE 640 480 700.0 710.0 320.0 240.0"]


@settings(max_examples=40, deadline=None)
@given(rig=rigs)
def test_colmap_round_trip(rig):
    back = colmap.loads(colmap.dumps(rig, width=1242, height=375))
    assert_same_rig(rig, back, fields=("fx", "fy", "u0", "v0"))
    assert math.isnan(back.baseline) and math.isnan(back.pitch)
    assert (back.extra["image_width"], back.extra["image_height"]) == (1242, 375)


def test_colmap_simple_pinhole_and_camera_choice():
    text = "# comment\n7 SIMPLE_PINHOLE 100 80 90.0 50.0 40.0\n3 PINHOLE 100 80 91 92 51 41\n"
    assert (colmap.loads(text).fx, colmap.loads(text).u0) == (91.0, 50.5)  # smallest id (3) by default
    rig = colmap.loads(text, camera_id=7)
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (90.0, 90.0, 49.5, 39.5)


def test_colmap_needs_image_size():
    with pytest.raises(StereocalibError, match="width and height"):
        colmap.dumps(CITYSCAPES)
    # ... which a rig read from a file with a size carries along
    assert "1242 375" in colmap.dumps(kitti.loads(KITTI_RAW_2011_09_26))


@pytest.mark.parametrize(
    "text, field",
    [
        ("1 OPENCV 640 480 700 700 320 240 0.1 0 0 0\n", "OPENCV"),
        ("1 PINHOLE 640 480 700 700 320\n", "camera 1 PARAMS"),
        ("1 PINHOLE 640 480 700 x 320 240\n", "camera 1 PARAMS"),
        ("1 PINHOLE wide 480 700 700 320 240\n", "line 1"),
        ("# only comments\n", "no camera lines"),
    ],
)
def test_colmap_malformed_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "cameras.txt"
    path.write_text(text)
    with pytest.raises(StereocalibError) as info:
        colmap.read(path)
    assert str(path) in str(info.value) and field in str(info.value)


# --- registry ----------------------------------------------------------------------------------------------
def test_formats_and_unknown_format():
    assert FORMATS == ("cityscapes", "kitti", "opencv", "colmap", "kitti-raw", "ros", "kalibr")
    with pytest.raises(StereocalibError, match="cityscapes, kitti, opencv, colmap"):
        dumps_calibration(CITYSCAPES, "tum")


@pytest.mark.parametrize("format", FORMATS)
def test_registry_round_trip_and_guess_from_content(tmp_path, format):
    path = tmp_path / "calib.txt"  # the same extension for all: the content decides
    write_calibration(CITYSCAPES, path, format, width=2048, height=1024)
    assert guess_format(path) == format
    back = read_calibration(path)
    held = {
        "cityscapes": RIG_FIELDS,
        "opencv": RIG_FIELDS,
        "kitti": ("fx", "fy", "u0", "v0", "baseline"),
        "colmap": ("fx", "fy", "u0", "v0"),
        "kitti-raw": ("fx", "fy", "u0", "v0", "baseline"),
        "ros": ("fx", "fy", "u0", "v0", "baseline"),
        "kalibr": ("fx", "fy", "u0", "v0", "baseline"),
    }[format]
    assert_same_rig(CITYSCAPES, back, fields=held)
    again = dumps_calibration(back, format, width=2048, height=1024)
    if format == "kitti":  # the pose goes through Tr and back through Euler angles: equal to rounding
        numbers = [[float(x) for x in line.split()[1:]] for line in again.splitlines() if "Tr_frame" not in line]
        original = [
            [float(x) for x in line.split()[1:]] for line in path.read_text().splitlines() if "Tr_frame" not in line
        ]
        assert all(a == pytest.approx(b, rel=1e-12, abs=1e-12) for a, b in zip(numbers, original))
    else:
        assert again == path.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["calib.txt"]  # atomic write left no temporary file


def test_guess_opencv_json_filestorage(tmp_path):
    path = tmp_path / "rig.json"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_JSON)
    fs.write("camera_matrix", CITYSCAPES.intrinsic_matrix())
    fs.write("T", np.array([[-CITYSCAPES.baseline], [0.0], [0.0]]))
    fs.release()
    assert guess_format(path) == "opencv"
    assert_same_rig(CITYSCAPES, read_calibration(path), fields=("fx", "fy", "u0", "v0", "baseline"), tol=0.0)


def test_guess_from_extension_and_failure(tmp_path):
    empty = tmp_path / "calib.yaml"
    empty.write_text("")
    assert guess_format(empty) == "opencv"
    unknown = tmp_path / "calib.dat"
    unknown.write_text("hello\n")
    with pytest.raises(StereocalibError, match="cannot tell"):
        read_calibration(unknown)
    with pytest.raises(StereocalibError, match="no such calibration file"):
        read_calibration(tmp_path / "missing.txt")
