"""One error path: every bad input to every command is one line on stderr, exit code 2, no traceback, and nothing
half-written; killed runs leave no orphans and resume to the same bytes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.synth.writer import pair_paths, write_dataset
from test_calibrator import make_checkpoint


@pytest.fixture(scope="module")
def env(tmp_path_factory) -> dict[str, Path]:
    """Files the cases point at: the example pair, bad images, a tiny dataset and checkpoint, odd paths."""
    root = tmp_path_factory.mktemp("bad")
    files = {k: Path(v) for k, v in example_files().items()}
    (root / "text.png").write_text("not an image")
    (root / "folder").mkdir()
    (root / "empty").mkdir()
    (root / "afile").write_text("a regular file")
    good = np.asarray(Image.open(files["left"]))
    Image.fromarray(good).save(root / "ok.png")
    (root / "truncated.png").write_bytes((root / "ok.png").read_bytes()[:200])
    Image.fromarray(good[:, :-8]).save(root / "narrower.png")
    Image.fromarray(good[:20, :20]).save(root / "tiny.png")
    Image.fromarray(good).save(root / "whole.jpg")
    (root / "truncated.jpg").write_bytes((root / "whole.jpg").read_bytes()[:3000])
    Image.new("L", (17000, 40)).save(root / "huge.png")
    (root / "unmatched").mkdir()
    Image.fromarray(good).save(root / "unmatched" / "000001.png")
    (root / "not.ckpt").write_text("not a checkpoint")
    (root / "shipped").mkdir()
    (root / "shipped" / "model.json").write_text(json.dumps({"format": "stereocalib-shipped-model"}))
    (root / "shipped" / "model.safetensors").write_bytes(b"")
    data = root / "data"
    write_dataset(data, "driving", 6, seed=1, size=(48, 32), split="frames", antialias=1, progress=False)
    unfinished = root / "unfinished"
    write_dataset(unfinished, "driving", 2, seed=1, size=(16, 8), split="frames", antialias=1, progress=False)
    meta = json.loads((unfinished / "meta.json").read_text())
    (unfinished / "meta.json").write_text(json.dumps({**meta, "complete": False}))
    damaged = root / "damaged"
    write_dataset(damaged, "driving", 3, seed=1, size=(16, 8), split="frames", antialias=1, progress=False)
    pair_paths(damaged, "000001")["right"].unlink()
    ckpt = make_checkpoint(root / "tiny.ckpt")
    run = root / "run"
    run.mkdir()
    (run / "last.ckpt").write_bytes(ckpt.read_bytes()[:1000])
    for name, text in {
        "inf-lr": "lr: .inf\n",
        "neg-wd": "weight_decay: -0.1\n",
        "bad-key": "lerning_rate: 1\n",
    }.items():
        (root / f"{name}.yaml").write_text(text)
    return {**files, "root": root, "data": data, "ckpt": ckpt, "run": run, "unfinished": unfinished,
            "damaged": damaged}  # fmt: skip


def P(env, name: str) -> str:
    return str(env["root"] / name)


# (command line with {placeholders}, a fragment the one-line message must contain)
CASES = {
    # predict
    "predict-missing": ("predict {root}/nothing.png {right}", "no such file"),
    "predict-folder": ("predict {root}/folder {right}", "is a folder"),
    "predict-not-image": ("predict {root}/text.png {right}", "cannot read"),
    "predict-truncated": ("predict {root}/truncated.png {right}", "cannot read"),
    "predict-truncated-jpeg": ("predict {root}/truncated.jpg {root}/whole.jpg", "truncated JPEG"),
    "predict-huge-image": ("predict {root}/huge.png {root}/huge.png", "too large"),
    "predict-size-mismatch": ("predict {left} {root}/narrower.png", "differ in size"),
    "predict-too-small": ("predict {root}/tiny.png {root}/tiny.png", "too small"),
    "predict-pair-and-dirs": ("predict {left} {right} --left-dir {root}/empty --right-dir {root}/empty", "not both"),
    "predict-one-dir": ("predict --left-dir {root}/empty", "both --left-dir"),
    "predict-nothing": ("predict", "give LEFT RIGHT"),
    "predict-per-frame-single": ("predict {left} {right} --per-frame {root}/f.csv", "sequence mode"),
    "predict-out-under-file": ("predict {left} {right} --out {root}/afile/x.json", "is a file"),
    "predict-out-folder": ("predict {left} {right} --out {root}/folder", "is a folder"),
    "predict-out-device": ("predict {left} {right} --out /dev/full", "not a regular file"),
    "predict-out-sysfs": ("predict {left} {right} --out /sys/x.json", "/sys/x.json"),
    "predict-model-missing": ("predict {left} {right} --model {root}/none.ckpt", "not found"),
    "predict-model-folder": ("predict {left} {right} --model {root}/folder", "not a shipped model"),
    "predict-model-not-ckpt": ("predict {left} {right} --model {root}/not.ckpt", "not a readable checkpoint"),
    "predict-model-no-config": ("predict {left} {right} --model {root}/shipped", "no 'model' entry"),
    "predict-empty-dirs": ("predict --left-dir {root}/empty --right-dir {root}/empty", "no image files"),
    "predict-unmatched": ("predict --left-dir {root}/unmatched --right-dir {root}/folder", "no image files"),
    "predict-format": ("predict {left} {right} --format nonsense", "invalid choice"),
    "predict-known-key": ("predict {left} {right} --known focal=700", "unknown parameter"),
    "predict-known-text": ("predict {left} {right} --known fx=abc", "not a number"),
    "predict-known-negative": ("predict {left} {right} --known fx=-700", "must be > 0"),
    "predict-known-baseline": ("predict {left} {right} --known baseline=-0.5", "must be > 0"),
    "predict-known-twice": ("predict {left} {right} --known tz=1.5,height=1.6", "different values"),
    "predict-calib-garbage": ("predict {left} {right} --calib {root}/text.png", "text.png"),
    "predict-calib-missing": ("predict {left} {right} --calib {root}/none.txt", "none.txt"),
    "predict-calib-contradicts": ("predict {left} {right} --calib {camera} --known fx=1", "give it once"),
    "predict-unknown-option": ("predict {left} {right} --bogus", "unrecognized arguments"),
    # generate
    "generate-pairs-zero": ("generate --pairs 0 --out {root}/g", "--pairs"),
    "generate-pairs-text": ("generate --pairs many --out {root}/g", "--pairs"),
    "generate-pairs-huge": ("generate --pairs 100000000000000000000 --out {root}/g", "at most"),
    "generate-size-1x1": ("generate --pairs 2 --size 1x1 --out {root}/g", "each side"),
    "generate-size-text": ("generate --pairs 2 --size 224by112 --out {root}/g", "--size"),
    "generate-size-huge": ("generate --pairs 2 --size 9000x100 --out {root}/g", "each side"),
    "generate-seed": ("generate --pairs 2 --seed -1 --out {root}/g", "--seed"),
    "generate-workers": ("generate --pairs 2 --workers 0 --out {root}/g", "--workers"),
    "generate-split": ("generate --pairs 2 --split nonsense --out {root}/g", "split protocol"),
    "generate-antialias-zero": ("generate --pairs 2 --antialias 0 --out {root}/g", "--antialias"),
    "generate-antialias-huge": ("generate --pairs 2 --size 16x8 --antialias 9 --out {root}/g", "antialias"),
    "generate-preset": ("generate --pairs 2 --preset nonsense --out {root}/g", "nonsense"),
    "generate-no-pairs": ("generate --out {root}/g", "--pairs is required"),
    "generate-out-under-file": ("generate --pairs 2 --size 16x8 --out {root}/afile/g", "afile"),
    "generate-other-run": ("generate --pairs 6 --seed 2 --size 48x32 --antialias 1 --out {data}", "seed"),
    "generate-from-missing": ("generate --from {root}/nowhere --split episodes --out {root}/g", "nowhere"),
    "generate-from-unfinished": ("generate --from {unfinished} --split episodes --out {root}/g", "unfinished"),
    "generate-from-damaged": ("generate --from {damaged} --split episodes --out {root}/g", "missing or truncated"),
    # train
    "train-config-missing": ("train --config {root}/none.yaml --data {data} --out {root}/t", "no such config"),
    "train-config-name": ("train --config sn-cpl-x --data {data} --out {root}/t", "built-in"),
    "train-config-key": ("train --config {root}/bad-key.yaml --data {data} --out {root}/t", "lerning_rate"),
    "train-lr-inf": ("train --config {root}/inf-lr.yaml --data {data} --out {root}/t", "finite"),
    "train-weight-decay": ("train --config {root}/neg-wd.yaml --data {data} --out {root}/t", "weight_decay"),
    "train-lr-option": ("train --config sn-cpl-a --lr nan --data {data} --out {root}/t", "finite"),
    "train-num-workers": ("train --config sn-cpl-a --num-workers -1 --data {data} --out {root}/t", "num_workers"),
    "train-gpu": ("train --config sn-cpl-a --accelerator gpu --data {data} --out {root}/t", "no CUDA GPU"),
    "train-strategy": ("train --config sn-cpl-a --strategy nonsense --data {data} --out {root}/t", "strategy"),
    "train-devices": ("train --config sn-cpl-a --devices many --data {data} --out {root}/t", "--devices"),
    "train-data-missing": ("train --config sn-cpl-a --data {root}/nowhere --out {root}/t", "nowhere"),
    "train-out-under-file": ("train --config sn-cpl-a --data {data} --out {root}/afile/t", "afile"),
    "train-resume-nothing": ("train --config sn-cpl-a --data {data} --out {root}/folder --resume", "nothing to resume"),
    "train-resume-truncated": (
        "train --config sn-cpl-a --data {data} --out {run} --resume",
        "not a readable checkpoint",
    ),
    "train-input-size": ("train --config sn-cpl-a --input-size 8x8 --data {data} --out {root}/t", "input_size"),
    "train-towns": ("train --config sn-cpl-a --towns one --data {data} --out {root}/t", "--towns"),
    "train-epochs": ("train --config sn-cpl-a --max-epochs 0 --data {data} --out {root}/t", "max_epochs"),
    "train-patience": ("train --config sn-cpl-a --patience -1 --data {data} --out {root}/t", "patience"),
    "train-split": ("train --config sn-cpl-a --split episodes --data {data} --out {root}/t", "frames"),
    # evaluate
    "evaluate-limit": ("evaluate --data {data} --split all --limit -1 --out {root}/e", "--limit"),
    "evaluate-geometric-real": (
        "evaluate --method geometric --dataset kitti-raw --root {root} --out {root}/e",
        "synthetic",
    ),
    "evaluate-kind": ("evaluate --dataset nonsense --root {root} --out {root}/e", "unknown kind"),
    "evaluate-no-root": ("evaluate --dataset kitti-raw --out {root}/e", "--root"),
    "evaluate-no-data": ("evaluate --out {root}/e", "give --data"),
    "evaluate-out-file": ("evaluate --data {data} --out {root}/afile", "not a folder"),
    "evaluate-checkpoint": ("evaluate --checkpoint {root}/none.ckpt --data {data} --out {root}/e", "not found"),
    "evaluate-data-missing": ("evaluate --data {root}/nowhere --out {root}/e", "nowhere"),
    "evaluate-split": ("evaluate --data {data} --split nonsense --out {root}/e", "split"),
    "evaluate-empty-split": ("evaluate --data {data} --split test --out {root}/e", "no pairs"),
    # export and benchmark
    "export-nothing": ("export", "nothing to do"),
    "export-ship-no-checkpoint": ("export --ship {root}/s", "--checkpoint"),
    "export-ship-no-data": ("export --checkpoint {ckpt} --ship {root}/s", "--data"),
    "export-onnx-under-file": ("export --checkpoint {ckpt} --onnx {root}/afile/m.onnx", "is a file"),
    "benchmark-protocol": ("benchmark --protocols kitti-frames", "unknown protocol"),
    "benchmark-method": ("benchmark --protocols driving-episodes --methods magic", "no config"),
    "demo-model": ("demo --model {root}/none.ckpt", "not found"),
}


def snapshot(root: Path) -> dict[str, int]:
    """Sizes of the files below ``root``, less the dataset writers' empty ``.NAME.lock`` sidecars (kept by design:
    removing a lock file while another process waits on it would let two writers in)."""
    return {
        str(p.relative_to(root)): p.stat().st_size
        for p in root.rglob("*")
        if p.is_file() and not (p.name.startswith(".") and p.name.endswith(".lock") and p.stat().st_size == 0)
    }


def run(argv: list[str]) -> int:
    """main(argv), with argparse's own exits (unknown options, invalid choices) as return codes."""
    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code)


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case, env, capsys):
    template, fragment = CASES[case]
    argv = template.format(**{k: str(v) for k, v in env.items()}).split()
    before = snapshot(env["root"])
    code = run(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]
    after = snapshot(env["root"])
    assert after == before, sorted(set(after) ^ set(before))  # nothing written, nothing half-written


