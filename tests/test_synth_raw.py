"""Raw presets: each camera ray-cast through its own lens, and the truth file checked with OpenCV alone."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from stereocalib.cli import main
from stereocalib.core.lens import RawRig
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.errors import StereocalibError
from stereocalib.io import opencv
from stereocalib.refine.essential import row_offsets
from stereocalib.synth.presets import get_preset, sample_rig
from stereocalib.synth.raycast import View
from stereocalib.synth.render import frame_cameras, render_samples
from stereocalib.synth.world import frame_prims
from stereocalib.synth.writer import merge_shards, pair_paths, resplit_dataset, write_dataset

EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)


def _opencv_truth(rig: RawRig) -> dict[str, np.ndarray | str]:
    """The truth as OpenCV itself reads it back from the written stereo file."""
    fs = cv2.FileStorage(opencv.dumps_raw(rig), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    out = {k: fs.getNode(k).mat() for k in ("K1", "D1", "K2", "D2", "R", "T")}
    out["lens_model"] = fs.getNode("lens_model").string()
    out["size"] = (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real()))
    fs.release()
    return out


def test_raw_rig_ranges():
    for name in ("raw", "raw-fisheye"):
        preset = get_preset(name)
        pairs = [sample_rig(preset, 5, e) for e in range(150)]
        truths = [p.raw_rig(*preset.size) for p in pairs]
        assert all(t.model == ("fisheye" if name == "raw-fisheye" else "radtan") for t in truths)
        angles = np.degrees([cv2.Rodrigues(t.R)[0].ravel() for t in truths])
        assert np.abs(angles).max() < 3 * math.sqrt(3) and np.abs(angles).max(0).min() > 2.0  # every axis turns
        T = np.array([t.T for t in truths])
        baseline = np.array([p.rig.baseline for p in pairs])
        assert np.allclose(np.linalg.norm(T, axis=1), baseline) and 0.1 <= baseline.min() and baseline.max() <= 0.82
        assert np.all(T[:, 0] < -0.09)  # the right camera sits to the right (optical x)
        focal_ratio = np.array([t.right.fx / t.left.fx for t in truths])
        assert np.abs(focal_ratio - 1).max() <= 0.03 + 0.01 and np.abs(focal_ratio - 1).max() > 0.02
        k1 = np.array([t.left.coefficients[0] for t in truths])
        lo, hi = preset.raw.coefficients[0]
        assert lo <= k1.min() < lo + 0.1 * (hi - lo) and hi - 0.1 * (hi - lo) < k1.max() <= hi
        for t in truths[:20]:  # one-to-one over the whole image, corners included
            for lens in (t.left, t.right):
                corners = lens.rays(np.array([-0.5, t.width - 0.5]), np.array([-0.5, t.height - 0.5]))
                assert np.isfinite(corners).all()
        assert pairs[0].rig.fx == truths[0].left.fx and pairs[0].rig.u0 == truths[0].left.u0
    with pytest.raises(StereocalibError, match="unknown preset"):
        get_preset("raw-pinhole")


def _transfer_error(truth: dict, left: View, left_hits, keep: np.ndarray, points: np.ndarray, right: View, D2):
    """Project the left hits' optical-frame ``points`` into the right camera with OpenCV (K2, ``D2``, R, T of the
    truth file) and cast the right camera's ray through each pixel at the same primitive: the distances between
    the points met and the left hits, relative to depth, and the share of points that land in the right image."""
    W, H = truth["size"]
    rvec = cv2.Rodrigues(truth["R"])[0]
    if truth["lens_model"] == "fisheye":
        uv, _ = cv2.fisheye.projectPoints(points[:, None], rvec, truth["T"], truth["K2"], D2)
    else:
        uv, _ = cv2.projectPoints(points, rvec, truth["T"], truth["K2"], D2)
    uv = uv[:, 0]
    inside = (uv[:, 0] > 0) & (uv[:, 0] < W - 1) & (uv[:, 1] > 0) & (uv[:, 1] < H - 1)
    cand = left_hits.prim[torch.from_numpy(keep)][torch.from_numpy(inside)][:, None].contiguous()
    u, v = (torch.from_numpy(uv[inside, k].astype(np.float32)) for k in (0, 1))
    met = right.cast_candidates(u, v, cand).rel.numpy().astype(np.float64) + right.cam.C
    world = left_hits.rel.numpy()[keep][inside].astype(np.float64) + left.cam.C
    depth = points[inside, 2]
    return np.linalg.norm(met - world, axis=1) / depth, inside.mean()


@pytest.mark.parametrize("name", ["raw", "raw-fisheye"])
def test_the_right_camera_sees_each_left_hit_where_opencv_projects_it(name):
    """Ray-cast the left camera; put each hit into the right camera with cv2.(fisheye.)projectPoints and the truth
    file's K2, D2, R, T; the right camera's own ray through that pixel must meet the same surface point."""
    W, H = 160, 100
    for index in (3, 40):
        scene = frame_cameras(name, 2, index, (W, H))
        truth = _opencv_truth(scene.pair.raw_rig(W, H))
        assert truth["size"] == (W, H) and truth["lens_model"] == scene.pair.left_lens.model
        prims = frame_prims(scene.episode, scene.frame, np.stack([c.C for c in scene.cameras]))
        left, right = (View(prims, cam, get_preset(name).far_m) for cam in scene.cameras)
        v, u = torch.meshgrid(torch.arange(float(H)), torch.arange(float(W)), indexing="ij")
        hits = left.cast(u.reshape(-1), v.reshape(-1))
        keep = torch.isfinite(hits.t).numpy() & (hits.t.numpy() < 60)
        pixels = np.stack([u.reshape(-1).numpy(), v.reshape(-1).numpy()], -1)[keep].astype(np.float64)
        undistort = cv2.fisheye.undistortPoints if truth["lens_model"] == "fisheye" else cv2.undistortPoints
        normal = undistort(pixels[:, None], truth["K1"], truth["D1"], criteria=EXACT)[:, 0]
        depth = hits.t.numpy()[keep].astype(np.float64)
        points = np.c_[normal, np.ones(len(normal))] * depth[:, None]  # left optical frame; depth = x_cam = z
        error, share = _transfer_error(truth, left, hits, keep, points, right, truth["D2"])
        assert share > 0.5
        # float32 rays and depths: ~1e-7 of the depth; a few hits turn to a face the right camera sees edge-on.
        assert np.median(error) < 1e-6 and np.mean(error < 1e-4) > 0.99, (np.median(error), np.mean(error < 1e-4))
        wrong, _ = _transfer_error(truth, left, hits, keep, points, right, np.zeros_like(truth["D2"]))  # no D2
        assert np.median(wrong) > 30 * np.median(error)


def _row_offsets(rig: RawRig, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """|dv| [px] of refined SIFT matches between the two images rectified with ``rig``."""
    (lx, ly), (rx, ry) = rig.rectify_maps()
    rectified = [cv2.remap(img, mx, my, cv2.INTER_LANCZOS4) for img, mx, my in ((left, lx, ly), (right, rx, ry))]
    return np.abs(row_offsets(*rectified))


@pytest.mark.parametrize("name", ["raw", "raw-fisheye"])
def test_rectifying_a_rendered_pair_with_its_truth_aligns_the_rows(name):
    (sample,) = render_samples(name, 4, [6], size=(376, 240))
    dv = _row_offsets(sample.truth, sample.left, sample.right)
    assert len(dv) > 50
    assert np.median(dv) < 0.12, np.median(dv)  # the refined matches' floor is 0.05-0.1 px (design.md 3.2)
    # The check can fail: rectified as if the right camera were the left one (the rotation and lens ignored),
    # the rows are off.
    t = sample.truth
    unrectified = _row_offsets(RawRig(t.left, t.left, np.eye(3), t.T, t.width, t.height), sample.left, sample.right)
    assert len(unrectified) < 0.5 * len(dv) or np.median(unrectified) > 3 * np.median(dv)


def test_generate_writes_the_truth_and_resumes(tmp_path):
    root = tmp_path / "raw"
    write_dataset(root, "raw", 2, seed=1, size=(64, 40), progress=False, antialias=1)
    samples = render_samples("raw", 1, [0, 1], size=(64, 40), antialias=1)
    for i, sample in enumerate(samples):
        paths = pair_paths(root, f"{i:06d}")
        rig = opencv.read_raw(paths["truth"])
        assert rig.left == sample.truth.left and rig.right == sample.truth.right
        assert np.array_equal(rig.R, sample.truth.R) and np.array_equal(rig.T, sample.truth.T)  # 17 digits: exact
        assert (rig.width, rig.height) == (64, 40)
    lost = pair_paths(root, "000001")
    before = {k: lost[k].read_bytes() for k in ("left", "truth")}
    lost["truth"].unlink()
    summary = write_dataset(root, "raw", 2, seed=1, size=(64, 40), progress=False, antialias=1)
    assert (summary.rendered, summary.skipped) == (1, 1)
    assert {k: lost[k].read_bytes() for k in ("left", "truth")} == before
    with pytest.raises(StereocalibError, match="opencv-matrix|missing field"):
        opencv.loads_raw("%YAML:1.0\nK1: 3\n", "bad.yml")


def test_generate_command_renders_and_resumes_a_raw_drive(tmp_path, capsys):
    out = str(tmp_path / "cli")
    args = ["generate", "--quiet", "--preset", "raw", "--pairs", "2", "--size", "48x32", "--antialias", "1"]
    assert main([*args, "--out", out]) == 0
    assert "2 rendered" in capsys.readouterr().out
    assert main([*args, "--out", out]) == 0
    assert "2 already there" in capsys.readouterr().out
    assert opencv.read_raw(pair_paths(out, "000001")["truth"]).model == "radtan"
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "raw (raw, unrectified rigs" in text and "camera/ID.yml" in text and "raw-fisheye" in text


def test_shards_and_resplits_of_a_raw_dataset_carry_the_truth(tmp_path):
    options = {"preset": "raw", "pairs": 4, "seed": 2, "size": (40, 24), "antialias": 1, "progress": False}
    write_dataset(tmp_path / "single", **options)
    parts = [tmp_path / f"part{k}" for k in range(2)]
    for k, part in enumerate(parts):
        write_dataset(part, shard=(k, 2), **options)
    merge_shards(parts, tmp_path / "merged", progress=False)
    resplit_dataset(tmp_path / "single", tmp_path / "episodes", "episodes", progress=False)
    for i in range(4):
        truth = pair_paths(tmp_path / "single", f"{i:06d}")["truth"].read_bytes()
        for copy in ("merged", "episodes"):
            assert pair_paths(tmp_path / copy, f"{i:06d}")["truth"].read_bytes() == truth
    sample = SyntheticDataset(tmp_path / "episodes")[0]
    assert opencv.read_raw(sample["meta"]["truth"]).width == 40
