"""The `geometric` method on a synthetic driving dataset's episodes test split: pitch, roll and height errors.

Runs :func:`stereocalib.evaluation.refined.evaluate_geometric` (true intrinsics and baseline given; pitch, roll and
tz from the RANSAC ground plane of SGBM disparity) and prints median and mean errors. As a reference it also
prints the noise floor: the same ground fit, with the same prior, on the dataset's exact disparity maps (no stereo
matching). ``--out DIR`` writes the row's metrics.json and predictions.csv there.

Usage: python bench/refine_synthetic.py DATA [--split test] [--limit N] [--synth-right] [--out DIR]
(DATA from e.g. ``stereocalib generate --preset driving --pairs 300 --size 224x112 --split episodes --out DATA``)
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.evaluation.refined import evaluate_geometric, geometric_prior, pose_fallback, write_results
from stereocalib.refine import fit_ground


def _line(label: str, pitch_deg: np.ndarray, roll_deg: np.ndarray, tz_m: np.ndarray, extra: str = "") -> str:
    return (
        f"{label:<28} pitch {np.median(pitch_deg):6.3f} / {np.mean(pitch_deg):6.3f} deg   roll "
        f"{np.median(roll_deg):6.3f} / {np.mean(roll_deg):6.3f} deg   height {100 * np.median(tz_m):6.2f} / "
        f"{100 * np.mean(tz_m):6.2f} cm{extra}"
    )


def noise_floor(root: Path, split: str, limit: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Absolute pitch, roll (deg) and tz (m) errors of the ground fit on the exact disparity; failures count."""
    dataset = SyntheticDataset(root, split=split)
    prior_of = geometric_prior(pose_fallback(root))
    errors, failed = [], 0
    for i in range(len(dataset) if limit is None else min(limit, len(dataset))):
        sample = dataset[i]
        prior, _, _ = prior_of(sample, sample["left"], sample["right"])
        fit = fit_ground(sample["disparity"].numpy(), prior)
        truth = sample["rig"]
        failed += not fit.reliable
        errors.append(
            (
                abs(math.degrees(fit.pitch - truth.pitch)),
                abs(math.degrees(fit.roll - truth.roll)),
                abs(fit.tz - truth.tz),
            )
        )
    e = np.array(errors)
    return e[:, 0], e[:, 1], e[:, 2], failed


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="synthetic dataset folder (driving preset, episodes split)")
    parser.add_argument("--split", default="test", help="split to evaluate (default test)")
    parser.add_argument("--limit", type=int, default=None, help="only the first N pairs of the split")
    parser.add_argument("--synth-right", action="store_true", help="right views synthesised from left + disparity")
    parser.add_argument("--out", type=Path, default=None, help="folder for metrics.json and predictions.csv")
    args = parser.parse_args(argv)
    dataset = SyntheticDataset(args.data, split=args.split)
    meta = dataset.meta
    protocol = meta.get("split", {}).get("protocol")
    if meta.get("preset") != "driving" or protocol != "episodes":
        raise SystemExit(
            f"{args.data}: preset {meta.get('preset')!r}, split {protocol!r}; this bench wants a "
            "driving dataset generated with --split episodes"
        )
    size = "x".join(str(s) for s in meta["size"])
    print(
        f"{args.data}: driving, {size} px, {meta['pairs']} pairs, split {args.split}: {len(dataset)} pairs"
        f"{' (right views synthesised)' if args.synth_right else ''}"
    )

    t0 = time.perf_counter()
    metrics, predictions = evaluate_geometric(args.data, args.split, args.synth_right, args.limit, progress=False)
    seconds = time.perf_counter() - t0
    err = {k: np.abs(predictions[f"pred_{k}"] - predictions[f"true_{k}"]).to_numpy() for k in ("pitch", "roll", "tz")}
    print(f"{'':<28} (median / mean absolute error)")
    fallback = metrics["refine"]["n_fallback"]
    print(
        _line(
            "geometric (SGBM)",
            np.degrees(err["pitch"]),
            np.degrees(err["roll"]),
            err["tz"],
            f"   {fallback}/{metrics['n']} fell back, {seconds / metrics['n']:.2f} s/pair",
        )
    )
    pitch, roll, tz, failed = noise_floor(args.data, args.split, args.limit)
    print(_line("noise floor (exact disparity)", pitch, roll, tz, f"   {failed}/{len(pitch)} fits not reliable"))
    if metrics["refine"]["fallback_reasons"]:
        print("fallback reasons:", metrics["refine"]["fallback_reasons"])
    print(
        f"disparity at the reference pixel: median {metrics['median_ae']['disparity']:.3f} px, sources "
        f"{metrics['refine']['disparity_source']}"
    )
    if args.out is not None:
        print(f"wrote {write_results(args.out, metrics, predictions)}")
    return metrics


if __name__ == "__main__":
    main()
