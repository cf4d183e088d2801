"""The real-dataset loaders on tiny fixtures in the exact published layouts (tests/fixtures_real.py)."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import stereocalib.datasets as datasets
from fixtures_real import (
    CITYSCAPES_CAMERA,
    KITTI_ROAD_CALIB,
    TDCB_CAMERA,
    image,
    make_cityscapes,
    make_cvgl,
    make_kitti_2015,
    make_kitti_odometry,
    make_kitti_raw,
    make_middlebury_2021,
    make_middlebury_q,
    make_tsinghua_daimler,
    write_pfm,
    write_png,
)
from stereocalib.core.camera import StereoRig
from stereocalib.datasets.base import reference_pixel
from stereocalib.datasets.middlebury import read_pfm
from stereocalib.datasets.sample import collate
from stereocalib.errors import StereocalibError
from stereocalib.synth.warp import synthesize_right

REAL_KINDS = tuple(k for k in datasets.KINDS if k != "synthetic")


def one_line_error(fn, *needles: str) -> str:
    """Run ``fn``; it must raise a one-line StereocalibError containing every needle."""
    with pytest.raises(StereocalibError) as info:
        fn()
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message


def assert_rig(rig: StereoRig, **expected: float) -> None:
    for name, value in expected.items():
        got = getattr(rig, name)
        if math.isnan(value):
            assert math.isnan(got), f"{name} = {got}, expected NaN"
        else:
            assert got == pytest.approx(value, rel=1e-9, abs=1e-12), name


def assert_images(sample: dict, h: int, w: int) -> None:
    for key in ("left", "right"):
        x = sample[key]
        assert x.dtype == torch.float32 and tuple(x.shape) == (3, h, w)
        assert 0.0 <= float(x.min()) and float(x.max()) <= 1.0


NO_POSE = {k: math.nan for k in ("tx", "ty", "tz", "pitch", "yaw", "roll")}


# --- open() --------------------------------------------------------------------------------------------------
def test_kinds_are_the_published_list():
    assert datasets.KINDS == (
        "synthetic",
        "cvgl",
        "cityscapes",
        "tsinghua-daimler",
        "kitti-raw",
        "kitti-2015",
        "kitti-odometry",
        "middlebury",
    )


def test_unknown_kind_and_option_are_one_line_errors(tmp_path):
    one_line_error(lambda: datasets.open("carla", tmp_path), "carla", "kitti-2015")
    make_kitti_odometry(tmp_path)
    one_line_error(lambda: datasets.open("kitti-odometry", tmp_path, colour=True), "colour", "cameras")


@pytest.mark.parametrize("kind", REAL_KINDS)
def test_wrong_root_names_the_path(tmp_path, kind):
    one_line_error(lambda: datasets.open(kind, tmp_path / "nowhere"), str(tmp_path / "nowhere"))
    one_line_error(lambda: datasets.open(kind, tmp_path), str(tmp_path))  # empty folder: nothing of the layout


def test_synthetic_kind_delegates_to_the_synthetic_dataset(tmp_path):
    from stereocalib.datasets.synthetic import SyntheticDataset

    assert datasets.dataset_class("synthetic") is SyntheticDataset


# --- CVGL ----------------------------------------------------------------------------------------------------
def test_cvgl_maps_labels_as_the_paper(tmp_path):
    fx = make_cvgl(tmp_path)
    ds = datasets.open("cvgl", tmp_path)
    assert len(ds) == 6
    by_episode = {}
    for i in range(len(ds)):
        s = ds[i]
        assert_images(s, 112, 112)
        assert s["disparity"] is None
        by_episode[(s["meta"]["town"], s["meta"]["episode"])] = s["rig"]
    for key, p in fx["episodes"].items():
        rig = by_episode[key]
        f = 112 / (2 * math.tan(math.radians(p["fov"]) / 2))
        assert_rig(
            rig,
            fx=f,
            fy=f,
            u0=56.0,
            v0=56.0,
            baseline=p["x"],
            tx=p["x"],
            ty=p["y"],
            tz=p["z"],
            pitch=math.radians(p["pitch"]),
            yaw=math.radians(p["yaw"]),
            roll=math.radians(p["roll"]),
        )
    # The paper's dataset table: fx from 15.005 (fov 150) to 120.092 (fov 50) on 112-px images.
    assert by_episode[("Town1", "episode_000")].fx == pytest.approx(15.005, abs=1e-3)
    assert by_episode[("Town1", "episode_001")].fx == pytest.approx(120.092, abs=1e-3)


def test_cvgl_splits_are_towns_and_a_town_folder_is_a_root(tmp_path):
    make_cvgl(tmp_path)
    assert len(datasets.open("cvgl", tmp_path, split="Town2")) == 2
    town = datasets.open("cvgl", tmp_path / "Town1")
    assert [town[i]["meta"]["id"] for i in range(len(town))][0] == "Town1/episode_000/00000"
    one_line_error(lambda: datasets.open("cvgl", tmp_path, split="Town3"), "Town3", "Town1, Town2")
    one_line_error(lambda: datasets.open("cvgl", tmp_path, synth_right=True), "synth_right")


def test_cvgl_broken_params_and_missing_right_image(tmp_path):
    make_cvgl(tmp_path)
    params = tmp_path / "Town2" / "episode_000" / "params.txt"
    params.write_text(params.read_text().replace("fov: 90\n", ""))
    one_line_error(lambda: datasets.open("cvgl", tmp_path), str(params), "fov")
    params.write_text("fov: wide\n")
    one_line_error(lambda: datasets.open("cvgl", tmp_path), str(params), "fov", "not a number")
    make_cvgl(tmp_path)
    (tmp_path / "Town1" / "episode_001" / "RightRGB_00001.png").unlink()
    one_line_error(lambda: datasets.open("cvgl", tmp_path), "2 left images", "1 right images", "'00001'")


# --- Cityscapes ----------------------------------------------------------------------------------------------
def test_cityscapes_rig_disparity_and_meta(tmp_path):
    fx = make_cityscapes(tmp_path)
    ds = datasets.open("cityscapes", tmp_path, split="train")
    assert len(ds) == 2
    s = ds[0]
    assert_images(s, 16, 32)
    e, i = CITYSCAPES_CAMERA["extrinsic"], CITYSCAPES_CAMERA["intrinsic"]
    assert_rig(
        s["rig"],
        fx=i["fx"],
        fy=i["fy"],
        u0=i["u0"],
        v0=i["v0"],
        baseline=e["baseline"],
        tx=e["x"],
        ty=e["y"],
        tz=e["z"],
        pitch=e["pitch"],
        yaw=e["yaw"],
        roll=e["roll"],
    )
    d = s["disparity"].numpy()
    np.testing.assert_array_equal(np.isnan(d), np.isnan(fx["disparity"]))
    np.testing.assert_allclose(d[~np.isnan(d)], fx["disparity"][~np.isnan(d)], rtol=0, atol=1e-6)
    m = s["meta"]
    assert (m["id"], m["city"], m["sequence"], m["frame"], m["split"]) == (
        "train/aachen/aachen_000000_000019",
        "aachen",
        "000000",
        "000019",
        "train",
    )
    assert m["left"].endswith("leftImg8bit/train/aachen/aachen_000000_000019_leftImg8bit.png")
    assert m["calib"].endswith("camera/train/aachen/aachen_000000_000019_camera.json")
    # The reference pixel has a valid disparity and the target carries it.
    u, v = (int(x) for x in s["ref"])
    assert s["target"][5] == pytest.approx(d[v, u])
    # split=None: every split present.
    make_cityscapes(tmp_path, split="val", city="frankfurt")
    assert len(datasets.open("cityscapes", tmp_path)) == 4


def test_cityscapes_batches_with_collate(tmp_path):
    make_cityscapes(tmp_path)
    batch = next(iter(DataLoader(datasets.open("cityscapes", tmp_path), batch_size=2, collate_fn=collate)))
    assert tuple(batch["left"].shape) == (2, 3, 16, 32) and tuple(batch["disparity"].shape) == (2, 16, 32)
    assert len(batch["rig"]) == 2 and batch["meta"][1]["frame"] == "000019"


def test_cityscapes_synth_right_is_the_warped_left(tmp_path):
    make_cityscapes(tmp_path)
    stored = datasets.open("cityscapes", tmp_path)[0]
    s = datasets.open("cityscapes", tmp_path, synth_right=True)[0]
    expected, _ = synthesize_right(s["left"], s["disparity"])
    torch.testing.assert_close(s["right"], expected)
    assert not torch.equal(s["right"], stored["right"]) and s["meta"]["synth_right"] and s["meta"]["right"] is None
    # Rectified geometry: left pixel (u, v) with integer disparity d lands at (u - d, v).
    d = s["disparity"]
    v, u = 12, 20
    assert float(d[v, u]) == 7.0
    torch.testing.assert_close(s["right"][:, v, u - 7], s["left"][:, v, u])


def test_cityscapes_layout_errors(tmp_path):
    make_cityscapes(tmp_path)
    one_line_error(lambda: datasets.open("cityscapes", tmp_path, split="test"), "leftImg8bit/test")
    right = tmp_path / "rightImg8bit" / "train" / "aachen" / "aachen_000001_000019_rightImg8bit.png"
    right.unlink()
    one_line_error(lambda: datasets.open("cityscapes", tmp_path), "2 left images", "1 rightImg8bit files")
    shutil.rmtree(tmp_path / "rightImg8bit")
    one_line_error(lambda: datasets.open("cityscapes", tmp_path), "synth_right=True")
    assert len(datasets.open("cityscapes", tmp_path, synth_right=True)) == 2
    camera = tmp_path / "camera" / "train" / "aachen" / "aachen_000000_000019_camera.json"
    camera.write_text("{not json")
    ds = datasets.open("cityscapes", tmp_path, synth_right=True)
    one_line_error(lambda: ds[0], str(camera), "not valid JSON")
    shutil.rmtree(tmp_path / "camera")
    one_line_error(lambda: datasets.open("cityscapes", tmp_path, synth_right=True), "camera/train", "camera_")


def test_disparity_png_must_be_16_bit(tmp_path):
    make_cityscapes(tmp_path)
    disp = tmp_path / "disparity" / "train" / "aachen" / "aachen_000000_000019_disparity.png"
    write_png(disp, np.zeros((16, 32), dtype=np.uint8))
    one_line_error(lambda: datasets.open("cityscapes", tmp_path)[0], str(disp), "16-bit")


# --- Tsinghua-Daimler ----------------------------------------------------------------------------------------
def test_tsinghua_daimler_rig_and_synthesised_right(tmp_path):
    fx = make_tsinghua_daimler(tmp_path)
    ds = datasets.open("tsinghua-daimler", tmp_path, split="test")
    assert len(ds) == 2 and ds.synth_right  # no right images are published: the paper's protocol
    s = ds[1]
    assert_images(s, 16, 32)
    e, i = TDCB_CAMERA["extrinsic"], TDCB_CAMERA["intrinsic"]
    assert_rig(
        s["rig"],
        fx=i["fx"],
        fy=i["fy"],
        u0=i["u0"],
        v0=i["v0"],
        baseline=e["baseline"],
        tx=e["x"],
        ty=e["y"],
        tz=e["z"],
        pitch=e["pitch"],
        yaw=math.nan,
        roll=math.nan,
    )
    expected, _ = synthesize_right(s["left"], s["disparity"])
    torch.testing.assert_close(s["right"], expected)
    d = s["disparity"].numpy()
    np.testing.assert_allclose(d[~np.isnan(d)], fx["disparity"][~np.isnan(fx["disparity"])], atol=1e-6)
    assert (s["meta"]["city"], s["meta"]["sequence"], s["meta"]["frame"]) == (
        "tsinghuaDaimlerDataset",
        "2015-03-24_041424",
        "000028661",
    )
    one_line_error(lambda: datasets.open("tsinghua-daimler", tmp_path, split="val"), "'val'", "valid")
    one_line_error(lambda: datasets.open("tsinghua-daimler", tmp_path, synth_right=False), "no right image")


def test_tsinghua_daimler_keeps_yaw_roll_when_given(tmp_path):
    make_tsinghua_daimler(tmp_path)
    for camera in (tmp_path / "camera").rglob("*_camera.json"):
        data = json.loads(camera.read_text())
        data["extrinsic"].update(yaw=0.01, roll=-0.002)
        camera.write_text(json.dumps(data))
    rig = datasets.open("tsinghua-daimler", tmp_path)[0]["rig"]
    assert (rig.yaw, rig.roll) == (0.01, -0.002)


# --- KITTI ---------------------------------------------------------------------------------------------------
def test_kitti_raw_rig_from_calib_cam_to_cam(tmp_path):
    fx = make_kitti_raw(tmp_path)
    for root in (tmp_path, fx["date"], fx["drive"]):
        ds = datasets.open("kitti-raw", root)
        assert len(ds) == 2
    s = ds[1]
    assert_images(s, 8, 24)
    assert_rig(s["rig"], fx=fx["fx"], fy=fx["fy"], u0=fx["u0"], v0=fx["v0"], baseline=fx["baseline"], **NO_POSE)
    assert s["rig"].baseline == pytest.approx(0.5327, abs=1e-4) and s["disparity"] is None
    assert s["meta"]["id"] == "2011_09_26_drive_0001_sync/0000000001"
    assert s["meta"]["left"].endswith("2011_09_26_drive_0001_sync/image_02/data/0000000001.png")
    grey = datasets.open("kitti-raw", tmp_path, cameras=(0, 1))[0]
    assert grey["rig"].baseline == pytest.approx(fx["baseline_grey"]) and "image_00" in grey["meta"]["left"]


def test_kitti_raw_errors(tmp_path):
    fx = make_kitti_raw(tmp_path)
    (fx["drive"] / "image_03" / "data" / "0000000000.png").unlink()
    one_line_error(lambda: datasets.open("kitti-raw", tmp_path), "2 left images", "1 right images")
    calib = fx["date"] / "calib_cam_to_cam.txt"
    calib.write_text(calib.read_text().replace("P_rect_03", "P_rect_3 x"))
    one_line_error(lambda: datasets.open("kitti-raw", tmp_path), str(calib))
    one_line_error(lambda: datasets.open("kitti-raw", tmp_path, cameras=(1, 2)), "(2, 3)")


def test_kitti_2015_frames_disparity_and_splits(tmp_path):
    fx = make_kitti_2015(tmp_path)
    train = datasets.open("kitti-2015", tmp_path, split="training")
    assert [train[i]["meta"]["id"] for i in range(len(train))] == ["training/000000_10", "training/000001_10"]
    s = train[0]
    assert_images(s, 8, 24)
    assert_rig(s["rig"], fx=fx["fx"], fy=fx["fy"], u0=fx["u0"], v0=fx["v0"], baseline=fx["baseline"], **NO_POSE)
    d, want = s["disparity"].numpy(), fx["disparity"]
    np.testing.assert_array_equal(np.isnan(d), np.isnan(want))  # p = 0 is invalid
    np.testing.assert_allclose(d[~np.isnan(d)], want[~np.isnan(want)], atol=1e-6)  # d = p / 256
    assert s["meta"]["calib"].endswith("training/calib_cam_to_cam/000000.txt")
    test = datasets.open("kitti-2015", tmp_path, split="testing")
    assert len(test) == 1 and test[0]["disparity"] is None
    assert len(datasets.open("kitti-2015", tmp_path)) == 3
    assert len(datasets.open("kitti-2015", tmp_path / "training", synth_right=True)) == 2
    one_line_error(lambda: datasets.open("kitti-2015", tmp_path, synth_right=True), "testing", "synth_right")


def test_kitti_2015_missing_calibration(tmp_path):
    make_kitti_2015(tmp_path)
    (tmp_path / "training" / "calib_cam_to_cam" / "000001.txt").unlink()
    one_line_error(lambda: datasets.open("kitti-2015", tmp_path, split="training"), "000001.txt")
    shutil.rmtree(tmp_path / "training" / "calib_cam_to_cam")
    one_line_error(lambda: datasets.open("kitti-2015", tmp_path), "calib_cam_to_cam", "data_scene_flow_calib")


def test_kitti_odometry_roots_and_rig(tmp_path):
    fx = make_kitti_odometry(tmp_path)
    for root in (tmp_path, tmp_path / "sequences", fx["sequence"]):
        assert len(datasets.open("kitti-odometry", root)) == 3
    s = datasets.open("kitti-odometry", tmp_path)[2]
    assert_rig(s["rig"], fx=fx["fx"], fy=fx["fy"], u0=fx["u0"], v0=fx["v0"], baseline=fx["baseline"], **NO_POSE)
    assert s["meta"]["id"] == "00/000002" and s["meta"]["sequence"] == "00"
    grey = datasets.open("kitti-odometry", tmp_path, cameras=(0, 1))[0]["rig"]
    assert grey.baseline == pytest.approx(fx["baseline_grey"])


def test_kitti_road_calib_gives_height_pitch_roll(tmp_path):
    make_kitti_odometry(tmp_path, calib=KITTI_ROAD_CALIB)
    rig = datasets.open("kitti-odometry", tmp_path)[0]["rig"]
    assert 1.4 < rig.tz < 1.8 and abs(rig.pitch) < math.radians(3) and abs(rig.roll) < math.radians(3)
    assert all(math.isnan(getattr(rig, k)) for k in ("tx", "ty", "yaw"))
    # Road-surface points (y_road = 0) projected by the road devkit's x = P2 R0_rect Tr_cam_to_road^-1 X lie at
    # Z = 0 when back-projected with our rig and disparity fx * b / depth.
    rows = {line.split(":")[0]: np.array(line.split()[1:], dtype=float) for line in KITTI_ROAD_CALIB.splitlines()}
    p2, r0 = rows["P2"].reshape(3, 4), np.eye(4)
    r0[:3, :3] = rows["R0_rect"].reshape(3, 3)
    tr = np.vstack([rows["Tr_cam_to_road"].reshape(3, 4), [0, 0, 0, 1]])
    road = np.array([[x, 0.0, z, 1.0] for x in (-4.0, 0.0, 3.0) for z in (6.0, 15.0, 40.0)])
    uvs = (p2 @ r0 @ np.linalg.inv(tr) @ road.T).T
    u, v, depth = uvs[:, 0] / uvs[:, 2], uvs[:, 1] / uvs[:, 2], uvs[:, 2]
    _, _, z = rig.pixel_to_vehicle(u, v, rig.fx * rig.baseline / depth)
    np.testing.assert_allclose(z, 0.0, atol=1e-6)  # the files' rotations are orthonormal to ~1e-7


# --- Middlebury ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("little_endian", [True, False])
def test_pfm_reader_endianness_and_row_order(tmp_path, little_endian):
    data = np.arange(12, dtype=np.float32).reshape(3, 4)
    data[0, 0] = np.inf
    out = read_pfm(write_pfm(tmp_path / "d.pfm", data, little_endian))
    np.testing.assert_array_equal(out, data)  # top row first again
    (tmp_path / "bad.pfm").write_bytes(b"P6\n4 3\n255\n")
    one_line_error(lambda: read_pfm(tmp_path / "bad.pfm"), "bad.pfm", "PFM")
    (tmp_path / "short.pfm").write_bytes(b"Pf\n4 3\n-1.0\n" + b"\0" * 8)
    one_line_error(lambda: read_pfm(tmp_path / "short.pfm"), "truncated")


def test_middlebury_q_rig_and_disparity_plus_doffs(tmp_path):
    fx = make_middlebury_q(tmp_path)
    ds = datasets.open("middlebury", fx["root"])
    assert len(ds) == 1
    s = ds[0]
    assert_images(s, 497, 741)
    assert_rig(s["rig"], fx=fx["fx"], fy=fx["fx"], u0=fx["u0"], v0=fx["v0"], baseline=fx["baseline"], **NO_POSE)
    d = s["disparity"].numpy()
    assert np.isnan(d[:5]).all()  # inf in the file = unknown
    np.testing.assert_allclose(d[5:], fx["raw"][5:] + fx["doffs"], rtol=1e-6)
    # Our convention: depth = fx * baseline / disparity equals Middlebury's baseline * f / (d + doffs).
    depth_mm = 193.001 * 999.421 / (fx["raw"][100, 200] + 32.778)
    assert s["rig"].fx * s["rig"].baseline / d[100, 200] == pytest.approx(depth_mm / 1000, rel=1e-6)
    assert s["meta"]["doffs"] == 32.778 and s["meta"]["scene"] == "Motorcycle"


def test_middlebury_2021_principal_point_outside_the_image(tmp_path):
    fx = make_middlebury_2021(tmp_path)
    s = datasets.open("middlebury", fx["root"])[0]  # root = the scene folder itself
    assert_images(s, 1080, 1920)
    assert_rig(s["rig"], fx=fx["fx"], fy=fx["fx"], u0=fx["u0"], v0=fx["v0"], baseline=fx["baseline"], **NO_POSE)
    assert s["rig"].u0 < 0
    d = s["disparity"].numpy()
    np.testing.assert_allclose(d[:, 3], fx["raw"][:, 3], rtol=1e-6)  # big-endian, rows top to bottom
    assert np.isnan(d[:, :3]).all()


def test_middlebury_errors(tmp_path):
    fx = make_middlebury_q(tmp_path)
    calib = fx["scene"] / "calib.txt"
    calib.write_text(calib.read_text().replace("width=741", "width=2964"))
    one_line_error(lambda: datasets.open("middlebury", fx["root"])[0], str(calib), "2964x497", "741x497")
    calib.write_text(calib.read_text().replace("cam0=[999.421 0 294.182;", "cam0=[999.421 0;"))
    one_line_error(lambda: datasets.open("middlebury", fx["root"]), str(calib), "cam0")
    calib.write_text("doffs=1\n")
    one_line_error(lambda: datasets.open("middlebury", fx["root"]), str(calib), "cam0", "baseline")
    make_middlebury_q(tmp_path)
    (fx["scene"] / "im1.png").unlink()
    one_line_error(lambda: datasets.open("middlebury", fx["root"]), "im1.png")


def test_middlebury_motorcycle_from_scikit_image():
    pytest.importorskip("skimage")
    from skimage.data import stereo_motorcycle

    left, right, raw = stereo_motorcycle()
    s = datasets.middlebury_motorcycle()
    assert_images(s, 500, 741)
    assert_rig(s["rig"], fx=994.978, fy=994.978, u0=311.193, v0=254.877, baseline=0.193001, **NO_POSE)
    d = s["disparity"].numpy()
    np.testing.assert_array_equal(np.isnan(d), ~np.isfinite(raw))  # skimage marks unknown with inf
    np.testing.assert_allclose(d[np.isfinite(raw)], raw[np.isfinite(raw)] + 31.086, rtol=1e-6)
    # The published images: left (u, v) matches right (u - (d - doffs), v), far better than (u - d, v).
    gl, gr = left.astype(float).mean(2), right.astype(float).mean(2)
    v, u = np.nonzero(np.isfinite(d))

    def error(shift: np.ndarray) -> float:
        ur = np.round(u - shift).astype(int)
        ok = (ur >= 0) & (ur < 741)
        return float(np.abs(gl[v[ok], u[ok]] - gr[v[ok], ur[ok]]).mean())

    assert error(d[v, u] - 31.086) < 0.5 * error(d[v, u])
    assert error(d[v, u] - 31.086) < 12.0
    synth = datasets.middlebury_motorcycle(synth_right=True)
    assert not torch.equal(synth["right"], s["right"]) and synth["meta"]["synth_right"]


# --- the reference pixel -------------------------------------------------------------------------------------
def test_reference_pixel_lies_on_the_ground():
    e, i = CITYSCAPES_CAMERA["extrinsic"], CITYSCAPES_CAMERA["intrinsic"]
    rig = StereoRig(
        fx=i["fx"],
        fy=i["fy"],
        u0=i["u0"],
        v0=i["v0"],
        baseline=e["baseline"],
        tx=e["x"],
        ty=e["y"],
        tz=e["z"],
        pitch=e["pitch"],
        yaw=e["yaw"],
        roll=e["roll"],
    ).resized((2048, 1024), (128, 64))
    v, u = np.mgrid[0:64, 0:128].astype(float)
    # Disparity of the ground plane Z = 0 along each pixel's ray, then a wall where the search starts.
    ray = np.stack([np.ones_like(u), -(u - rig.u0) / rig.fx, (rig.v0 - v) / rig.fy], axis=-1) @ rig.rotation().T
    depth = np.where(ray[..., 2] < 0, -rig.tz / np.minimum(ray[..., 2], -1e-9), np.nan)
    disparity = (rig.fx * rig.baseline / depth).astype(np.float32)
    disparity[40:56, 50:78] = 6.0  # 4.9 m away: 0.2 m or more above the ground
    ur, vr, dr = reference_pixel(rig, disparity)
    assert not (50 <= ur < 78 and 40 <= vr < 56)
    assert abs(float(rig.pixel_to_vehicle(ur, vr, dr)[2])) < 0.15
    assert dr == disparity[int(vr), int(ur)]
    # Without a known mount, the nearest valid pixel to (centre column, 3/4 height): on the wall.
    ur, vr, _ = reference_pixel(rig.replace(pitch=math.nan), disparity)
    assert (ur, vr) in {(63.0, 47.0), (64.0, 47.0)}
    assert all(math.isnan(x) for x in reference_pixel(rig, None))
    assert all(math.isnan(x) for x in reference_pixel(rig, np.full((4, 4), np.nan, dtype=np.float32)))


def test_image_loader_reads_grey_and_16_bit(tmp_path):
    from stereocalib.datasets.base import load_image

    grey = load_image(write_png(tmp_path / "g.png", image(4, 6)[..., 0]))
    assert tuple(grey.shape) == (3, 4, 6) and torch.equal(grey[0], grey[2])
    deep = load_image(write_png(tmp_path / "d.png", np.full((4, 6), 65535, dtype=np.uint16)))
    assert float(deep.min()) == 1.0
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    one_line_error(lambda: load_image(tmp_path / "broken.png"), "broken.png", "cannot read")
