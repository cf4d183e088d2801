"""Rendered raw drives: the right camera's pose recovered with both lenses known (issue 31, must-show 6, part).

    python bench/raw_rendered.py [--drives 5] [--preset raw] [--out bench/results/raw_rendered]

Each drive is one episode of the ``raw`` (or ``raw-fisheye``) preset (24 frames, 752x480, a turn; render seed 3,
rigs never used for training), rendered by ``stereocalib generate`` (resumable). ``calibrate_raw`` runs on the
drive's raw SIFT features with both lenses held at the truth of ``camera/<id>.yml``; the errors are the angle of
R_est R_true^T and the angle between the T directions. Results per drive as they finish (``drives.jsonl``, a rerun
skips what is done), then ``summary.md`` / ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from stereocalib.atomic import atomic_write_text
from stereocalib.core.images import read_pair
from stereocalib.io.opencv import read_raw
from stereocalib.refine.adjustment import RawModel
from stereocalib.refine.rawrig import calibrate_raw, raw_features

ROOT = Path(__file__).resolve().parents[1]
FRAMES = 24
SEED = 3


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--drives", type=int, default=5)
    p.add_argument("--preset", default="raw", choices=("raw", "raw-fisheye"))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--work", type=Path, default=ROOT / "bench" / "work")
    p.add_argument("--machine", default=f"{os.cpu_count()}-core CPU (this project's dev machine)")
    args = p.parse_args()
    out = args.out or ROOT / "bench" / "results" / f"{args.preset.replace('-', '_')}_rendered"
    data = args.work / "data" / f"{args.preset}-s{SEED}"
    exe = Path(sys.executable).with_name("stereocalib")
    subprocess.run([exe, "generate", "--preset", args.preset, "--pairs", str(FRAMES * args.drives), "--seed",
                    str(SEED), "--out", str(data), "--workers", "1", "--quiet"], check=True)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    log = out / "drives.jsonl"
    done = {r["drive"]: r for r in map(json.loads, log.read_text().splitlines())} if log.exists() else {}
    for e in range(args.drives):
        if e in done:
            continue
        ids = [f"{i:06d}" for i in range(e * FRAMES, (e + 1) * FRAMES)]
        truth = read_raw(data / "camera" / f"{ids[0]}.yml")
        t0 = time.perf_counter()
        frames = [raw_features(*read_pair(data / "left" / f"{i}.png", data / "right" / f"{i}.png")) for i in ids]
        known = [n for n in RawModel(truth.model).names if n.startswith(("left.", "right."))]
        r = calibrate_raw(frames, truth.left, truth.right, known=known)
        rotation_error = math.degrees(np.linalg.norm(cv2.Rodrigues(r.R @ truth.R.T)[0]))
        cos = float(np.clip(r.T @ truth.T / np.linalg.norm(truth.T), -1.0, 1.0))
        row = {"drive": e, "truth_rotation_deg": math.degrees(np.linalg.norm(cv2.Rodrigues(truth.R)[0])),
               "rotation_error_deg": rotation_error, "rotation_sigma_deg": r.diagnostics["rotation_sigma_deg"],
               "direction_error_deg": math.degrees(math.acos(cos)), "pairs": r.diagnostics["pairs"],
               "rms_px": r.diagnostics["rms_px"], "seconds": time.perf_counter() - t0}  # fmt: skip
        with log.open("a") as f:
            f.write(json.dumps(row) + "\n")
        done[e] = row
        print(f"drive {e}: rotation error {rotation_error:.4f} deg, {row['seconds']:.0f} s", flush=True)
    rows = [done[e] for e in sorted(done)]
    summary = {
        "preset": args.preset,
        "drives": len(rows),
        "rotation_error_deg_median": statistics.median(r["rotation_error_deg"] for r in rows),
        "rotation_error_deg_max": max(r["rotation_error_deg"] for r in rows),
        "direction_error_deg_median": statistics.median(r["direction_error_deg"] for r in rows),
        "rotation_within_3_sigma": sum(r["rotation_error_deg"] <= 3 * r["rotation_sigma_deg"] for r in rows),
        "rows": rows,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    lines = [
        f"# Rendered {args.preset} drives: the rig's pose with both lenses known",
        "",
        f"Command: `python bench/raw_rendered.py --drives {args.drives} --preset {args.preset}`; machine: "
        f"{args.machine}. Render seed {SEED}, one run.",
        "",
        "| drive | true rotation [deg] | rotation error [deg] | sigma [deg] | T direction error [deg] | pairs | s |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {r['drive']} | {r['truth_rotation_deg']:.2f} | {r['rotation_error_deg']:.4f} | "
            f"{r['rotation_sigma_deg']:.4f} | {r['direction_error_deg']:.3f} | {r['pairs']} | {r['seconds']:.0f} |"
            for r in rows
        ),  # fmt: skip
        "",
        f"Median rotation error {summary['rotation_error_deg_median']:.4f} deg (max "
        f"{summary['rotation_error_deg_max']:.4f}); within 3 sigma on {summary['rotation_within_3_sigma']} of "
        f"{len(rows)}; median T direction error {summary['direction_error_deg_median']:.3f} deg.",
    ]
    atomic_write_text(out / "summary.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
