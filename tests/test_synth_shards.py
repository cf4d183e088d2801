"""`generate --shard K/N` and `--merge`: parts rendered apart join into the folder one run writes, byte for byte."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from stereocalib.errors import StereocalibError
from stereocalib.synth.writer import merge_shards, shard_range, write_dataset

OPTIONS = {"preset": "driving", "pairs": 30, "seed": 3, "size": (32, 16), "split": "episodes", "progress": False}


def files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder by relative path, meta.json without its timings."""
    out = {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    meta = json.loads(out.pop("meta.json"))
    meta.pop("timings")
    out["meta.json"] = json.dumps(meta, sort_keys=True).encode()
    return out


def test_shards_merge_into_the_single_run_folder(tmp_path):
    write_dataset(tmp_path / "single", **OPTIONS)
    parts = [tmp_path / f"part{k}" for k in range(3)]
    for k, part in enumerate(parts):
        summary = write_dataset(part, shard=(k, 3), **OPTIONS)
        assert summary.pairs == 10 and json.loads((part / "meta.json").read_text())["shard"]["index"] == k
    merged = merge_shards(parts[::-1], tmp_path / "merged", progress=False)  # any order
    assert merged.pairs == 30
    assert files(tmp_path / "merged") == files(tmp_path / "single")
    again = merge_shards(parts, tmp_path / "merged", progress=False)  # resumable: nothing to redo
    assert again.skipped == 30


def test_shard_ranges_cover_every_pair_once_and_bad_shards_are_refused():
    ranges = [shard_range(1000, (k, 7)) for k in range(7)]
    assert ranges[0][0] == 0 and ranges[-1][1] == 1000
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    assert max(h - lo for lo, h in ranges) - min(h - lo for lo, h in ranges) <= 1
    for bad in ((3, 3), (-1, 2), (0, 0)):
        with pytest.raises(StereocalibError, match="shard"):
            shard_range(10, bad)
    with pytest.raises(StereocalibError, match="more parts"):
        shard_range(4, (0, 5))


def test_merge_refuses_missing_duplicate_unfinished_and_foreign_parts(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_dataset(a, shard=(0, 2), **OPTIONS)
    with pytest.raises(StereocalibError, match="missing 1"):
        merge_shards([a], tmp_path / "m", progress=False)
    with pytest.raises(StereocalibError, match="given twice 0"):
        merge_shards([a, a], tmp_path / "m", progress=False)
    write_dataset(b, shard=(1, 2), **{**OPTIONS, "seed": 4})
    with pytest.raises(StereocalibError, match="another run"):
        merge_shards([a, b], tmp_path / "m", progress=False)
    with pytest.raises(StereocalibError, match="holds another dataset"):  # resuming a shard as another shard
        write_dataset(a, shard=(1, 2), **OPTIONS)
    single = tmp_path / "single"
    write_dataset(single, **{**OPTIONS, "pairs": 4})
    with pytest.raises(StereocalibError, match="not a shard"):
        merge_shards([single], tmp_path / "m", progress=False)


def test_the_command_line_shards_and_merges(tmp_path):
    base = [sys.executable, "-m", "stereocalib", "generate", "--preset", "driving", "--pairs", "8", "--seed", "1"]
    base += ["--size", "32x16", "--quiet"]
    for k in range(2):
        part = ["--shard", f"{k}/2", "--out", str(tmp_path / f"p{k}")]
        r = subprocess.run([*base, *part], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "stereocalib", "generate", "--merge", str(tmp_path / "p0"), str(tmp_path / "p1")]
        + ["--out", str(tmp_path / "all"), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "all" / "meta.json").read_text())["complete"] is True
    assert len(list((tmp_path / "all" / "left").iterdir())) == 8
    r = subprocess.run([*base, "--shard", "2/2", "--out", str(tmp_path / "bad")], capture_output=True, text=True)
    assert r.returncode == 2 and "0 <= K < N" in r.stderr and "Traceback" not in r.stderr
