"""Calibration writers for other tools: each file read back by us and by (the reading rules of) its consumer.

OpenCV (cv2.FileStorage, cv2.stereoRectify, cv2.reprojectImageTo3D), ROS camera_info (yaml.safe_load and the
image_geometry baseline rule), Kalibr camchain (yaml.safe_load, the T_cn_cnm1 convention), KITTI (all of
P0..P3 as pykitti reads them; the raw calib_cam_to_cam layout), COLMAP (cameras.txt, rig_config.json as
COLMAP's ReadRigConfig reads it; pycolmap where installed), and one-line errors for bad output paths.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from stereocalib import StereocalibError, StereoRig
from stereocalib.io import (
    FORMATS,
    colmap,
    dumps_calibration,
    guess_format,
    kalibr,
    kitti,
    opencv,
    read_calibration,
    ros,
    write_calibration,
)

W, H = 2048, 1024
# A Cityscapes-like rig with square pixels (cv2.stereoRectify always makes square pixels) and a pose.
SQUARE = StereoRig(fx=2262.52, fy=2262.52, u0=1096.98, v0=513.137, baseline=0.209313, tx=1.7, ty=0.1, tz=1.22,
                   pitch=0.038, yaw=-0.0195, roll=0.0)  # fmt: skip
NON_SQUARE = SQUARE.replace(fy=2265.3017905988554)
CENTRED = StereoRig(fx=700.0, fy=700.0, u0=319.5, v0=239.5, baseline=0.3)
STEREO_FIELDS = ("fx", "fy", "u0", "v0", "baseline")

rigs = st.builds(
    StereoRig,
    fx=st.floats(50, 5000),
    fy=st.floats(50, 5000),
    u0=st.floats(-100, 3000),
    v0=st.floats(-100, 2000),
    baseline=st.floats(0.01, 2.0),
)


def assert_fields(a: StereoRig, b: StereoRig, fields=STEREO_FIELDS, rel=0.0):
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        assert (math.isnan(x) and math.isnan(y)) or abs(x - y) <= rel * abs(x), (name, x, y)


def one_line(info) -> str:
    message = str(info.value)
    assert message and "\n" not in message.strip()
    return message


# --- OpenCV ------------------------------------------------------------------------------------------------
OPENCV_NODES = ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q")


def opencv_nodes(path: Path) -> dict:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        out = {name: fs.getNode(name).mat() for name in OPENCV_NODES}
        out["size"] = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    finally:
        fs.release()
    return out


@pytest.mark.parametrize("rig, size", [(CENTRED, (640, 480)), (SQUARE, (W, H))], ids=["centred", "off-centre"])
def test_opencv_file_matches_what_stereo_rectify_gives(tmp_path, rig, size):
    path = tmp_path / "stereo.yml"
    write_calibration(rig, path, "opencv", width=size[0], height=size[1])
    m = opencv_nodes(path)
    assert m["size"] == size
    k = rig.intrinsic_matrix()
    np.testing.assert_array_equal(m["K1"], k)
    np.testing.assert_array_equal(m["K2"], k)
    np.testing.assert_array_equal(m["D1"], np.zeros((1, 5)))
    np.testing.assert_array_equal(m["D2"], np.zeros((1, 5)))
    np.testing.assert_array_equal(m["R"], np.eye(3))
    np.testing.assert_array_equal(m["T"], [[-rig.baseline], [0.0], [0.0]])  # x right: the right camera at +b
    np.testing.assert_array_equal(m["P1"], np.hstack([k, np.zeros((3, 1))]))
    assert m["P2"][0, 3] == -rig.fx * rig.baseline
    # The consumer: stereoRectify on the file's own calibration gives the file's rectification back.
    r1, r2, p1, p2, q, *_ = cv2.stereoRectify(m["K1"], m["D1"], m["K2"], m["D2"], size, m["R"], m["T"])
    for name, value in (("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2), ("Q", q)):
        np.testing.assert_allclose(m[name], value, rtol=1e-6, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("rig", [SQUARE, NON_SQUARE], ids=["square", "non-square"])
def test_opencv_q_reprojects_a_constant_disparity_to_the_rigs_depth(tmp_path, rig):
    path = tmp_path / "stereo.yml"
    opencv.write(rig, path, width=W, height=H)
    q = opencv_nodes(path)["Q"]
    d = 37.5
    disparity = np.full((12, 16), d, dtype=np.float32)
    points = cv2.reprojectImageTo3D(disparity, q)
    np.testing.assert_allclose(points[..., 2], rig.fx * rig.baseline / d, rtol=1e-6)
    # X, Y too (optical frame x right, y down) against the rig's own back-projection.
    v, u = np.mgrid[0:12, 0:16]
    x_cam, y_cam, z_cam = rig.pixel_to_camera(u, v, np.full(u.shape, d))
    np.testing.assert_allclose(points[..., 0], -y_cam, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(points[..., 1], -z_cam, rtol=1e-5, atol=1e-6)


def test_opencv_is_written_by_filestorage_and_round_trips_exactly(tmp_path):
    path = tmp_path / "stereo.yml"
    opencv.write(NON_SQUARE, path, width=W, height=H)
    text = path.read_text()
    assert text.startswith("%YAML") and "!!opencv-matrix" in text and "mount_pitch_rad" in text
    back = read_calibration(path)
    assert_fields(NON_SQUARE, back, fields=("fx", "fy", "u0", "v0", "baseline", "tx", "ty", "tz", "pitch", "yaw"))
    assert (back.extra["image_width"], back.extra["image_height"]) == (W, H)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), NON_SQUARE.intrinsic_matrix())
    assert fs.getNode("mount_z_m").real() == 1.22
    fs.release()


# The layout the OpenCV writer produced before (hand-written %YAML:1.0 text): it must still read.
OLD_OPENCV = """%YAML:1.0
---
image_width: 2048
image_height: 1024
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 2262.52, 0.0, 1096.98, 0.0, 2265.3017905988554, 513.137, 0.0, 0.0, 1.0 ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.0, 0.0, 0.0, 0.0, 0.0 ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.209313, 0.0, 0.0 ]
mount_x_m: 1.7
mount_y_m: 0.1
mount_z_m: 1.22
mount_pitch_rad: 0.038
mount_yaw_rad: -0.0195
mount_roll_rad: 0.0
"""


def test_opencv_reads_the_old_layout(tmp_path):
    path = tmp_path / "old.yml"
    path.write_text(OLD_OPENCV)
    assert_fields(NON_SQUARE, read_calibration(path), fields=("fx", "fy", "u0", "v0", "baseline", "pitch", "tz"))


@settings(max_examples=30, deadline=None)
@given(rig=rigs)
def test_opencv_new_layout_round_trips_exactly(rig):
    assert_fields(rig, opencv.loads(opencv.dumps(rig)))


def test_opencv_unknown_intrinsics_still_round_trip():
    rig = StereoRig(baseline=0.5)
    back = opencv.loads(opencv.dumps(rig))
    assert back.baseline == 0.5 and math.isnan(back.fx)


# --- ROS ---------------------------------------------------------------------------------------------------
def test_ros_folder_in_camera_calibration_parsers_layout(tmp_path):
    folder = tmp_path / "ros"
    write_calibration(NON_SQUARE, folder, "ros", width=W, height=H)
    assert sorted(p.name for p in folder.iterdir()) == ["left.yaml", "right.yaml"]
    left = yaml.safe_load((folder / "left.yaml").read_text())
    right = yaml.safe_load((folder / "right.yaml").read_text())
    assert list(left) == ["image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
                          "distortion_coefficients", "rectification_matrix", "projection_matrix"]  # fmt: skip
    for doc, name in ((left, "left"), (right, "right")):
        assert (doc["image_width"], doc["image_height"], doc["camera_name"]) == (W, H, name)
        assert doc["camera_matrix"] == {"rows": 3, "cols": 3, "data": NON_SQUARE.intrinsic_matrix().ravel().tolist()}
        assert doc["distortion_model"] == "plumb_bob"
        assert doc["distortion_coefficients"] == {"rows": 1, "cols": 5, "data": [0.0] * 5}
        assert doc["rectification_matrix"] == {"rows": 3, "cols": 3, "data": np.eye(3).ravel().tolist()}
        assert (doc["projection_matrix"]["rows"], doc["projection_matrix"]["cols"]) == (3, 4)
    pl = np.array(left["projection_matrix"]["data"]).reshape(3, 4)
    pr = np.array(right["projection_matrix"]["data"]).reshape(3, 4)
    np.testing.assert_array_equal(pl, np.hstack([NON_SQUARE.intrinsic_matrix(), np.zeros((3, 1))]))
    assert pr[0, 3] == -NON_SQUARE.fx * NON_SQUARE.baseline and pr[1, 3] == pr[2, 3] == 0.0
    # image_geometry.StereoCameraModel: baseline = -Tx / fx with Tx = P_right[0,3].
    assert -pr[0, 3] / pr[0, 0] == pytest.approx(NON_SQUARE.baseline, rel=1e-15)


@pytest.mark.parametrize("where", ["folder", "left.yaml", "right.yaml", "guessed-folder", "guessed-left.yaml"])
def test_ros_reads_back_from_folder_or_either_file(tmp_path, where):
    folder = tmp_path / "ros"
    ros.write(NON_SQUARE, folder, width=W, height=H)
    name = where.removeprefix("guessed-")
    path = folder if name == "folder" else folder / name
    back = read_calibration(path) if where.startswith("guessed") else read_calibration(path, "ros")
    assert_fields(NON_SQUARE, back, rel=1e-15)
    assert math.isnan(back.pitch)
    assert (back.extra["image_width"], back.extra["image_height"]) == (W, H)


def test_ros_guess_format(tmp_path):
    ros.write(CENTRED, tmp_path / "cal", width=640, height=480)
    assert guess_format(tmp_path / "cal") == "ros"
    assert guess_format(tmp_path / "cal" / "left.yaml") == "ros"
    lone = tmp_path / "camera.yaml"
    lone.write_text(ros.dumps(CENTRED, 640, 480, camera="left"))
    assert guess_format(lone) == "ros"
    single = read_calibration(lone)
    assert single.fx == 700.0 and math.isnan(single.baseline)


def test_ros_one_file_is_a_two_document_stream(tmp_path):
    path = tmp_path / "calib.ros"
    write_calibration(CENTRED, path, "ros", width=640, height=480)
    assert [p.name for p in tmp_path.iterdir()] == ["calib.ros"]
    text = path.read_text()
    assert text == dumps_calibration(CENTRED, "ros", width=640, height=480)
    left, right = yaml.safe_load_all(text)
    assert left["camera_name"] == "left" and right["projection_matrix"]["data"][3] == -210.0
    assert guess_format(path) == "ros"
    assert_fields(CENTRED, read_calibration(path), rel=1e-15)


@settings(max_examples=30, deadline=None)
@given(rig=rigs)
def test_ros_round_trip(rig):
    assert_fields(rig, ros.loads(ros.dumps(rig, 1242, 375)), rel=1e-12)


def test_ros_errors_are_one_line(tmp_path):
    with pytest.raises(StereocalibError, match="width and height") as info:
        ros.dumps(CENTRED)
    one_line(info)
    folder = tmp_path / "half"
    ros.write(CENTRED, folder, width=640, height=480)
    (folder / "right.yaml").unlink()
    with pytest.raises(StereocalibError, match="right.yaml") as info:
        read_calibration(folder, "ros")
    one_line(info)
    bad = tmp_path / "bad.yaml"
    text = ros.dumps(CENTRED, 640, 480).replace("700.0, 0.0, 319.5, -210.0", "701.0, 0.0, 319.5, -210.0", 1)
    bad.write_text(text)
    with pytest.raises(StereocalibError, match="another K") as info:
        read_calibration(bad, "ros")
    one_line(info)
    for text in ("camera_matrix: [1, 2\n", "projection_matrix:\n  data: [1, 2]\n", "- 1\n- 2\n"):
        bad.write_text(text)
        with pytest.raises(StereocalibError) as info:
            read_calibration(bad, "ros")
        assert str(bad) in one_line(info)


# --- Kalibr ------------------------------------------------------------------------------------------------
def test_kalibr_camchain_layout_and_convention(tmp_path):
    path = tmp_path / "camchain.yaml"
    write_calibration(NON_SQUARE, path, "kalibr", width=W, height=H)
    chain = yaml.safe_load(path.read_text())
    assert set(chain) == {"cam0", "cam1"}
    for cam in chain.values():
        assert cam["camera_model"] == "pinhole" and cam["distortion_model"] == "radtan"
        assert cam["intrinsics"] == [NON_SQUARE.fx, NON_SQUARE.fy, NON_SQUARE.u0, NON_SQUARE.v0]
        assert cam["distortion_coeffs"] == [0.0, 0.0, 0.0, 0.0] and cam["resolution"] == [W, H]
    t = np.array(chain["cam1"]["T_cn_cnm1"])
    assert t.shape == (4, 4) and "T_cn_cnm1" not in chain["cam0"]
    np.testing.assert_array_equal(t[:3, :3], np.eye(3))
    np.testing.assert_array_equal(t[:, 3], [-NON_SQUARE.baseline, 0.0, 0.0, 1.0])
    # Kalibr's meaning: p_cam1 = T_cn_cnm1 p_cam0. A point at depth Z seen by both pinhole cameras has
    # disparity u0 - u1 = fx baseline / Z, as the rig says.
    p0 = np.array([0.4, -0.2, 12.0, 1.0])
    p1 = t @ p0
    fu, _, pu, _ = chain["cam1"]["intrinsics"]
    u_left, u_right = fu * p0[0] / p0[2] + pu, fu * p1[0] / p1[2] + pu
    assert u_left - u_right == pytest.approx(NON_SQUARE.fx * NON_SQUARE.baseline / 12.0, rel=1e-12)
    assert guess_format(path) == "kalibr"
    back = read_calibration(path)
    assert_fields(NON_SQUARE, back)
    assert (back.extra["image_width"], back.extra["image_height"]) == (W, H)


@settings(max_examples=30, deadline=None)
@given(rig=rigs)
def test_kalibr_round_trip_exact(rig):
    assert_fields(rig, kalibr.loads(kalibr.dumps(rig, 752, 480)))


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda c: c["cam0"].update(distortion_coeffs=[0.1, 0.0, 0.0, 0.0]), "distortion_coeffs"),
        (lambda c: c["cam1"].update(camera_model="omni"), "camera_model"),
        (lambda c: c["cam1"]["T_cn_cnm1"][0].__setitem__(1, 0.2), "T_cn_cnm1"),
        (lambda c: c["cam1"].update(T_cn_cnm1=[[1, 0], [0, 1]]), "T_cn_cnm1"),
        (lambda c: c["cam0"].update(intrinsics=[1, 2, "x", 4]), "intrinsics"),
        (lambda c: c.pop("cam0"), "cam0"),
    ],
    ids=["distortion", "model", "rotation", "shape", "non-number", "missing"],
)
def test_kalibr_bad_files_are_one_line_errors(tmp_path, change, field):
    chain = kalibr.chain(CENTRED, 640, 480)
    change(chain)
    path = tmp_path / "camchain.yaml"
    path.write_text(yaml.safe_dump(chain))
    with pytest.raises(StereocalibError) as info:
        read_calibration(path, "kalibr")
    message = one_line(info)
    assert str(path) in message and field in message


# --- KITTI -------------------------------------------------------------------------------------------------
def pykitti_read_calib_file(path: Path) -> dict:
    """pykitti.utils.read_calib_file: 'key: numbers' lines; lines that are not numbers are skipped."""
    data = {}
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        key, value = line.split(":", 1)
        try:
            data[key] = np.array([float(x) for x in value.split()])
        except ValueError:
            pass
    return data


def test_kitti_odometry_writes_all_four_projections(tmp_path):
    path = tmp_path / "calib.txt"
    write_calibration(NON_SQUARE, path, "kitti")
    data = pykitti_read_calib_file(path)
    k = NON_SQUARE.intrinsic_matrix()
    p = {i: data[f"P{i}"].reshape(3, 4) for i in range(4)}  # what pykitti's odometry loader reshapes
    for i in range(4):
        np.testing.assert_array_equal(p[i][:, :3], k)
    np.testing.assert_array_equal(p[0][:, 3], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(p[2][:, 3], [0.0, 0.0, 0.0])
    assert p[1][0, 3] == p[3][0, 3] == -NON_SQUARE.fx * NON_SQUARE.baseline
    # pykitti: b = P1[0,3] / P1[0,0] - P0[0,3] / P0[0,0] (negated), the same for the colour pair.
    assert p[0][0, 3] / p[0][0, 0] - p[1][0, 3] / p[1][0, 0] == pytest.approx(NON_SQUARE.baseline, rel=1e-15)
    assert guess_format(path) == "kitti"
    assert_fields(NON_SQUARE, read_calibration(path), rel=1e-15)
    assert_fields(NON_SQUARE, kitti.read(path, cameras=(0, 1)), rel=1e-15)


def test_kitti_offsets_stay_on_the_colour_pair():
    text = "P2: 700 0 300 45 0 700 170 0.2 0 0 1 0.003\nP3: 700 0 300 -339 0 700 170 2.2 0 0 1 0.0027\n"
    rig = kitti.loads(text)
    fields = kitti.parse_fields(kitti.dumps(rig))
    assert [float(x) for x in fields["P2"]][3::4] == [45.0, 0.2, 0.003]
    assert [float(x) for x in fields["P0"]][3::4] == [0.0, 0.0, 0.0]
    assert_fields(rig, kitti.loads(kitti.dumps(rig)), rel=1e-12)


def test_kitti_raw_layout(tmp_path):
    path = tmp_path / "calib_cam_to_cam.txt"
    write_calibration(NON_SQUARE, path, "kitti-raw", width=1242, height=375)
    data = pykitti_read_calib_file(path)
    for i in range(4):
        np.testing.assert_array_equal(data[f"S_rect_0{i}"], [1242.0, 375.0])
        np.testing.assert_array_equal(data[f"R_rect_0{i}"].reshape(3, 3), np.eye(3))
        np.testing.assert_array_equal(data[f"P_rect_0{i}"].reshape(3, 4)[:, :3], NON_SQUARE.intrinsic_matrix())
    assert data["P_rect_03"][3] == -NON_SQUARE.fx * NON_SQUARE.baseline
    assert guess_format(path) == "kitti-raw"
    back = read_calibration(path)
    assert_fields(NON_SQUARE, back, rel=1e-15)
    assert (back.extra["image_width"], back.extra["image_height"]) == (1242, 375)
    assert path.read_text() == kitti.dumps(NON_SQUARE, style="raw", width=1242, height=375)
    assert dumps_calibration(back, "kitti-raw") == path.read_text()


# --- COLMAP ------------------------------------------------------------------------------------------------
def check_colmap_rig_config(config: list, rig: StereoRig) -> None:
    """The rules of COLMAP's ReadRigConfig (src/colmap/scene/rig.cc) and our pose."""
    assert isinstance(config, list) and len(config) == 1
    cameras = config[0]["cameras"]
    assert all(isinstance(c["image_prefix"], str) for c in cameras)
    refs = [c for c in cameras if c.get("ref_sensor") is True]
    assert len(refs) == 1 and "cam_from_rig_rotation" not in refs[0] and "cam_from_rig_translation" not in refs[0]
    right = next(c for c in cameras if not c.get("ref_sensor"))
    assert right["cam_from_rig_rotation"] == [1.0, 0.0, 0.0, 0.0]
    assert right["cam_from_rig_translation"] == [-rig.baseline, 0.0, 0.0]
    for c in cameras:
        assert c["camera_model_name"] == "PINHOLE"
        assert c["camera_params"] == [rig.fx, rig.fy, rig.u0 + 0.5, rig.v0 + 0.5]


