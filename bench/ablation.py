"""The ablation of issue 17: one factor at a time against SN-Baseline on the same `driving-episodes` data.

Run: ``python bench/ablation.py [--cells NAME ...] [--list]`` (resumable: a cell whose ``metrics.json`` exists is
skipped, a stopped training resumes from its ``last.ckpt``). Every cell trains on the benchmark's
``driving-episodes`` dataset of run size ``full`` (6,000 pairs at 224x112, test rigs never seen in training;
made by the benchmark's own generate step when missing), at the benchmark's settings unless the cell changes them:
backbone ``small``, network input 128x64, batch 32, 12 epochs, seed 0. Results: ``bench/results/ablation/<cell>/``
(the evaluation's files and ``cell.json`` with the commands) and the table ``bench/results/ablation/table.md``;
trained runs in ``bench/work/ablation/<cell>/``. The reference cell runs the benchmark's own ``sn-baseline``
commands (with another ``--out``), so it also checks that the benchmark row reproduces.

Real sets (``../shared/data/real`` and the bundled Middlebury motorcycle, for validation only, never trained on): each
cell's checkpoint also calibrates them through the one estimator (no refinement, nothing known), and the table gives
the median |fx error| per set (``<cell>/real.json``; skipped where the sets are absent).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from stereocalib.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "ablation"
WORK = ROOT / "bench" / "work"
CONFIGS = ROOT / "bench" / "ablation"
DATA = WORK / "data" / "driving-episodes-full"
REAL = ROOT.parent / "shared" / "data" / "real"
#: Short column names of the real sets of bench/real_data.py.
REAL_COLUMNS = {"kitti-odometry-00": "KITTI 00", "kitti-odometry-06": "KITTI 06", "middlebury-2021": "artroom2",
                "middlebury-2014": "motorcycle"}  # fmt: skip


@dataclass(frozen=True)
class Cell:
    """One ablation cell: a config (built-in name or a YAML in bench/ablation/) and the factor it changes."""

    name: str
    factor: str
    config: str
    epochs: int = 12
    seed: int = 0
    input_size: str = "128x64"
    backbone: str = "small"
    preset: str = "driving"  # the training data's preset
    test: str = "driving"  # the test data's preset (its episodes split; the same 50 rigs for every preset)


CELLS = (
    Cell("sn-baseline", "reference: SN-Baseline, 15 outputs (the benchmark's cell)", "sn-baseline"),
    Cell(
        "abl-rig-outputs", "outputs: the 11 rig parameters (no reference-pixel disparity, X, Y, Z)", "abl-rig-outputs"
    ),
    Cell("abl-augment", "training augmentation: photometric and the centred zoom", "abl-augment"),
    Cell(
        "abl-plain",
        "renderer: plain streets (no trees, parked cars, haze or clouds), trained and tested there",
        "sn-baseline",
        preset="plain",
        test="plain",
    ),  # fmt: skip
    Cell(
        "abl-core-backbone",
        "backbone trained by fx, fy, pitch, height and baseline only (the other 10 outputs are stop-gradient probes)",
        "abl-core-backbone",
    ),
    Cell("sn-baseline-seed1", "training seed 1 (run-to-run noise)", "sn-baseline", seed=1),
    Cell("sn-baseline-seed2", "training seed 2 (run-to-run noise)", "sn-baseline", seed=2),
    Cell(
        "abl-varied",
        "training data: the `varied` preset (same rigs, randomised streets and light)",
        "sn-baseline",
        preset="varied",
    ),  # fmt: skip
    Cell(
        "abl-pretrained",
        "backbone: ImageNet-initialised EfficientNet-Lite0 instead of the small CNN",
        "abl-pretrained",
        backbone="efficientnet_lite0",
    ),
    *(
        Cell(
            f"abl-pretrained-seed{k}",
            f"abl-pretrained with training seed {k} (its run-to-run noise)",
            "abl-pretrained",
            seed=k,
            backbone="efficientnet_lite0",
        )
        for k in (1, 2)
    ),
    Cell(
        "fix-pretrained-hide",
        "the pretrained backbone with the upper or lower part of half the training pairs flattened (augment.hide)",
        "fix-pretrained-hide",
        backbone="efficientnet_lite0",
    ),
    Cell(
        "fix-pretrained-varied",
        "the pretrained backbone trained on the `varied` preset (randomised streets, open land, light), tested on "
        "`driving`",
        "abl-pretrained",
        backbone="efficientnet_lite0",
        preset="varied",
    ),
    Cell("sn-cpl-a", "loss: CPL-A (the paper's) instead of the baseline MAE", "sn-cpl-a"),
    Cell("abl-cpl-dense", "loss: CPL-A with 16 points a sample instead of the one reference pixel", "abl-cpl-dense"),
    Cell("abl-constant-lr", "constant learning rate (the paper's) instead of one-cycle", "abl-constant-lr"),
    Cell("abl-no-mirror", "no mirror-and-swap augmentation", "abl-no-mirror"),
    Cell(
        "sn-baseline-224",
        "network input 224x112 (full resolution) instead of 128x64",
        "sn-baseline",
        input_size="224x112",
    ),
    Cell("sn-baseline-40ep", "40 epochs instead of 12", "sn-baseline", epochs=40),
    Cell(
        "fix-pretrained-augment",
        "remedies together: the ImageNet EfficientNet-Lite0 with photometric and zoom augmentation",
        "fix-pretrained-augment",
        backbone="efficientnet_lite0",
    ),
    Cell(
        "abl-prototype",
        "the prototype's problem and budget: `prototype` preset (plain streets, a new rig a pair, no yaw, roll or "
        "lateral offset), 40 epochs, trained and tested there",
        "sn-baseline",
        epochs=40,
        preset="prototype",
        test="prototype",
    ),
)


def _config_arg(cell: Cell) -> str:
    path = CONFIGS / f"{cell.config}.yaml"
    return str(path.relative_to(ROOT)) if path.is_file() else cell.config


def _data(preset: str) -> Path:
    """The 6,000-pair episodes-split dataset of ``preset`` (the benchmark's ``driving-episodes`` for ``driving``)."""
    return DATA if preset == "driving" else WORK / "data" / f"{preset}-episodes-full"


def ensure_data(preset: str) -> None:
    """Make (or resume) the dataset of ``preset`` with the benchmark's own generate step (run size ``full``, seed 0,
    2 workers; the driving renders are reused from a finished driving-frames dataset when there is one)."""
    from stereocalib.benchmark.protocols import PROTOCOLS, SIZES
    from stereocalib.benchmark.runner import BenchmarkRunner

    if preset == "driving":
        runner = BenchmarkRunner(SIZES["full"], RESULTS, WORK, CONFIGS, workers=2, log=lambda _line: None)
        runner.dataset(PROTOCOLS["driving-episodes"])
        return
    meta = _data(preset) / "meta.json"
    if meta.exists() and json.loads(meta.read_text()).get("complete"):
        return
    full, out = SIZES["full"], str(_data(preset).relative_to(ROOT))
    split = PROTOCOLS["driving-episodes"].split
    args = ["generate", "--preset", preset, "--pairs", str(full.pairs), "--size", full.size["driving"], "--seed", "0",
            "--split", split, "--workers", "2", "--out", out, "--quiet"]  # fmt: skip
    stereocalib_cli(args, WORK / "logs" / f"generate-{preset}.log")


def _commands(cell: Cell) -> list[list[str]]:
    run = WORK / "ablation" / cell.name
    train = ["train", "--config", _config_arg(cell), "--data", str(_data(cell.preset).relative_to(ROOT)), "--out",
             str(run.relative_to(ROOT)), "--max-epochs", str(cell.epochs), "--batch-size", "32", "--split", "episodes",
             "--seed", str(cell.seed), "--backbone", cell.backbone, "--input-size", cell.input_size]  # fmt: skip
    out = (RESULTS / cell.name).relative_to(ROOT)
    evaluate = ["evaluate", "--checkpoint", str((run / "best.ckpt").relative_to(ROOT)), "--data",
                str(_data(cell.test).relative_to(ROOT)), "--split", "test", "--out", str(out)]  # fmt: skip
    return [train, evaluate]


def stereocalib_cli(args: list[str], log: Path) -> None:
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"\n$ stereocalib {' '.join(args)}\n")
        fh.flush()
        code = subprocess.call(
            [sys.executable, "-m", "stereocalib", *args], cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT
        )
    if code:
        sys.exit(f"ablation: stereocalib {args[0]} failed (exit {code}); see {log}")


