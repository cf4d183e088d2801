"""Synthetic dataset folder: disparity encoding, deterministic resumable writer, splits, torch reader."""

import filecmp
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import stereocalib.synth.writer as ds
from stereocalib.core.camera import StereoRig
from stereocalib.core.params import RIG_FIELDS
from stereocalib.datasets.sample import target_vector
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.errors import StereocalibError
from stereocalib.io import cityscapes
from stereocalib.synth.render import RenderedSample
from stereocalib.synth.splits import BLOCK, SPLITS, assign_splits

SIZE = (12, 8)  # (W, H)
FRAMES = 3  # frames per episode of the fake source


def fake_one(seed: int, index: int, size: tuple[int, int]) -> RenderedSample:
    """A deterministic stand-in for the renderer: random images and labels from (seed, index)."""
    W, H = size
    rng = np.random.default_rng([seed, index])
    disparity = rng.uniform(0.3, 60.0, (H, W)).astype(np.float32)
    disparity[rng.random((H, W)) < 0.2] = 0.0  # "sky"
    u, v = int(rng.integers(W)), int(rng.integers(H))
    disparity[v, u] = 7.3
    rig = StereoRig(*(rng.normal(size=len(RIG_FIELDS)) * 1.7 + 3.0))
    episode = index // FRAMES
    return RenderedSample(
        rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        disparity,
        rig,
        float(u),
        float(v),
        7.3,
        episode,
        index % FRAMES,
        episode % 2,
        episode,
    )


def fake_render(preset, seed, indices, size=None, antialias=2):
    assert preset in ("driving", "cvgl") and antialias >= 1
    return [fake_one(seed, i, size) for i in indices]


def slow_fake_render(preset, seed, indices, size=None, antialias=2):
    time.sleep(0.3)
    return fake_render(preset, seed, indices, size, antialias)


def write(root, pairs=10, workers=1, **kw):
    args = dict(preset="driving", seed=5, size=SIZE, split="frames", render=fake_render, progress=False, chunk=3)
    args.update(kw)
    return ds.write_dataset(root, pairs=pairs, workers=workers, **args)