def test_colmap_folder_gets_cameras_and_rig_config(tmp_path):
    folder = tmp_path / "sparse"
    folder.mkdir()
    write_calibration(NON_SQUARE, folder, "colmap", width=W, height=H)
    assert sorted(p.name for p in folder.iterdir()) == ["cameras.txt", "rig_config.json"]
    assert (folder / "cameras.txt").read_text() == colmap.dumps(NON_SQUARE, width=W, height=H)
    config = json.loads((folder / "rig_config.json").read_text())
    check_colmap_rig_config(config, NON_SQUARE)
    assert [c["image_prefix"] for c in config[0]["cameras"]] == ["left/", "right/"]
    assert guess_format(folder) == "colmap"
    back = read_calibration(folder)
    assert_fields(NON_SQUARE, back, rel=1e-15)
    # cameras.txt alone keeps working, without a baseline
    alone = read_calibration(folder / "cameras.txt")
    assert math.isnan(alone.baseline) and alone.fx == NON_SQUARE.fx


def test_colmap_rig_config_option_and_default(tmp_path):
    path = tmp_path / "cameras.txt"
    write_calibration(CENTRED, path, "colmap", width=640, height=480)
    assert [p.name for p in tmp_path.iterdir()] == ["cameras.txt"]
    write_calibration(CENTRED, path, "colmap", width=640, height=480, rig_config=True, image_prefixes=("l/", "r/"))
    config = json.loads((tmp_path / "rig_config.json").read_text())
    check_colmap_rig_config(config, CENTRED)
    assert colmap.read(path, rig_config=tmp_path / "rig_config.json").baseline == 0.3
    with pytest.raises(StereocalibError, match="baseline") as info:
        colmap.write(CENTRED.replace(baseline=math.nan), path, width=640, height=480, rig_config=True)
    one_line(info)