def test_there_are_more_than_sixty_cases():
    assert len(CASES) >= 60


def test_nan_predictions_give_valid_json_with_nulls(env, tmp_path, capsys):
    """A model whose weights are NaN: predict prints valid JSON with nulls and evaluate writes metrics.json."""
    import torch

    ckpt = torch.load(env["ckpt"], weights_only=False)
    ckpt["state_dict"] = {k: v.float() * np.nan if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
    nan_ckpt = tmp_path / "nan.ckpt"
    torch.save(ckpt, nan_ckpt)
    assert main(["predict", str(env["left"]), str(env["right"]), "--model", str(nan_ckpt), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)  # the standard library parses no NaN: would fail here
    assert out["intrinsic"]["fx"] is None
    assert main(["evaluate", "--checkpoint", str(nan_ckpt), "--data", str(env["data"]), "--split", "all",
                 "--out", str(tmp_path / "e"), "--quiet"]) == 0  # fmt: skip
    metrics = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert metrics["mae"]["fx"] is None and metrics["n"] == 6


def test_killed_two_worker_generate_leaves_no_orphans_and_resumes_exactly(tmp_path):
    cmd = [sys.executable, "-m", "stereocalib", "generate", "--pairs", "60", "--size", "48x24", "--seed", "5",
           "--quiet"]  # fmt: skip
    killed = subprocess.Popen(cmd + ["--workers", "2", "--out", str(tmp_path / "a")], start_new_session=False)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((tmp_path / "a" / "camera").glob("*.json"))) < 5:
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(killed.pid)], capture_output=True, text=True).stdout.split()
    assert children, "the pool had no workers to orphan"
    os.kill(killed.pid, signal.SIGKILL)
    killed.wait()
    time.sleep(1.0)
    alive = [
        c for c in children if Path(f"/proc/{c}").exists() and "zombie" not in Path(f"/proc/{c}/status").read_text()
    ]
    assert not alive, f"workers outlived generate: {alive}"
    subprocess.run(cmd + ["--workers", "2", "--out", str(tmp_path / "a")], check=True, timeout=300)  # resumes at once
    subprocess.run(cmd + ["--out", str(tmp_path / "b"), "--workers", "1"], check=True, timeout=300)
    assert snapshot_bytes(tmp_path / "a") == snapshot_bytes(tmp_path / "b")