def assert_same_folders(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        if rel.name == "meta.json":
            ma, mb = (json.loads((root / rel).read_text()) for root in (a, b))
            ma.pop("timings"), mb.pop("timings")
            assert ma == mb
        else:
            assert filecmp.cmp(a / rel, b / rel, shallow=False), rel


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ref") / "data"
    summary = write(root, pairs=10)
    assert (summary.pairs, summary.rendered, summary.skipped) == (10, 10, 0)
    return root


# --- format ---------------------------------------------------------------------------------------------------
def test_disparity_encoding_round_trip(tmp_path):
    d = np.array(
        [[0.0, np.nan, -1.0, 1 / 256, 1.0, 37.5], [255.995, 300.0, 0.001, 12.3456, 100.0 + 3 / 256, 255.988]],
        dtype=np.float32,
    )
    p = ds.encode_disparity(d)
    assert p.dtype == np.uint16
    np.testing.assert_array_equal(p[0], [0, 0, 0, 2, 257, 9601])
    assert p[1, 0] == p[1, 1] == ds.SATURATED == 65535  # beyond the uint16 range: clipped, marked saturated
    back = ds.decode_disparity(p)
    valid = np.isfinite(d) & (d > 0) & (d <= ds.DISPARITY_MAX)
    assert np.isnan(back[~valid]).all()  # invalid and saturated read back as invalid (NaN)
    assert np.abs(back[valid] - d[valid]).max() <= 1 / 512 + 1e-6
    assert ds.decode_disparity(ds.encode_disparity(np.float32([ds.DISPARITY_MAX]))) == np.float32(ds.DISPARITY_MAX)
    # Exact on the 1/256 grid, and exact through a PNG file.
    grid = np.arange(1, 65534, dtype=np.float32) / 256  # every valid code from 2 to 65534
    np.testing.assert_array_equal(ds.decode_disparity(ds.encode_disparity(grid)), grid)
    grid = grid[:-1].reshape(2, 32766)
    path = tmp_path / "d.png"
    path.write_bytes(ds.png_bytes(ds.encode_disparity(grid)))
    np.testing.assert_array_equal(ds.read_png(path), ds.encode_disparity(grid))


def test_folder_layout_and_labels_are_bit_exact(reference):
    meta = ds.read_meta(reference)
    assert (meta["preset"], meta["seed"], meta["size"], meta["pairs"], meta["complete"]) == (
        "driving",
        5,
        [12, 8],
        10,
        True,
    )
    assert meta["split"]["protocol"] == "frames"
    labels = ds.read_labels(reference)
    assert tuple(labels.columns) == ds.LABEL_COLUMNS
    assert list(labels["id"]) == [f"{i:06d}" for i in range(10)]
    for i, row in labels.iterrows():
        truth = fake_one(5, i, SIZE)
        for k in RIG_FIELDS:
            assert row[k] == getattr(truth.rig, k)  # repr-exact floats, not approximately
        assert (row["disparity"], row["u_ref"], row["v_ref"]) == (truth.d_ref, truth.u_ref, truth.v_ref)
        assert (row["episode"], row["frame"], row["town"]) == (truth.episode, truth.frame, truth.town)
        camera = cityscapes.read(reference / "camera" / f"{i:06d}.json")
        assert camera == truth.rig and camera.extra["sample"]["split"] == row["split"]
    assert list(labels["split"]) == assign_splits("frames", 5, range(10), labels["episode"].tolist())


# --- determinism and resume -----------------------------------------------------------------------------------
def test_interrupted_run_resumes_to_identical_files(tmp_path, reference, monkeypatch):
    root = tmp_path / "data"
    real = ds.atomic_write_text
    cameras = []

    def dying(path, text):  # the run dies while writing the camera file of the 5th pair
        if Path(path).parent.name == "camera":
            cameras.append(path)
            if len(cameras) == 5:
                raise KeyboardInterrupt
        real(path, text)

    monkeypatch.setattr(ds, "atomic_write_text", dying)
    with pytest.raises(KeyboardInterrupt):
        write(root)
    monkeypatch.setattr(ds, "atomic_write_text", real)
    assert (root / "left" / "000004.png").exists() and not (root / "camera" / "000004.json").exists()
    assert len(ds.read_labels(root)) == 4  # only finished pairs, complete rows
    assert not ds.read_meta(root)["complete"]
    (root / "left" / ".000009.png.zz.tmp").write_bytes(b"half")  # what a hard kill inside a write leaves
    summary = write(root)
    assert (summary.rendered, summary.skipped) == (6, 4)
    assert_same_folders(root, reference)
    again = write(root)  # a finished folder: nothing to do, nothing rewritten
    assert (again.rendered, again.skipped) == (0, 10)
    assert_same_folders(root, reference)


def test_killed_process_resumes_to_identical_files(tmp_path, reference):
    root = tmp_path / "data"
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import test_synth_dataset as t; "
        f"t.write({str(root)!r}, render=t.slow_fake_render, chunk=1)"
    )
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 60
        while len(list((root / "camera").glob("*.json"))) < 3 and time.monotonic() < deadline:
            assert proc.poll() is None, "writer exited early"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert 3 <= len(list((root / "camera").glob("*.json"))) < 10
    write(root)
    assert_same_folders(root, reference)


def test_two_workers_write_identical_files(tmp_path, reference):
    root = tmp_path / "data"
    summary = write(root, workers=2)
    assert summary.rendered == 10
    assert_same_folders(root, reference)


def test_more_pairs_extend_a_folder_consistently(tmp_path, reference):
    root = tmp_path / "data"
    write(root, pairs=6)
    write(root, pairs=10)
    assert_same_folders(root, reference)


def test_refuses_to_mix_runs(tmp_path, reference):
    root = tmp_path / "data"
    write(root, pairs=4)
    for change, word in (
        (dict(seed=6), "seed"),
        (dict(preset="cvgl"), "preset"),
        (dict(size=(16, 8)), "size"),
        (dict(split="episodes"), "split"),
        (dict(antialias=3), "antialias"),
    ):
        with pytest.raises(StereocalibError, match=word) as err:
            write(root, pairs=4, **change)
        assert str(root) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(StereocalibError, match="--pairs 4 or more"):
        write(root, pairs=3)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(StereocalibError, match="no meta.json"):
        write(foreign)
    assert ds.read_meta(root)["seed"] == 5  # the refused runs changed nothing