def test_colmap_cameras_read_by_pycolmap(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    folder = tmp_path / "model"
    folder.mkdir()
    colmap.write(CENTRED, folder, width=640, height=480)
    for name in ("images.txt", "points3D.txt"):
        (folder / name).write_text("")
    reconstruction = pycolmap.Reconstruction(str(folder))
    camera = reconstruction.cameras[1]
    assert (camera.width, camera.height) == (640, 480)
    np.testing.assert_allclose(camera.params, [700.0, 700.0, 320.0, 240.0])


# --- every writer: bad output paths, and read_calibration reads every format -------------------------------
@pytest.mark.parametrize("format", FORMATS)
def test_every_format_reads_back_through_read_calibration(tmp_path, format):
    path = tmp_path / f"calibration.{format}"
    write_calibration(SQUARE, path, format, width=W, height=H)
    back = read_calibration(path)  # what --calib FILE does: the format is guessed
    assert guess_format(path) == format
    assert_fields(SQUARE, back, fields=("fx", "fy", "u0", "v0"), rel=1e-15)
    if format != "colmap":
        assert back.baseline == pytest.approx(SQUARE.baseline, rel=1e-12)
    assert dumps_calibration(back, format, width=W, height=H)  # what predict --format prints


@pytest.mark.parametrize("format", FORMATS)
def test_every_writer_refuses_a_parent_that_is_a_file(tmp_path, format):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    with pytest.raises(StereocalibError, match="blocker") as info:
        write_calibration(SQUARE, blocker / "calib.txt", format, width=W, height=H)
    one_line(info)


@pytest.mark.parametrize("format", [f for f in FORMATS if f not in ("ros", "colmap")])
def test_file_writers_refuse_a_folder(tmp_path, format):
    with pytest.raises(StereocalibError, match="folder") as info:
        write_calibration(SQUARE, tmp_path, format, width=W, height=H)
    one_line(info)


@pytest.mark.parametrize("format", FORMATS)
def test_every_writer_reports_an_unwritable_place_in_one_line(format):
    path = Path("/proc/stereocalib-no-such-folder/calib.txt")  # cannot be created, even by root
    with pytest.raises(StereocalibError, match="stereocalib-no-such-folder") as info:
        write_calibration(SQUARE, path, format, width=W, height=H)
    one_line(info)


@pytest.mark.parametrize("module", [opencv, kitti, colmap, ros, kalibr], ids=lambda m: m.__name__.rsplit(".")[-1])
def test_module_writers_report_unwritable_places_too(module):
    with pytest.raises(StereocalibError, match="cannot write") as info:
        module.write(SQUARE, Path("/proc/stereocalib-no-such-folder/calib.txt"), width=W, height=H)
    one_line(info)


def test_pykitti_reads_our_odometry_calib(tmp_path):
    """pykitti (what KITTI users load calib.txt with) reads the P0..P3 + Tr file: K, both baselines, Tr."""
    pykitti = pytest.importorskip("pykitti")
    from stereocalib.io import kitti

    rig = StereoRig(fx=718.856, fy=718.856, u0=607.19, v0=185.22, baseline=0.5372, tx=1.1, ty=0.3, tz=1.65,
                    pitch=0.02, yaw=0.0, roll=0.0)  # fmt: skip
    sequence = tmp_path / "sequences" / "00"
    sequence.mkdir(parents=True)
    kitti.write(rig, sequence / "calib.txt")
    (sequence / "times.txt").write_text("0.0\n")
    calib = pykitti.odometry(str(tmp_path), "00").calib
    assert np.allclose(calib.K_cam0, rig.intrinsic_matrix()) and np.allclose(calib.K_cam2, rig.intrinsic_matrix())
    assert calib.b_gray == pytest.approx(rig.baseline) and calib.b_rgb == pytest.approx(rig.baseline)
    assert np.allclose(calib.T_cam0_velo[:3], kitti.cam0_from_vehicle(rig))