def run_cell(cell: Cell) -> None:
    out = RESULTS / cell.name
    if (out / "metrics.json").exists():
        return
    for preset in {cell.test, cell.preset}:
        ensure_data(preset)
    print(f"[{cell.name}] {cell.factor}", flush=True)
    t0 = time.time()
    train, evaluate = _commands(cell)
    run = WORK / "ablation" / cell.name
    if not (run / "done").exists():
        stereocalib_cli(train + (["--resume"] if (run / "last.ckpt").exists() else []), run.parent / f"{cell.name}.log")
        atomic_write_text(run / "done", time.strftime("%Y-%m-%d %H:%M:%S\n"))
    stereocalib_cli(evaluate, run.parent / f"{cell.name}.log")
    commands = [" ".join(["stereocalib", *c]) for c in (train, evaluate)]
    record = {"cell": cell.name, "factor": cell.factor, "commands": commands, "seconds": round(time.time() - t0, 1)}
    atomic_write_text(out / "cell.json", json.dumps(record, indent=2) + "\n")


def real_errors(checkpoint: Path) -> dict[str, dict[str, float]]:
    """Median |error| of fx and baseline [%] per real set for the network of ``checkpoint`` (network row: no
    refinement, nothing known); empty where the real sets are absent."""
    from real_data import errors, real_sets

    from stereocalib.inference.calibrator import Calibrator

    if not REAL.is_dir():
        return {}
    calibrator = Calibrator.load(checkpoint)
    out = {}
    for s in real_sets(REAL):
        found = [errors(calibrator.predict(left, right), s["truth"]) for _name, left, right in s["pairs"]]
        key = next(k for k in REAL_COLUMNS if s["name"].startswith(k))
        out[key] = {n: float(np.median([e[n] for e in found])) for n in ("fx", "baseline")} | {"pairs": len(found)}
    return out


