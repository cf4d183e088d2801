"""Pictures: the horizon line against the closed form, the overlay's content, the PLY cloud's frame and bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereocalib import viz
from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.core.camera import StereoRig
from stereocalib.core.images import read_rgb
from stereocalib.inference.calibration import Calibration
from stereocalib.io import cityscapes


def test_horizon_line_is_the_closed_form_for_a_level_camera():
    # Roll 0: the horizon is the row v0 - fy tan(pitch) (pitch > 0 tilts the axis down, so the horizon rises).
    rig = StereoRig(fx=500, fy=520, u0=320, v0=180, baseline=0.5, tx=0, ty=0, tz=1.5, pitch=0.05, yaw=0.02, roll=0.0)
    (u_left, v_left), (u_right, v_right) = viz.horizon_line(rig, 640)
    expected = 180 - 520 * math.tan(0.05)
    assert (u_left, u_right) == (0, 639) and v_left == v_right == round(expected)
    tilted = viz.horizon_line(rig.replace(roll=0.1), 640)
    assert tilted[0][1] != tilted[1][1]  # a rolled camera sees a sloping horizon


@pytest.fixture(scope="module")
def example():
    files = example_files()
    truth = cityscapes.read(files["camera"])
    result = Calibration(truth, sigma=dict.fromkeys(truth.to_dict(), 0.01), image_size=(448, 224))
    return read_rgb(files["left"]), read_rgb(files["right"]), truth, result


def test_overlay_draws_ground_inliers_horizon_and_inset(example):
    left, right, truth, result = example
    image = viz.overlay(left, right, result)
    assert image.shape == left.shape and image.dtype == np.uint8
    greenish = (image[..., 1].astype(int) - left[..., 1].astype(int)) > 20
    assert greenish[left.shape[0] // 2 :].mean() > 0.1  # the ground in the lower half is marked
    row = round(truth.v0 - truth.fy * math.tan(truth.pitch))
    assert (image[row - 3 : row + 4, 150:300, 0] > 200).any()  # the red horizon near its closed-form row


def test_point_cloud_lies_in_the_vehicle_frame_and_round_trips(example, tmp_path):
    left, right, truth, _ = example
    points, colours = viz.point_cloud(left, right, truth)
    assert len(points) > 1000 and colours.shape == (len(points), 3)
    ground = points[np.abs(points[:, 2]) < 0.1]
    assert len(ground) > 0.2 * len(points) and np.median(ground[:, 0]) > 3  # ground ahead of the camera, Z ~ 0
    viz.write_ply(tmp_path / "c.ply", points, colours)
    back, back_colours = viz.read_ply(tmp_path / "c.ply")
    assert np.array_equal(back, points) and np.array_equal(back_colours, colours)
    header = (tmp_path / "c.ply").read_bytes()[:200].decode("ascii", "replace")
    assert header.startswith("ply\nformat binary_little_endian 1.0") and f"element vertex {len(points)}" in header


def test_predict_viz_and_cloud_write_their_files(tmp_path, capsys):
    files = example_files()
    png, ply = tmp_path / "o.png", tmp_path / "c.ply"
    assert main(["predict", files["left"], files["right"], "--json", "--viz", str(png), "--cloud", str(ply)]) == 0
    assert read_rgb(png).shape == (224, 448, 3) and ply.stat().st_size > 1000
    assert main(["predict", files["left"], files["right"], "--viz", str(tmp_path)]) == 2  # a folder: one line
    assert "is a folder" in capsys.readouterr().err


def test_plyfile_reads_the_cloud(example, tmp_path):
    """plyfile (a standard PLY reader, as Open3D and MeshLab are) reads our binary cloud."""
    plyfile = pytest.importorskip("plyfile")
    left, right, truth, _ = example
    points, colours = viz.point_cloud(left, right, truth)
    viz.write_ply(tmp_path / "c.ply", points, colours)
    vertex = plyfile.PlyData.read(str(tmp_path / "c.ply"))["vertex"]
    assert vertex.count == len(points)
    assert np.array_equal(np.stack([vertex["x"], vertex["y"], vertex["z"]], 1), points)
    assert np.array_equal(np.stack([vertex["red"], vertex["green"], vertex["blue"]], 1), colours)
