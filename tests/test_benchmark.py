"""`stereocalib benchmark` end to end at a tiny size: cells, resumption, tables with the paper's numbers."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from stereocalib.benchmark.tables import load_results, protocol_tables, split_gap_table
from stereocalib.cli import main
from stereocalib.synth.writer import read_labels, read_meta

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "stereocalib" / "assets" / "configs"


def test_quick_benchmark_runs_resumes_and_writes_tables(tmp_path, capsys):
    args = [
        "benchmark",
        "--quick",
        "--pairs",
        "40",
        "--max-epochs",
        "1",
        "--batch-size",
        "8",
        "--protocols",
        "driving-episodes",
        "--methods",
        "average,mn-cpl-a,geometric,shipped",
        "--results",
        str(tmp_path / "results"),
        "--work",
        str(tmp_path / "work"),
        "--configs",
        str(CONFIGS),
        "--workers",
        "1",
    ]
    assert main(args) == 0
    results = load_results(tmp_path / "results")
    assert set(results["driving-episodes"]) == {"average", "mn-cpl-a", "geometric", "shipped"}
    for method, metrics in results["driving-episodes"].items():
        assert metrics["method"] == method and metrics["split"] == "test" and metrics["n"] > 0
        cell = json.loads((tmp_path / "results" / "driving-episodes" / method / "cell.json").read_text())
        evaluated = method in ("geometric", "shipped")  # no training: geometry, or the packaged model
        first = f"stereocalib evaluate --method {method}" if evaluated else "stereocalib train"
        assert cell["size"] == "quick" and cell["commands"][0].startswith(first)
    tables = (tmp_path / "results" / "tables.md").read_text()
    assert "Table 1: NMAE" in tables and "| average |" in tables and "| mn-cpl-a |" in tables
    capsys.readouterr()
    foreign = tmp_path / "results" / "ablation" / "some-cell" / "metrics.json"  # another study's folder beside them
    foreign.parent.mkdir(parents=True)
    foreign.write_text('{"method": "x", "n": 1}')
    assert main(args) == 0  # a rerun skips every finished cell, and the tables leave other folders alone
    assert "ablation" not in (tmp_path / "results" / "tables.md").read_text()
    assert capsys.readouterr().err.count("done, skipping") == 4

    # Another training seed on the same data: its own run folder and results, a different network.
    reseeded = args[:]
    reseeded[reseeded.index("--methods") + 1] = "mn-cpl-a"
    reseeded[reseeded.index("--results") + 1] = str(tmp_path / "seed1")
    assert main([*reseeded, "--train-seed", "1"]) == 0
    cell = json.loads((tmp_path / "seed1" / "driving-episodes" / "mn-cpl-a" / "cell.json").read_text())
    assert cell["seed"] == 0 and cell["train_seed"] == 1 and "--seed 1" in cell["commands"][0]
    assert (tmp_path / "work" / "runs" / "quick" / "driving-episodes-seed1" / "mn-cpl-a" / "best.ckpt").is_file()
    before, after = (
        (root / "driving-episodes" / "mn-cpl-a" / "predictions.csv").read_text()
        for root in (tmp_path / "results", tmp_path / "seed1")
    )
    assert before != after


def test_frames_protocol_reuses_the_episodes_renders_and_tables_compare_them(tmp_path):
    work = tmp_path / "work"
    args = ["benchmark", "--quick", "--pairs", "40", "--batch-size", "8",
            "--protocols", "driving-episodes,driving-frames", "--methods", "average",
            "--results", str(tmp_path / "results"), "--work", str(work),
            "--configs", str(CONFIGS), "--workers", "1"]  # fmt: skip
    assert main(args) == 0
    frames, episodes = work / "data" / "driving-frames-quick", work / "data" / "driving-episodes-quick"
    meta = read_meta(frames)
    assert meta["split"]["protocol"] == "frames" and meta["timings"]["resplit_from"] == str(episodes)
    assert os.path.samefile(frames / "left" / "000003.png", episodes / "left" / "000003.png")
    labels = {p: read_labels(d).set_index("id")["split"] for p, d in (("f", frames), ("e", episodes))}
    assert (labels["f"] != labels["e"]).any()  # really split again
    tables = (tmp_path / "results" / "tables.md").read_text()
    assert "`driving-frames` vs `driving-episodes`" in tables and "| average |" in tables.split("vs `driving")[-1]


def test_split_gap_table_divides_episodes_by_frames_error():
    def m(fx, pitch):
        return {"nmae": {"fx": fx, "pitch": None}, "median_ae": {"pitch": pitch, "tz": 0.1, "baseline": 0.02}}

    text = split_gap_table({"sn-cpl-a": m(0.1, 1.0), "only-frames": m(1, 1)}, {"sn-cpl-a": m(0.25, 2.0)})
    assert "| sn-cpl-a | 0.1 | 0.25 | 2.50 | 0.1 | 0.25 | 1 | 2 | 10 | 10 | 2 | 2 |" in text
    assert "only-frames" not in text


def test_tables_put_the_paper_beside_cvgl_results():
    metrics = {
        "nmae": {"fx": 0.1},
        "nmae_paper": {"fx": 0.1},
        "hfov_acc": {str(t): 0.5 for t in range(6)},
        "auc": {"1": 0.1, "5": 0.4, "10": 0.6},
        "mae": {"fx": 1.0},
        "median_ae": {"fx": 0.8},
        "n": 10,
    }
    text = protocol_tables(Path("/nonexistent"), "cvgl-frames", {"mn-cpl-a": metrics})
    assert "paper: mn-cpl-a" in text and "0.005" in text  # the paper's Table 1 MN-CPL-A fx
    assert "| mn-cpl-a | 0.1 | 0.5 | - |" in text  # headline: fx NMAE, HFoV within 5 deg, pitch not estimated


def test_shipped_model_is_refused_where_its_test_images_or_labels_are_not_its_own(tmp_path):
    from stereocalib.benchmark.protocols import PROTOCOLS, SIZES
    from stereocalib.benchmark.runner import BenchmarkRunner
    from stereocalib.errors import StereocalibError

    runner = BenchmarkRunner(SIZES["quick"], tmp_path / "results", tmp_path / "work", CONFIGS, log=lambda _: None)
    for protocol in ("driving-frames", "cvgl-frames"):
        with pytest.raises(StereocalibError, match=f"{protocol}: no shipped row"):
            runner.cell(PROTOCOLS[protocol], "shipped")
    assert not (tmp_path / "work").exists()  # refused before rendering anything


def test_unknown_protocol_is_one_line_error(capsys):
    assert main(["benchmark", "--protocols", "kitti-frames", "--configs", str(CONFIGS)]) == 2
    err = capsys.readouterr().err
    assert "unknown protocol" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("method", ["average", "deep-homo", "deep-calib"])
def test_comparison_configs_exist(method):
    assert (CONFIGS / f"{method}.yaml").is_file()