def _write_train(cell: Cell) -> None:
    """Evaluate the cell's network on its own training split (the rigs it was trained on), into ``<cell>/train/``:
    the gap to the test split is what the unseen rigs cost."""
    run = WORK / "ablation" / cell.name
    out = RESULTS / cell.name / "train"
    if (out / "metrics.json").exists() or not (run / "best.ckpt").exists():
        return
    data = _data(cell.preset).relative_to(ROOT)
    args = ["evaluate", "--checkpoint", str((run / "best.ckpt").relative_to(ROOT)), "--data", str(data),
            "--split", "train", "--out", str(out.relative_to(ROOT))]  # fmt: skip
    stereocalib_cli(args, run.parent / f"{cell.name}.log")


def _write_real(cell: Cell) -> None:
    run = WORK / "ablation" / cell.name
    path = RESULTS / cell.name / "real.json"
    if path.exists() or not (run / "best.ckpt").exists() or not REAL.is_dir():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        path,
        json.dumps(
            {"checkpoint": str((run / "best.ckpt").relative_to(ROOT)), **real_errors(run / "best.ckpt")}, indent=1
        )
        + "\n",
    )


def summary(folder: Path) -> dict[str, float]:
    """The table's numbers from a cell's evaluation: fx NMAE and median relative error, HFoV median error and
    fraction within 5 deg, baseline and height (tz) median errors."""
    metrics = json.loads((folder / "metrics.json").read_text())
    p = pd.read_csv(folder / "predictions.csv")

    def hfov(fx: pd.Series) -> np.ndarray:
        return np.degrees(2 * np.arctan(p["width"] / (2 * fx)))

    return {
        "fx_nmae": metrics["nmae"]["fx"],
        "fx_median_pct": 100 * float(np.median(np.abs(p["pred_fx"] / p["true_fx"] - 1))),
        "hfov_median_deg": float(np.median(np.abs(hfov(p["pred_fx"]) - hfov(p["true_fx"])))),
        "hfov_within_5": metrics["hfov_acc"]["5"],
        "baseline_median_cm": 100 * metrics["median_ae"]["baseline"],
        "height_median_cm": 100 * metrics["median_ae"]["tz"],
        "n": metrics["n"],
    }