def test_resume_rerenders_a_truncated_png(tmp_path):
    write_dataset(tmp_path / "a", "driving", 4, seed=3, size=(16, 8), split="frames", antialias=1, progress=False)
    write_dataset(tmp_path / "b", "driving", 4, seed=3, size=(16, 8), split="frames", antialias=1, progress=False)
    left = pair_paths(tmp_path / "a", "000002")["left"]
    left.write_bytes(left.read_bytes()[:40])
    write_dataset(tmp_path / "a", "driving", 4, seed=3, size=(16, 8), split="frames", antialias=1, progress=False)
    assert snapshot_bytes(tmp_path / "a") == snapshot_bytes(tmp_path / "b")


def test_the_lock_holds_through_a_symlinked_path(tmp_path):
    from stereocalib.synth.writer import writer_lock

    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with writer_lock(tmp_path / "link"):
        assert (tmp_path / ".real.lock").exists() and not (tmp_path / ".link.lock").exists()


def snapshot_bytes(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder but meta.json (which records timings) by relative path -> bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "meta.json"}  # fmt: skip


@pytest.fixture(scope="module")
def train_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("train") / "d"
    write_dataset(root, "driving", 64, seed=3, size=(64, 32), split="frames", antialias=1, progress=False)
    return root


def _train_cmd(data: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "stereocalib", "train", "--config", "sn-cpl-a", "--data", str(data),
            "--out", str(out), "--max-epochs", "3", "--batch-size", "8", "--input-size", "64x32",
            "--quiet"]  # fmt: skip


