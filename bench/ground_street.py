"""The ground plane on streets (issue 30, must-show 4): real drives and rendered `driving-episodes` test pairs.

    python bench/ground_street.py --label after
    PYTHONPATH=<a checkout of the code before>/src python bench/ground_street.py --label before

``--label`` names the code on the path; each label's parts are kept in ``<work>/<label>-<part>.json`` (the
synthetic predictions beside them, ``<label>-predictions-<method>.csv``) and a finished part is not run again
(resumable). Parts:

- ``real``: every pair of the real drives in ../shared/data/real (KITTI odometry 00 and 06, grayscale image_0/1;
  Karlsruhe 0023) the way a user runs ``predict --calib ... --refine``: the shipped network with the published fx, fy,
  u0, v0 and baseline known, refined by the ground plane. Per pair: pitch, roll, height, whether the fit was used and
  why not. Truth: KITTI's camera is about 1.65 m above the road; no per-frame pitch is published, so the pitch is
  judged by its frame-to-frame spread and beside the direction of travel from the ground-truth poses (the camera's
  elevation of its motion over the next 10 m, which lies in the road plane where the road is flat). Karlsruhe
  publishes no height.
- ``synthetic``: the test split of a ``driving`` / ``episodes`` dataset (``--data``; the town world with its parked
  cars) through ``stereocalib evaluate``'s rows: ``geometric`` (true intrinsics and baseline given) and ``hybrid``
  (the shipped network's prior). For ``hybrid`` the pitch error is split into the part the network's v0 error
  explains, atan(dv0 / fy), and the rest (as ``bench/refine_limits.py``).

Writes ``<out>/results.json`` (every label's summaries and rows) and ``<out>/results.md`` (atomically).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selfcal import REAL, ROOT, real_jobs  # noqa: E402

from stereocalib.atomic import atomic_write_text  # noqa: E402

KITTI_HEIGHT = 1.65  # m, the KITTI set-up's camera height above the road
MOTION_SPAN = 10.0  # m of travel whose direction is the pitch reference


def motion_pitch(poses: np.ndarray, frame: int, span: float = MOTION_SPAN) -> float:
    """Elevation (deg) of the camera's travel over the next ``span`` m in its own frame (KITTI camera axes: y down,
    z forward); positive when the travel lies above the optical axis, i.e. the camera pitched down (section 1.2)."""
    centres = poses[:, :, 3]
    ahead = np.linalg.norm(centres - centres[frame], axis=1)
    later = np.nonzero((np.arange(len(poses)) > frame) & (ahead >= span))[0]
    if not later.size:
        return math.nan
    t = poses[frame][:, :3].T @ (centres[later[0]] - centres[frame])
    return math.degrees(math.atan2(-t[1], t[2]))


def run_real(calibrator) -> dict:
    rows = []
    for name, pairs, truth in real_jobs():
        poses_file = REAL / name / "poses.txt"
        poses = np.loadtxt(poses_file).reshape(-1, 3, 4) if poses_file.is_file() else None
        known = {k: getattr(truth, k) for k in ("fx", "fy", "u0", "v0", "baseline")}
        for i, (frame, left, right) in enumerate(pairs):
            t0 = time.perf_counter()
            cal = calibrator.predict(left, right, refine=True, known=known)
            seconds = time.perf_counter() - t0
            fit = cal.diagnostics["refine"]
            rows.append({
                "drive": name, "frame": frame, "pitch_deg": math.degrees(cal.rig.pitch),
                "roll_deg": math.degrees(cal.rig.roll), "tz": cal.rig.tz, "used": fit["used"], "reason": fit["reason"],
                "fit_pitch_deg": math.degrees(fit["ground"]["pitch"]), "fit_tz": fit["ground"]["tz"],
                "motion_pitch_deg": motion_pitch(poses, i) if poses is not None else math.nan, "seconds": seconds,
            })  # fmt: skip
            print(f"{name} {frame}: pitch {rows[-1]['pitch_deg']:.2f} deg, height {cal.rig.tz:.3f} m"
                  + ("" if fit["used"] else f" (not used: {fit['reason']})"), flush=True)  # fmt: skip
    return {"rows": rows}


def summarise_real(rows: list[dict]) -> dict:
    out = {}
    for drive in dict.fromkeys(r["drive"] for r in rows):
        rs = [r for r in rows if r["drive"] == drive]
        pitch, tz = np.array([r["pitch_deg"] for r in rs]), np.array([r["tz"] for r in rs])
        motion = np.array([r["motion_pitch_deg"] for r in rs])
        s = {
            "pairs": len(rs),
            "used": sum(r["used"] for r in rs),
            "pitch_median_deg": float(np.median(pitch)),
            "pitch_std_deg": float(pitch.std(ddof=1)),
            "pitch_within_0.3_of_median": float(np.mean(np.abs(pitch - np.median(pitch)) <= 0.3)),
            "tz_median": float(np.median(tz)),
            "tz_std": float(tz.std(ddof=1)),
            "seconds_median": float(np.median([r["seconds"] for r in rs])),
        }
        if drive.startswith("kitti"):
            s["tz_within_3cm_of_1.65"] = float(np.mean(np.abs(tz - KITTI_HEIGHT) <= 0.03))
            s["tz_max_abs_error"] = float(np.max(np.abs(tz - KITTI_HEIGHT)))
        if np.isfinite(motion).any():
            diff = (pitch - motion)[np.isfinite(motion)]
            s["pitch_minus_motion_median_deg"] = float(np.median(diff))
            s["pitch_minus_motion_std_deg"] = float(diff.std(ddof=1))
        out[drive] = s
    return out


def run_synthetic(data: Path, limit: int | None, predictions_stem: Path) -> dict:
    from stereocalib.evaluation.refined import evaluate_geometric, evaluate_hybrid

    out = {}
    runs = {
        "geometric": lambda: evaluate_geometric(data, split="test", limit=limit, progress=False),
        "hybrid": lambda: evaluate_hybrid(data, None, split="test", limit=limit, progress=False),
    }
    for method, evaluate in runs.items():
        _, p = evaluate()
        p.to_csv(f"{predictions_stem}-{method}.csv", index=False)
        pitch = np.degrees(p.pred_pitch - p.true_pitch)
        row = {
            "pairs": len(p),
            "fallbacks": int((~p.ground_reliable.astype(bool)).sum()),
            "fallback_reasons": p.loc[~p.ground_reliable.astype(bool), "fallback_reason"].str.split(" \\(").str[0]
            .value_counts().to_dict(),
            "pitch_median_deg": float(np.median(np.abs(pitch))),
            "tz_median_cm": float(100 * np.median(np.abs(p.pred_tz - p.true_tz))),
            "roll_median_deg": float(np.median(np.abs(np.degrees(p.pred_roll - p.true_roll)))),
            "seconds_per_pair": float(p.seconds.mean()),
        }  # fmt: skip
        if method == "hybrid":
            from_v0 = np.degrees(np.arctan((p.pred_v0 - p.true_v0) / p.true_fy))
            baseline = p.pred_baseline / p.true_baseline - 1
            row.update(
                v0_part_median_deg=float(np.median(np.abs(from_v0))),
                pitch_rest_median_deg=float(np.median(np.abs(pitch - from_v0))),
                baseline_part_median_cm=float(100 * np.median(np.abs(p.true_tz * baseline))),
                tz_rest_median_cm=float(100 * np.median(np.abs(p.pred_tz - p.true_tz - p.true_tz * baseline))),
            )
        out[method] = row
        print(method, json.dumps(row), flush=True)
    return out


def render_md(results: dict, command: str) -> str:
    labels = list(results)
    lines = [f"Command: `{command}`; machine: {results[labels[-1]]['machine']}.", ""]
    lines += ["## Real drives: `predict --calib --refine` (shipped network, published intrinsics and baseline)", ""]
    lines += [
        "| drive | label | pairs (fit used) | height median / std [m] | height within 3 cm of 1.65 m | "
        "max height error [cm] | pitch median / std [deg] | within 0.3 deg of the drive's median | "
        "pitch minus motion, median / std [deg] | s per pair |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for drive in results[labels[0]].get("real", {}).get("summary", {}):
        for label in labels:
            s = results[label].get("real", {}).get("summary", {}).get(drive)
            if s is None:
                continue
            kitti = "tz_within_3cm_of_1.65" in s
            motion = "pitch_minus_motion_median_deg" in s
            lines.append(
                f"| {drive} | {label} | {s['pairs']} ({s['used']}) | {s['tz_median']:.3f} / {s['tz_std']:.3f} | "
                + (f"{s['tz_within_3cm_of_1.65']:.0%} | {100 * s['tz_max_abs_error']:.1f} | " if kitti else "- | - | ")
                + f"{s['pitch_median_deg']:.2f} / {s['pitch_std_deg']:.2f} | {s['pitch_within_0.3_of_median']:.0%} | "
                + (f"{s['pitch_minus_motion_median_deg']:+.2f} / {s['pitch_minus_motion_std_deg']:.2f} | " if motion
                   else "- | ")
                + f"{s['seconds_median']:.2f} |"
            )  # fmt: skip
    lines += ["", "## Rendered `driving-episodes` test pairs (town world, parked cars)", ""]
    lines += ["| method | label | pairs | fallbacks | pitch median [deg] | height median [cm] | roll median [deg] | "
              "pitch from v0, median / rest [deg] | height from baseline, median / rest [cm] | s per pair |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for method in ("geometric", "hybrid"):
        for label in labels:
            r = results[label].get("synthetic", {}).get(method)
            if r is None:
                continue
            split = "- | -"
            if method == "hybrid":
                split = (f"{r['v0_part_median_deg']:.2f} / {r['pitch_rest_median_deg']:.2f} | "
                         f"{r['baseline_part_median_cm']:.1f} / {r['tz_rest_median_cm']:.1f}")  # fmt: skip
            lines.append(
                f"| {method} | {label} | {r['pairs']} | {r['fallbacks']} | {r['pitch_median_deg']:.3f} | "
                f"{r['tz_median_cm']:.2f} | {r['roll_median_deg']:.3f} | {split} | {r['seconds_per_pair']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--label", required=True, help="name of the code on the path (before, after, ...)")
    p.add_argument("--data", type=Path, default=ROOT / "bench" / "work" / "driving-episodes-2000")
    p.add_argument("--limit", type=int, default=None, help="first N test pairs only")
    p.add_argument("--parts", default="real,synthetic")
    p.add_argument("--work", type=Path, default=ROOT / "bench" / "work" / "ground_street")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "ground_street")
    args = p.parse_args()
    import torch

    torch.set_num_threads(1)
    args.work.mkdir(parents=True, exist_ok=True)
    machine = f"{platform.machine()}, {platform.processor() or 'cpu'}, 2 cores shared, one torch thread"
    for part in args.parts.split(","):
        cache = args.work / f"{args.label}-{part}.json"
        if cache.is_file():
            continue
        if part == "real":
            from stereocalib import Calibrator

            result = run_real(Calibrator.load())
            result["summary"] = summarise_real(result["rows"])
        else:
            result = run_synthetic(args.data, args.limit, args.work / f"{args.label}-predictions")
            result["data"] = str(args.data.relative_to(ROOT) if args.data.is_relative_to(ROOT) else args.data)
        atomic_write_text(cache, json.dumps({**result, "machine": machine}, indent=1) + "\n")
    results_file = args.out / "results.json"
    results = json.loads(results_file.read_text()) if results_file.is_file() else {}
    for cache in sorted(args.work.glob(f"{args.label}-*.json")):  # the parts of this label
        part = json.loads(cache.read_text())
        results.setdefault(args.label, {})["machine"] = part.pop("machine")
        results[args.label][cache.stem.split("-", 1)[1]] = part
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(results_file, json.dumps(results, indent=1) + "\n")
    command = "python bench/ground_street.py --label LABEL (before: PYTHONPATH=<the code before>/src)"
    atomic_write_text(args.out / "results.md", render_md(results, command))
    print(render_md(results, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
