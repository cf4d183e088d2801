"""What bounds the single-pair ground-plane refinement on unseen synthetic rigs (issue 30, must-show 4).

    python bench/refine_limits.py [--predictions bench/results/shipped-refine/predictions.csv]

The ground plane measures the horizon row v_h = v0 - fy tan(pitch) and the height in baselines, tz / b. So with
the network's v0 and baseline kept, a v0 error dv passes into pitch as atan(dv / fy), and a relative baseline error
into the height as tz db / b. This splits the refined errors of the committed `shipped-refine` evaluation into
those parts and what remains. Written to ``bench/results/refine_limits/results.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from stereocalib.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--predictions", type=Path, default=ROOT / "bench" / "results" / "shipped-refine" / "predictions.csv"
    )
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "refine_limits")
    args = p.parse_args()
    d = pd.read_csv(args.predictions)
    pitch = np.degrees(d.pred_pitch - d.true_pitch)
    from_v0 = np.degrees(np.arctan((d.pred_v0 - d.true_v0) / d.true_fy))
    tz = 100 * (d.pred_tz - d.true_tz)
    baseline = d.pred_baseline / d.true_baseline - 1
    from_baseline = 100 * d.true_tz * baseline
    rows = [
        ("pitch [deg]", np.median(np.abs(pitch)), np.corrcoef(pitch, from_v0)[0, 1], np.median(np.abs(from_v0)),
         np.median(np.abs(pitch - from_v0))),
        ("height [cm]", np.median(np.abs(tz)), np.corrcoef(tz, from_baseline)[0, 1], np.median(np.abs(from_baseline)),
         np.median(np.abs(tz - from_baseline))),
    ]  # fmt: skip
    lines = [
        f"Command: `python bench/refine_limits.py`; data: `{args.predictions.relative_to(ROOT)}` ({len(d)} test pairs, "
        f"median v0 error {np.median(np.abs(d.pred_v0 - d.true_v0)):.2f} px at median fy {d.true_fy.median():.0f} px, "
        f"median baseline error {100 * np.median(np.abs(baseline)):.1f} %).",
        "",
        "| refined error | median abs | correlation with the part the prior explains | that part, median abs | "
        "the rest, median abs |",
        "|---|---|---|---|---|",
        *(f"| {n} | {a:.2f} | {c:.2f} | {b:.2f} | {r:.2f} |" for n, a, c, b, r in rows),
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "results.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