def _weights(path: Path) -> dict:
    import torch

    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


@pytest.fixture(scope="module")
def whole_run(train_data, tmp_path_factory) -> Path:
    """The uninterrupted run the killed ones must reproduce."""
    whole = tmp_path_factory.mktemp("whole") / "run"
    subprocess.run(_train_cmd(train_data, whole), check=True, capture_output=True, timeout=600)
    return whole


@pytest.mark.parametrize("kill_after_checkpoints", [0, 1, 2])
def test_killed_training_resumes_bit_identically(train_data, whole_run, tmp_path, kill_after_checkpoints):
    """kill -9 before the first last.ckpt (0), or right after the 1st or 2nd one; `--resume` then finishes the run
    with exactly the weights of an uninterrupted run (data order, augmentation and dropout are seeded per epoch)."""
    run = tmp_path / "killed"
    proc = subprocess.Popen(_train_cmd(train_data, run), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last, seen, stamp = run / "last.ckpt", 0, None
    while proc.poll() is None:
        if kill_after_checkpoints == 0 and (run / "config.yaml").exists():
            break
        if last.exists() and last.stat().st_mtime_ns != stamp:
            stamp, seen = last.stat().st_mtime_ns, seen + 1
            if seen >= kill_after_checkpoints:
                break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    subprocess.run(_train_cmd(train_data, run) + ["--resume"], check=True, capture_output=True, timeout=600)
    a, b = _weights(whole_run / "last.ckpt"), _weights(run / "last.ckpt")
    assert a.keys() == b.keys() and all(bool((a[k] == b[k]).all()) for k in a)


def test_ddp_on_two_cpu_processes_matches_one_process(train_data, tmp_path):
    """--devices 2 --strategy ddp (two CPU processes, half the batch each) trains on one sharded permutation per
    epoch and syncs its epoch metrics, so checkpoint selection sees the whole validation split: its validation
    error equals the one-process run's within noise (measured: 0.7614 vs 0.7608)."""
    import torch

    def run(out: Path, *extra: str) -> float:
        cmd = [sys.executable, "-m", "stereocalib", "train", "--config", "sn-cpl-a", "--data", str(train_data),
               "--out", str(out), "--max-epochs", "3", "--input-size", "64x32", "--quiet", *extra]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, timeout=600)
        ckpt = torch.load(out / "last.ckpt", map_location="cpu", weights_only=False)
        assert ckpt["global_step"] == 18  # 3 epochs x 6 steps of 8 pairs in all, whatever the process count
        best = next(k for k in ckpt["callbacks"] if k.startswith("ModelCheckpoint") and "val/error" in k)
        return float(ckpt["callbacks"][best]["best_model_score"])

    one = run(tmp_path / "one", "--batch-size", "8")
    two = run(tmp_path / "two", "--batch-size", "4", "--accelerator", "cpu", "--devices", "2", "--strategy", "ddp")
    assert two == pytest.approx(one, abs=0.02)
