"""Network calibration on real KITTI odometry pairs: single-frame and N-frame fused errors of fx and baseline.

The pairs are KITTI odometry sequence 00's first consecutive colour frames (cameras 2 and 3, 1241x376), whose
calib.txt gives the truth: fx = 718.856 px, colour baseline 0.5323 m. Each frame is calibrated on its own, then
every window of N consecutive frames (N = 1 .. all) is fused (``Calibrator.fuse``, inverse-variance weights);
for each N the mean absolute error over the windows is reported, with the mean claimed 1-sigma beside it (if
the sigmas are honest and errors Gaussian, the mean absolute error is about 0.8 sigma; with 5 frames of one
drive this is a rough check only). Also the HFoV error in degrees.
Writes JSON to --out (atomically).

Usage: python bench/kitti_sequence.py --out FILE [--model CKPT_OR_DIR] [--data DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.inference.calibrator import Calibrator
from stereocalib.inference.sequence import match_pairs
from stereocalib.io import kitti

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "real" / "kitti_odometry_00"


def errors(calibration, truth, width: int) -> dict[str, float]:
    """Signed errors of fx (px, %), baseline (m, %) and HFoV (deg), with the calibration's claimed 1-sigmas."""
    rig, sigma = calibration.rig, calibration.sigma
    return {
        "fx": rig.fx,
        "fx_err_px": rig.fx - truth.fx,
        "fx_err_pct": 100.0 * (rig.fx / truth.fx - 1.0),
        "fx_sigma_px": sigma["fx"],
        "baseline": rig.baseline,
        "baseline_err_m": rig.baseline - truth.baseline,
        "baseline_err_pct": 100.0 * (rig.baseline / truth.baseline - 1.0),
        "baseline_sigma_m": sigma["baseline"],
        "hfov_err_deg": math.degrees(rig.hfov(width) - truth.hfov(width)),
    }


def mean_abs(rows: list[dict[str, float]], key: str) -> float:
    return sum(abs(r[key]) for r in rows) / len(rows)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="results JSON to write")
    parser.add_argument("--model", help="checkpoint or shipped-model folder (default: the shipped model)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="KITTI odometry sequence folder")
    args = parser.parse_args(argv)
    truth = kitti.read(args.data / "calib.txt", cameras=(2, 3))
    pairs = match_pairs(args.data / "image_2", args.data / "image_3")
    calibrator = Calibrator.load(args.model)

    t0 = time.perf_counter()
    _, frames = calibrator.predict_sequence([(n, str(a), str(b)) for n, a, b in pairs], progress=False)
    seconds = time.perf_counter() - t0
    rigs = [f.calibration for f in frames if f.calibration is not None]
    width = rigs[0].image_size[0]
    per_frame = [{"frame": f.name, **errors(f.calibration, truth, width)} for f in frames if f.calibration is not None]

    keys = (
        "fx_err_px",
        "fx_err_pct",
        "fx_sigma_px",
        "baseline_err_m",
        "baseline_err_pct",
        "baseline_sigma_m",
        "hfov_err_deg",
    )
    fused = {}
    print(
        f"{'frames':>6} {'windows':>7} {'|fx err| px':>12} {'%':>6} {'sigma px':>9} {'|b err| m':>10} {'%':>6} "
        f"{'sigma m':>8} {'|hfov err| deg':>15}"
    )
    for n in range(1, len(rigs) + 1):
        windows = [errors(calibrator.fuse(rigs[i : i + n]), truth, width) for i in range(len(rigs) - n + 1)]
        fused[str(n)] = {"windows": len(windows), **{k: mean_abs(windows, k) for k in keys}}
        if n == len(rigs):
            fused[str(n)]["estimate"] = windows[0]
        r = fused[str(n)]
        print(
            f"{n:>6} {len(windows):>7} {r['fx_err_px']:12.1f} {r['fx_err_pct']:6.1f} {r['fx_sigma_px']:9.1f} "
            f"{r['baseline_err_m']:10.4f} {r['baseline_err_pct']:6.1f} {r['baseline_sigma_m']:8.4f} "
            f"{r['hfov_err_deg']:15.2f}"
        )

    results = {
        "dataset": args.data.name,
        "image_size": list(rigs[0].image_size),
        "model": args.model or "shipped",
        "uncertainty_source": calibrator.stats.source,
        "truth": {"fx": truth.fx, "baseline": truth.baseline},
        "note": "mean absolute errors over all windows of N consecutive frames; *_sigma: the mean claimed 1-sigma",
        "frames": per_frame,
        "skipped": [f.name for f in frames if f.calibration is None],
        "single_frame": fused["1"],
        "fused": fused,
        "seconds_per_frame": seconds / len(frames),
    }
    atomic_write_text(args.out, json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return results


if __name__ == "__main__":
    main()