# --- splits ---------------------------------------------------------------------------------------------------
def test_frames_split_is_exact_disjoint_and_independent_of_the_request():
    n = 1000
    episodes = [i // 7 for i in range(n)]
    splits = np.array(assign_splits("frames", 3, range(n), episodes))
    counts = {s: int((splits == s).sum()) for s in SPLITS}
    assert counts == {"train": 800, "val": 100, "test": 100}
    for b in range(n // BLOCK):  # every block of 10 has one val and one test pair: never the same pair
        block = list(splits[b * BLOCK : (b + 1) * BLOCK])
        assert block.count("val") == 1 and block.count("test") == 1
    assert list(splits[:37]) == assign_splits("frames", 3, range(37), episodes[:37])
    assert list(splits) == assign_splits("frames", 3, range(n), episodes)  # deterministic
    assert list(splits) != assign_splits("frames", 4, range(n), episodes)  # but seeded
    # The paper's protocol: every configuration (episode) with a full block of frames is seen in training.
    train_episodes = {e for e, s in zip(episodes, splits) if s == "train"}
    assert train_episodes == set(episodes)


def test_episodes_split_holds_out_whole_episodes():
    n = 2000
    episodes = [i // 20 for i in range(n)]
    splits = assign_splits("episodes", 3, range(n), episodes)
    per_episode: dict[int, set[str]] = {}
    for e, s in zip(episodes, splits):
        per_episode.setdefault(e, set()).add(s)
    assert all(len(s) == 1 for s in per_episode.values())
    held = {s: {e for e, v in per_episode.items() if v == {s}} for s in SPLITS}
    assert [len(held[s]) for s in SPLITS] == [80, 10, 10]
    assert not (held["train"] & held["test"]) and not (held["val"] & held["test"]) and held["val"] != held["test"]


def test_writer_records_the_episodes_split(tmp_path):
    root = tmp_path / "data"
    write(root, pairs=45, split="episodes")
    labels = ds.read_labels(root)
    assert (labels.groupby("episode")["split"].nunique() == 1).all()
    assert set(labels["split"]) == set(SPLITS)  # 15 episodes: one full block of 10


def test_episodes_split_holds_out_reused_configurations(tmp_path):
    # cvgl cycles 50 fixed rigs: episodes e and e + 50 share a rig, so they must share a split.
    root = tmp_path / "data"
    write(root, pairs=160, split="episodes", preset="cvgl", chunk=40)
    labels = ds.read_labels(root)
    assert labels["episode"].max() >= 50
    assert (labels.groupby(labels["episode"] % 50)["split"].nunique() == 1).all()


def test_resplit_equals_generating_under_the_other_protocol(tmp_path):
    episodes, frames = tmp_path / "episodes", tmp_path / "frames"
    write(episodes, pairs=45, split="episodes")
    write(frames, pairs=45, split="frames")
    resplit = tmp_path / "resplit"
    summary = ds.resplit_dataset(episodes, resplit, "frames", progress=False)
    assert (summary.pairs, summary.rendered) == (45, 0)
    assert_same_folders(resplit, frames)
    assert os.path.samefile(resplit / "left" / "000007.png", episodes / "left" / "000007.png")  # linked, not copied
    # Interrupted: a pair's camera file lost -> a rerun restores it and leaves the rest alone.
    (resplit / "camera" / "000011.json").unlink()
    assert ds.resplit_dataset(episodes, resplit, "frames", progress=False).skipped == 44
    assert_same_folders(resplit, frames)


def test_a_second_writer_waits_for_the_first(tmp_path, capfd):
    root = tmp_path / "data"
    with ds.writer_lock(root):  # "another process" holds the folder
        worker = threading.Thread(target=write, args=(root,), kwargs={"pairs": 4})
        worker.start()
        worker.join(timeout=1.0)
        assert worker.is_alive() and not (root / "meta.json").exists()  # waiting, nothing written
    worker.join(timeout=30)
    assert not worker.is_alive() and ds.read_meta(root)["complete"]
    assert "another process is writing this dataset; waiting" in capfd.readouterr().err


def test_resplit_refuses_unfinished_or_mismatched_folders(tmp_path):
    source = tmp_path / "src"
    write(source, pairs=10, split="episodes")
    with pytest.raises(StereocalibError, match="another dataset"):
        ds.resplit_dataset(source, source, "frames", progress=False)  # the source's own meta disagrees on split
    other = tmp_path / "other"
    write(other, pairs=10, split="frames", seed=6)
    with pytest.raises(StereocalibError, match="holds another dataset"):
        ds.resplit_dataset(source, other, "frames", progress=False)
    meta = json.loads((source / "meta.json").read_text())
    (source / "meta.json").write_text(json.dumps({**meta, "complete": False}))
    with pytest.raises(StereocalibError, match="unfinished"):
        ds.resplit_dataset(source, tmp_path / "new", "frames", progress=False)


# --- reader ---------------------------------------------------------------------------------------------------
def test_reader_yields_samples_with_the_source_labels(reference):
    data = SyntheticDataset(reference)
    assert len(data) == 10
    W, H = SIZE
    for i in range(10):
        s = data[i]
        truth = fake_one(5, i, SIZE)
        assert s["left"].shape == s["right"].shape == (3, H, W) and s["left"].dtype == torch.float32
        np.testing.assert_array_equal((s["left"] * 255).round().byte().permute(1, 2, 0).numpy(), truth.left)
        np.testing.assert_array_equal((s["right"] * 255).round().byte().permute(1, 2, 0).numpy(), truth.right)
        disp = s["disparity"].numpy()
        invalid = truth.disparity == 0
        assert np.isnan(disp[invalid]).all()
        assert np.abs(disp[~invalid] - truth.disparity[~invalid]).max() <= 1 / 512 + 1e-5
        torch.testing.assert_close(
            s["target"], target_vector(truth.rig, truth.u_ref, truth.v_ref, truth.d_ref), rtol=0, atol=0, equal_nan=True
        )
        assert s["rig"] == truth.rig
        assert s["meta"]["id"] == f"{i:06d}" and s["meta"]["episode"] == truth.episode
        assert (s["meta"]["frame"], s["meta"]["town"]) == (truth.frame, truth.town)
        assert Path(s["meta"]["left"]) == reference / "left" / f"{i:06d}.png"
    parts = {split: SyntheticDataset(reference, split=split) for split in SPLITS}
    assert sum(len(p) for p in parts.values()) == 10
    for split, part in parts.items():
        assert all(part[j]["meta"]["split"] == split for j in range(len(part)))
    with pytest.raises(IndexError):
        data[10]


def test_reader_cache_and_transform(reference):
    calls = []

    def flip(sample):
        calls.append(sample["meta"]["id"])
        return {**sample, "left": sample["left"].flip(-1)}

    cached = SyntheticDataset(reference, cache=True, transform=flip)
    first, second = cached[3], cached[3]
    assert cached._cache is not None and list(cached._cache) == [3]  # decoded once, kept
    assert calls == ["000003", "000003"]
    torch.testing.assert_close(first["left"], second["left"])
    plain = SyntheticDataset(reference)[3]
    torch.testing.assert_close(first["left"], plain["left"].flip(-1))
    torch.testing.assert_close(cached._cache[3]["left"], plain["left"])  # the cached sample is untouched


def test_reader_errors_name_the_path(tmp_path, reference):
    with pytest.raises(StereocalibError, match="no such dataset folder"):
        SyntheticDataset(tmp_path / "nowhere")
    with pytest.raises(StereocalibError, match="meta.json"):
        SyntheticDataset(tmp_path)
    root = tmp_path / "data"
    write(root, pairs=3)
    (root / "right" / "000001.png").unlink()
    data = SyntheticDataset(root)
    data[0]
    with pytest.raises(StereocalibError, match=str(root / "right" / "000001.png")):
        data[1]
    with pytest.raises(StereocalibError, match="unknown split"):
        SyntheticDataset(root, split="validation")
    (root / "labels.csv").unlink()
    with pytest.raises(StereocalibError, match="labels.csv"):
        ds.read_labels(root)


def test_summary_line(tmp_path):
    summary = write(tmp_path / "data", pairs=10)
    line = summary.line()
    assert "10 pairs" in line and "10 rendered" in line and "\n" not in line
    assert sum(summary.splits.values()) == 10 and not math.isnan(summary.seconds)


# --- with the real renderer -----------------------------------------------------------------------------------
def test_real_renderer_end_to_end(tmp_path):
    from stereocalib.synth.render import render_samples

    size, seed = (32, 16), 7
    one, two = tmp_path / "k1", tmp_path / "k2"
    ds.write_dataset(one, "driving", pairs=4, seed=seed, size=size, progress=False, chunk=2)
    ds.write_dataset(two, "driving", pairs=4, seed=seed, size=size, workers=2, progress=False, chunk=1)
    assert_same_folders(one, two)
    assert ds.read_meta(one)["generator"]["stereocalib"]
    data = SyntheticDataset(one)
    for i, truth in enumerate(render_samples("driving", seed, range(4), size=size)):
        s = data[i]
        assert s["left"].shape == (3, 16, 32) and s["disparity"].shape == (16, 32)
        assert s["rig"] == truth.rig and s["meta"]["episode"] == truth.episode
        torch.testing.assert_close(
            s["target"], target_vector(truth.rig, truth.u_ref, truth.v_ref, truth.d_ref), rtol=0, atol=0, equal_nan=True
        )
        np.testing.assert_array_equal((s["left"] * 255).round().byte().permute(1, 2, 0).numpy(), truth.left)
        valid = truth.disparity > 0
        np.testing.assert_array_equal(np.isnan(s["disparity"].numpy()), ~valid)
