"""The paper's Table 1 (cvgl-frames), reproduced with the recipe that ships (issue 33, must-show 4).

    python bench/cvgl_table.py [--cells bench/results/scale/cvgl-lite0/cvgl-frames,...]

Puts each given evaluation (a folder with ``metrics.json``; default: the shipped recipe retrained on the paper's
protocol by ``python bench/scale.py --protocol cvgl-frames --cell cvgl-lite0 --config
bench/ablation/abl-pretrained.yaml --backbone efficientnet_lite0 --input-size 112x112 --epochs 30``, and the
benchmark's own cvgl-frames cells) beside the paper's best method per parameter, in the paper's metric (the mean
|error| over the *signed* mean of the truth, truncated to 3 decimals) and in the honest NMAE (mean |error| over
mean |truth|).
A parameter counts as met when |signed| is at or below the paper's best |signed|. Written to
``bench/results/cvgl_table/table.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.benchmark.paper import published
from stereocalib.benchmark.tables import PAPER_PARAMS

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CELLS = ("bench/results/scale/cvgl-lite0/cvgl-frames", "bench/results/cvgl-frames/sn-baseline",
                 "bench/results/cvgl-frames/mn-cpl-a")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cells", default=",".join(DEFAULT_CELLS))
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "cvgl_table")
    args = p.parse_args()
    paper = published("nmae", "cvgl")
    best = {q: min((abs(v[q]), m, v[q]) for m, v in paper.items() if v.get(q) is not None) for q in PAPER_PARAMS}
    head = "| row | metric | " + " | ".join(PAPER_PARAMS) + " | met |"
    lines = [head, "|" + "---|" * (len(PAPER_PARAMS) + 3)]
    lines.append("| paper's best (" + ", ".join(sorted({b[1] for b in best.values()})) + ") | signed | "
                 + " | ".join(f"{best[q][2]:.3f}" for q in PAPER_PARAMS) + " | |")  # fmt: skip
    for cell in args.cells.split(","):
        metrics_path = ROOT / cell / "metrics.json"
        if not metrics_path.exists():
            print(f"{cell}: no metrics.json yet, skipped", file=sys.stderr)
            continue
        m = json.loads(metrics_path.read_text())
        signed, honest = m["nmae_paper"], m["nmae"]
        met = [q for q in PAPER_PARAMS if signed.get(q) is not None and abs(signed[q]) <= best[q][0]]
        name = cell.replace("bench/results/", "")
        lines.append(f"| {name} | signed | " + " | ".join(
            f"**{signed[q]:.3f}**" if q in met else f"{signed[q]:.3f}" for q in PAPER_PARAMS)
            + f" | {len(met)} / {len(PAPER_PARAMS)} |")  # fmt: skip
        lines.append(f"| {name} | honest NMAE | " + " | ".join(f"{honest[q]:.3f}" for q in PAPER_PARAMS) + " | |")
    text = (
        "Command: `python bench/cvgl_table.py`. The paper's metric divides the mean |error| by the signed mean of "
        "the truth: a parameter with negative values gets a negative score, and one whose truth changes sign "
        "(ty, averaging near 0) divides by a near-zero mean, so its score says nothing about its errors; where the "
        "truth keeps one sign it equals the honest NMAE (mean |error| over mean |truth|) up to the sign. A "
        "parameter counts as met when |score| is at or below the paper's best |score|.\n\n" + "\n".join(lines) + "\n"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "table.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
