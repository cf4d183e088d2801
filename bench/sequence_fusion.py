"""How much fusing N frames of one drive improves over one frame, on synthetic test episodes.

Each test episode of a synthetic dataset (rigs never seen in training with the `episodes` split) is a drive
with one rig. Every frame is calibrated on its own (``Calibrator.predict``); then windows of N consecutive
frames are fused (``Calibrator.fuse``: inverse-variance weights, see stereocalib.inference.uncertainty). For each N the
mean and median absolute errors of fx (%), baseline (%), pitch (deg) and height tz (m) over all windows are
printed and written to --out (JSON, atomically).

Usage: python bench/sequence_fusion.py --data DIR --out FILE [--model CKPT_OR_DIR] [--windows 1,2,5,10]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stereocalib.atomic import atomic_write_text
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator


def error_row(calibration, truth) -> dict[str, float]:
    rig = calibration.rig
    return {
        "fx_pct": 100 * abs(rig.fx / truth.fx - 1),
        "baseline_pct": 100 * abs(rig.baseline / truth.baseline - 1),
        "pitch_deg": abs(math.degrees(rig.pitch - truth.pitch)),
        "tz_m": abs(rig.tz - truth.tz),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="synthetic dataset folder (episodes split)")
    parser.add_argument("--out", required=True, help="results JSON")
    parser.add_argument("--model", help="checkpoint or shipped-model folder (default: the shipped model)")
    parser.add_argument("--windows", default="1,2,5,10", help="frames fused per window")
    parser.add_argument("--split", default="test")
    args = parser.parse_args()
    cal = Calibrator.load(args.model)
    ds = SyntheticDataset(args.data, split=args.split)
    episodes: dict[int, list[tuple[int, object, object]]] = {}
    for i, row in enumerate(tqdm(ds.labels.to_dict("records"), desc="frames", unit="pair")):
        sample = ds.load(i)
        rgb = [(sample[k].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for k in ("left", "right")]
        episodes.setdefault(int(row["episode"]), []).append((int(row["frame"]), cal.predict(*rgb), sample["rig"]))
    results = {}
    for n in (int(w) for w in args.windows.split(",")):
        rows = []
        for frames in episodes.values():
            frames.sort(key=lambda f: f[0])
            for start in range(0, len(frames) - n + 1, n):
                window = frames[start : start + n]
                fused = cal.fuse([f[1] for f in window]) if n > 1 else window[0][1]
                rows.append(error_row(fused, window[0][2]))
        if not rows:
            continue
        results[str(n)] = {
            "windows": len(rows),
            **{f"mean_{k}": float(np.mean([r[k] for r in rows])) for k in rows[0]},
            **{f"median_{k}": float(np.median([r[k] for r in rows])) for k in rows[0]},
        }
    meta = {
        "data": str(args.data),
        "split": args.split,
        "model": args.model or "shipped",
        "episodes": len(episodes),
        "pairs": len(ds),
        "windows": results,
    }
    atomic_write_text(Path(args.out), json.dumps(meta, indent=2) + "\n")
    print(f"{'N':>3} {'windows':>8} {'fx %':>8} {'baseline %':>11} {'pitch deg':>10} {'tz m':>8}   (mean; median)")
    for n, r in results.items():
        print(
            f"{n:>3} {r['windows']:>8} {r['mean_fx_pct']:>8.2f} {r['mean_baseline_pct']:>11.2f} "
            f"{r['mean_pitch_deg']:>10.3f} {r['mean_tz_m']:>8.3f}   ({r['median_fx_pct']:.2f}; "
            f"{r['median_baseline_pct']:.2f}; {r['median_pitch_deg']:.3f}; {r['median_tz_m']:.3f})"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