def write_table() -> None:
    rows = []
    for cell in CELLS:
        folder = RESULTS / cell.name
        if (folder / "metrics.json").exists():
            _write_real(cell)
            _write_train(cell)
            train = summary(folder / "train") if (folder / "train" / "metrics.json").exists() else {}
            real_path = RESULTS / cell.name / "real.json"
            real = json.loads(real_path.read_text()) if real_path.exists() else {}
            fx_real = {REAL_COLUMNS[k]: real[k]["fx"] for k in REAL_COLUMNS if k in real}
            own = {"train_fx_nmae": train.get("fx_nmae"), "train_hfov_within_5": train.get("hfov_within_5")}
            rows.append({"cell": cell.name, "factor": cell.factor, **summary(folder), "real_fx_pct": fx_real, **own})
    lines = [
        "# Ablation on `driving-episodes` (issue 17)\n",
        "Generated by `python bench/ablation.py`. Test split: 600 `driving` pairs of 50 rigs never seen in training "
        "(the same rigs in `plain` streets for abl-plain; for abl-prototype 600 `prototype` pairs of 600 unseen rigs); "
        "SN with the `small` backbone, input 128x64, batch 32, 12 epochs, seed 0 unless the factor says otherwise; "
        "one seed a cell (the seed rows give the run-to-run spread). Commands per cell in `<cell>/cell.json`.\n",
        "Train-rig columns: the same network on its own training split (the rigs it was trained on); the gap to the "
        "test columns is what unseen rigs cost.\n",
        "Real columns: median |fx error| [%] of the network alone on KITTI 00 (5 colour pairs), KITTI 06 (11 grey "
        "pairs), Middlebury 2021 artroom2 and 2014 motorcycle (one pair each).\n",
        "| cell | factor | fx NMAE | fx median err [%] | HFoV median err [deg] | HFoV within 5 deg "
        "| baseline median [cm] | height median [cm] | train rigs: fx NMAE | train rigs: HFoV within 5 deg | "
        + " | ".join(f"{c} fx [%]" for c in REAL_COLUMNS.values())
        + " |",
        "|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(REAL_COLUMNS),
    ]

    def num(value: float | None, digits: int) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    for r in rows:
        lines.append(
            f"| {r['cell']} | {r['factor']} | {r['fx_nmae']:.3f} | {r['fx_median_pct']:.1f} | "
            f"{r['hfov_median_deg']:.2f} | {r['hfov_within_5']:.2f} | {r['baseline_median_cm']:.1f} | "
            f"{r['height_median_cm']:.1f} | {num(r['train_fx_nmae'], 3)} | {num(r['train_hfov_within_5'], 2)} | "
            + " | ".join(f"{r['real_fx_pct'][c]:.0f}" if c in r["real_fx_pct"] else "-" for c in REAL_COLUMNS.values())
            + " |"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS / "table.md", "\n".join(lines) + "\n")
    clean = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()} for r in rows]
    atomic_write_text(RESULTS / "table.json", json.dumps(clean, indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description="issue 17's ablation on driving-episodes (resumable)")
    ap.add_argument(
        "--cells", nargs="+", help="run only these cells, in this order (default: all, in the table's order)"
    )
    ap.add_argument("--list", action="store_true", help="list the cells and their commands, run nothing")
    args = ap.parse_args()
    by_name = {c.name: c for c in CELLS}
    unknown = set(args.cells or ()) - set(by_name)
    if unknown:
        sys.exit(f"ablation: unknown cells {', '.join(sorted(unknown))} (known: {', '.join(by_name)})")
    chosen = [by_name[n] for n in args.cells] if args.cells else list(CELLS)  # run in the order given
    for cell in chosen:
        if args.list:
            print(f"{cell.name}: {cell.factor}")
            for c in _commands(cell):
                print("  stereocalib " + " ".join(c))
            continue
        run_cell(cell)
        write_table()
    if not args.list:
        write_table()


if __name__ == "__main__":
    main()
