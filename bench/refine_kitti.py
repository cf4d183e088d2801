"""Geometric refinement on real KITTI odometry pairs: camera height, pitch and roll from the ground plane.

The prior is the true calibration (fx, fy, u0, v0, baseline of the colour pair, cameras 2 and 3) with the
mount pose unknown, so pitch, roll and height come from the geometry alone. KITTI's camera sits about 1.65 m
above the road with pitch about 0 (no per-frame truth is published). Prints one row per frame and the
medians, and writes ``bench/results/refine-kitti/results.json`` (atomically).

Usage: python bench/refine_kitti.py [--data DIR] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np
from PIL import Image

from stereocalib.atomic import atomic_write_text
from stereocalib.io import kitti
from stereocalib.refine import refine

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "real" / "kitti_odometry_00"
DEFAULT_OUT = ROOT / "bench" / "results" / "refine-kitti" / "results.json"


def _load(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="KITTI odometry sequence folder")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results JSON to write")
    args = parser.parse_args(argv)
    lefts = sorted((args.data / "image_2").glob("*.png"))
    if not lefts:
        raise SystemExit(f"{args.data}: no image_2/*.png; pass --data with a KITTI odometry sequence folder")
    prior = kitti.read(args.data / "calib.txt", cameras=(2, 3))

    frames = []
    print(
        f"{'frame':>8} {'height m':>9} {'pitch deg':>10} {'roll deg':>9} {'inliers':>8} {'resid m':>8} "
        f"{'points':>7} {'s':>6}"
    )
    for left_path in lefts:
        left, right = _load(left_path), _load(args.data / "image_3" / left_path.name)
        t0 = time.perf_counter()
        result = refine(left, right, prior)
        seconds = time.perf_counter() - t0
        g = result.diagnostics["ground"]
        row = {
            "frame": left_path.stem,
            "tz": result.rig.tz,
            "pitch_deg": math.degrees(result.rig.pitch),
            "roll_deg": math.degrees(result.rig.roll),
            "reliable": g["reliable"],
            "reason": g["reason"],
            "inlier_ratio": g["inlier_ratio"],
            "residual_m": g["residual_m"],
            "n_points": g["n_points"],
            "sigma": {
                "pitch_deg": math.degrees(g["sigma"]["pitch"]),
                "roll_deg": math.degrees(g["sigma"]["roll"]),
                "tz": g["sigma"]["tz"],
            },
            "seconds": seconds,
            "seconds_matching": result.diagnostics["seconds_matching"],
        }
        frames.append(row)
        print(
            f"{row['frame']:>8} {row['tz']:9.3f} {row['pitch_deg']:10.3f} {row['roll_deg']:9.3f} "
            f"{row['inlier_ratio']:8.2f} {row['residual_m']:8.3f} {row['n_points']:7d} {seconds:6.2f}"
            + ("" if row["reliable"] else f"  not reliable: {row['reason']}")
        )

    median = {k: statistics.median(f[k] for f in frames) for k in ("tz", "pitch_deg", "roll_deg", "seconds")}
    print(
        f"{'median':>8} {median['tz']:9.3f} {median['pitch_deg']:10.3f} {median['roll_deg']:9.3f} "
        f"{'':>8} {'':>8} {'':>7} {median['seconds']:6.2f}"
    )
    results = {
        "dataset": str(args.data.name),
        "image_size": list(left.shape[1::-1]),
        "prior": {k: (v if math.isfinite(v) else None) for k, v in prior.to_dict().items()},
        "method": "stereocalib.refine.refine (SGBM + left-right check, RANSAC ground plane, upright prior)",
        "expected": {"tz": 1.65, "pitch_deg": 0.0},
        "frames": frames,
        "median": median,
    }
    atomic_write_text(args.out, json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return results


if __name__ == "__main__":
    main()
