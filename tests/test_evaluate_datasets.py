"""`stereocalib evaluate --dataset KIND --root DIR` end to end on a fixture of each published layout, and on the
synthetic format with the cross-town and synthesised-right options."""

from __future__ import annotations

import json

import pytest

import fixtures_real as fx
from stereocalib import datasets
from stereocalib.cli import main
from test_calibrator import make_checkpoint

# Images at least 32 px a side: evaluate runs the estimator `predict` uses, which refuses smaller pairs.
CASES = {
    "cvgl": fx.make_cvgl,
    "cityscapes": lambda root: fx.make_cityscapes(root, h=32, w=64),
    "tsinghua-daimler": lambda root: fx.make_tsinghua_daimler(root, h=32, w=64),
    "kitti-raw": lambda root: fx.make_kitti_raw(root, h=32, w=96),
    "kitti-2015": lambda root: fx.make_kitti_2015(root, h=32, w=96),
    "kitti-odometry": lambda root: fx.make_kitti_odometry(root, h=32, w=96),
    "middlebury": fx.make_middlebury_2021,
}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt", (64, 32))


@pytest.mark.parametrize("kind", sorted(CASES))
def test_evaluate_real_layout(kind, tmp_path, checkpoint, capsys):
    root = tmp_path / "root"
    CASES[kind](root)
    n = len(datasets.open(kind, root))
    out = tmp_path / "out"
    assert (
        main(
            [
                "evaluate",
                "--checkpoint",
                str(checkpoint),
                "--dataset",
                kind,
                "--root",
                str(root),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    ), capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == n > 0 and metrics["dataset"] == f"{kind}:{root}" and metrics["split"] == "all"
    assert metrics["nmae"]["fx"] is not None and metrics["n_valid"]["fx"] == n
    if kind.startswith("kitti"):  # KITTI gives no mount pose: skipped and counted, not scored
        assert metrics["n_valid"]["pitch"] == 0 and metrics["nmae"]["pitch"] is None
    assert (out / "predictions.csv").read_text().count("\n") == n + 1


def test_evaluate_arguments_are_checked(tmp_path, checkpoint, capsys):
    assert (
        main(["evaluate", "--checkpoint", str(checkpoint), "--dataset", "kitti-odometry", "--out", str(tmp_path)]) == 2
    )
    assert "--root" in capsys.readouterr().err
    assert main(["evaluate", "--out", str(tmp_path), "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1


def test_synthetic_towns_and_synth_right(tmp_path, checkpoint):
    from stereocalib.datasets.synthetic import SyntheticDataset
    from stereocalib.synth.writer import write_dataset

    root = tmp_path / "synth"
    write_dataset(root, "driving", 60, seed=2, size=(64, 32), split="frames", antialias=1, progress=False)
    towns = SyntheticDataset(root, split="test", towns=[2])
    assert len(towns) > 0 and all(towns.labels["town"] == 2)
    warped = SyntheticDataset(root, split="test", synth_right=True)[0]
    rendered = SyntheticDataset(root, split="test")[0]
    assert warped["meta"]["synth_right"] and not (warped["right"] == rendered["right"]).all()
    out = tmp_path / "out"
    assert (
        main(
            [
                "evaluate",
                "--checkpoint",
                str(checkpoint),
                "--data",
                str(root),
                "--towns",
                "2",
                "--synth-right",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == len(towns) and metrics["towns"] == [2] and metrics["synth_right"] is True
