"""Issue 17's seed variance: the headline rows of `driving-episodes` trained with 3 seeds, mean +- std.

Run: ``python bench/seeds.py [--seeds 1 2] [--methods ...] [--table-only]`` (resumable: it is the benchmark runner,
so a finished cell is skipped and a stopped training resumes from its ``last.ckpt``).

Rows trained here (:data:`METHODS`): seed 0 is the benchmark's own cell (``bench/results/driving-episodes/<method>/``);
seeds 1 and 2 retrain the same method on the same data (``stereocalib benchmark --protocols driving-episodes
--train-seed K --results bench/results/seeds/seed<K>``: the dataset seed stays 0, so the data and the 50 unseen test
rigs are the same; only the initialisation and the batch order change). ``hybrid`` refines the same seed's
``sn-cpl-a``. Rows whose seeds the ablation trains (:data:`FROM_ABLATION`: the shipped model's recipe and the best
SN row, ``bench/ablation.py`` cells ``<cell>`` and ``<cell>-seed<K>`` on the same data and test rigs) are read from
``bench/results/ablation/``. The table ``bench/results/seeds/table.md`` gives mean +- std (sample std, ddof 1) over
the seeds present, and the seeds it used.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from ablation import REAL_COLUMNS, ROOT, WORK, real_errors, summary
from ablation import RESULTS as ABLATION

from stereocalib.atomic import atomic_write_text

RESULTS = ROOT / "bench" / "results" / "seeds"
BENCHMARK = ROOT / "bench" / "results" / "driving-episodes"
#: Headline rows trained here: the paper's CPL-A SN (shipped until the pretrained backbone), the best MN row,
#: Deep-Homo, and hybrid (sn-cpl-a refined by geometry).
METHODS = ("sn-cpl-a", "mn-cpl-a", "deep-homo", "hybrid")
#: Headline rows whose seeds are ablation cells: row name -> ablation cell (seed K > 0: ``<cell>-seed<K>``).
FROM_ABLATION = {
    "abl-pretrained (the shipped recipe)": "abl-pretrained",
    "sn-baseline (ablation reference)": "sn-baseline",
}
#: Table columns: key of :func:`summary` (or of the metrics' medians) -> header and digits.
COLUMNS = {
    "fx_nmae": ("fx NMAE", 3),
    "fx_median_pct": ("fx median err [%]", 1),
    "hfov_median_deg": ("HFoV median err [deg]", 2),
    "hfov_within_5": ("HFoV within 5 deg", 2),
    "pitch_median_deg": ("pitch median [deg]", 2),
    "baseline_median_cm": ("baseline median [cm]", 1),
    "height_median_cm": ("height median [cm]", 1),
    **{f"real_{k}": (f"{name} fx err [%]", 0) for k, name in REAL_COLUMNS.items()},
}


def cell_folder(method: str, seed: int) -> Path:
    if method in FROM_ABLATION:
        return ABLATION / (FROM_ABLATION[method] + ("" if seed == 0 else f"-seed{seed}"))
    return BENCHMARK / method if seed == 0 else RESULTS / f"seed{seed}" / "driving-episodes" / method


def checkpoint(method: str, seed: int) -> Path | None:
    """The trained network of a (method, seed) cell: the benchmark's run folder (absent on a machine that did not
    train it); None for hybrid (its network is sn-cpl-a's)."""
    if method == "hybrid":
        return None
    key = "driving-episodes" + ("" if seed == 0 else f"-seed{seed}")
    path = WORK / "runs" / "full" / key / method / "best.ckpt"
    return path if path.is_file() else None


def cell_numbers(folder: Path, method: str, seed: int) -> dict[str, float]:
    """The table's numbers of one cell; the real-set fx errors are computed once into ``real.json`` beside it."""
    metrics = json.loads((folder / "metrics.json").read_text())
    if method in FROM_ABLATION:  # the ablation writes each cell's real.json itself
        real_path, ckpt = folder / "real.json", None
    else:
        real_path = RESULTS / f"seed{seed}" / "driving-episodes" / method / "real.json"  # seed0: only this file
        ckpt = checkpoint(method, seed)
    if not real_path.exists() and ckpt is not None:
        found = real_errors(ckpt)
        if found:
            real_path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(
                real_path, json.dumps({"checkpoint": str(ckpt.relative_to(ROOT)), **found}, indent=1) + "\n"
            )
    real = json.loads(real_path.read_text()) if real_path.exists() else {}
    fx_real = {f"real_{k}": real[k]["fx"] for k in REAL_COLUMNS if k in real}
    return summary(folder) | {"pitch_median_deg": metrics["median_ae"]["pitch"]} | fx_real  # degrees in metrics


def run_seed(seed: int, methods: list[str]) -> None:
    """Train and evaluate ``methods`` with training seed ``seed`` through the benchmark runner."""
    cmd = [sys.executable, "-m", "stereocalib", "benchmark", "--protocols", "driving-episodes",
           "--methods", ",".join(methods), "--train-seed", str(seed), "--results",
           str((RESULTS / f"seed{seed}").relative_to(ROOT)), "--workers", "1"]  # fmt: skip
    print("$ stereocalib " + " ".join(cmd[3:]), flush=True)
    code = subprocess.call(cmd, cwd=ROOT)
    if code:
        print(f"seeds: seed {seed} had failing cells (exit {code}); the table uses what finished", file=sys.stderr)


def write_table(methods: list[str]) -> Path:
    rows = []
    for method in [*FROM_ABLATION, *methods]:
        found = {
            s: cell_numbers(cell_folder(method, s), method, s)
            for s in range(10)
            if (cell_folder(method, s) / "metrics.json").exists()
        }
        if not found:
            continue
        stats = {}
        for key in COLUMNS:
            values = np.array([found[s][key] for s in found if key in found[s]], dtype=float)
            if not len(values):
                stats[key] = None
                continue
            std = float(values.std(ddof=1)) if len(values) > 1 else None
            stats[key] = {"mean": float(values.mean()), "std": std, "values": [float(v) for v in values]}
        rows.append({"method": method, "seeds": sorted(found), **stats})
    lines = [
        "# Seed variance on `driving-episodes` (issue 17)\n",
        "Generated by `python bench/seeds.py`. Each row: the same method trained on the same data (dataset seed 0, "
        "600 test pairs of 50 rigs never seen in training) with the training seeds listed; mean +- sample std over "
        "them. Seed 0 is the benchmark's cell; `hybrid` refines the same seed's `sn-cpl-a`. The first two rows are "
        "`bench/ablation.py` cells (the same data and test rigs): the shipped model's "
        "recipe on 4,800 training pairs for 12 epochs (seed 0 was shipped before the scale run; the shipped network, "
        "that recipe on 24,000 pairs for 40 epochs, has one seed: the `shipped` row of `driving-episodes`) and the "
        "ablation's `sn-baseline` reference. Run size `full` (input 128x64, batch 32, 12 epochs; backbone `small`, "
        "EfficientNet-Lite0 for `abl-pretrained`). Real columns: "
        "median |fx error| of the network alone on each real set (`bench/ablation.py`'s sets), over the seeds "
        "whose network this machine holds (`<seed>/.../real.json`).\n",
        "| method | seeds | " + " | ".join(h for h, _ in COLUMNS.values()) + " |",
        "|---|---|" + "---|" * len(COLUMNS),
    ]
    for r in rows:
        cells = []
        for key, (_, digits) in COLUMNS.items():
            if r[key] is None:
                cells.append("-")
                continue
            m, s = r[key]["mean"], r[key]["std"]
            cells.append(f"{m:.{digits}f}" + ("" if s is None else f" +- {s:.{digits}f}"))
        lines.append(f"| {r['method']} | {', '.join(map(str, r['seeds']))} | " + " | ".join(cells) + " |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS / "table.md", "\n".join(lines) + "\n")
    atomic_write_text(RESULTS / "table.json", json.dumps(rows, indent=1) + "\n")
    return RESULTS / "table.md"


def main() -> None:
    ap = argparse.ArgumentParser(description="issue 17's seed variance on driving-episodes (resumable)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2], help="training seeds to add to seed 0")
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--table-only", action="store_true", help="only rewrite the table from the finished cells")
    args = ap.parse_args()
    if not args.table_only:
        for seed in args.seeds:
            if seed == 0:
                sys.exit(
                    "seeds: seed 0 is the benchmark's own cell (stereocalib benchmark --protocols driving-episodes)"
                )
            run_seed(seed, args.methods)
            write_table(args.methods)
    print(write_table(args.methods))


if __name__ == "__main__":
    main()
