"""Drift of a rectified rig: the right camera of a real KITTI drive turned by known small angles, recovered by the
raw-rig calibration with the lenses known (issue 31, must-show 5).

    python bench/raw_drift.py [--frames 20] [--out bench/results/raw_drift]

The right images of KITTI odometry 06 (grayscale pair, ../shared/data/real) are warped by H = K R K^-1: the right
camera turned by R about its centre, so the rig's pose becomes x_right = R (x_left + (-b, 0, 0)). Each case is
calibrated with both lenses held at the published pinhole (``calibrate_raw``); the recovered change of rotation is
the case's R_est times the undisturbed run's R_est transposed (KITTI's own residual rotation taken out), compared
with the applied R per axis (rotation vector, deg). Results per case as they finish (``cases.jsonl``; a rerun skips
what is done), then ``summary.md`` / ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import cv2
import numpy as np

from stereocalib.atomic import atomic_write_text
from stereocalib.core.images import read_pair
from stereocalib.core.lens import Lens
from stereocalib.io import kitti
from stereocalib.refine.adjustment import RawModel
from stereocalib.refine.rawrig import calibrate_raw, raw_features

ROOT = Path(__file__).resolve().parents[1]
DRIVE = ROOT.parent / "shared" / "data" / "real" / "kitti_odometry_06"
#: (axis, angle deg): about the optical x (pitch-like), y (toe-in) and z (roll) axes.
CASES = [("none", 0.0)] + [(axis, a) for a in (0.05, 0.2, 0.5) for axis in ("x", "y", "z")]


def rotation(axis: str, angle_deg: float) -> np.ndarray:
    v = np.zeros(3)
    if axis != "none":
        v["xyz".index(axis)] = math.radians(angle_deg)
    return cv2.Rodrigues(v)[0]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "raw_drift")
    p.add_argument("--machine", default=f"{os.cpu_count()}-core CPU (this project's dev machine)")
    args = p.parse_args()
    if not DRIVE.is_dir():
        raise SystemExit(f"{DRIVE} not found")
    rig = kitti.read(DRIVE / "calib.txt", cameras=(0, 1))
    lens = Lens("pinhole", rig.fx, rig.fy, rig.u0, rig.v0)
    names = sorted(f.name for f in (DRIVE / "image_0").iterdir())[: args.frames]
    pairs = [read_pair(DRIVE / "image_0" / n, DRIVE / "image_1" / n) for n in names]
    known = [n for n in RawModel("pinhole").names if n.startswith(("left.", "right."))]
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "cases.jsonl"
    logged = map(json.loads, log.read_text().splitlines()) if log.exists() else []
    done = {(r["axis"], r["angle_deg"]): r for r in logged}
    for axis, angle in CASES:
        if (axis, angle) in done:
            continue
        R = rotation(axis, angle)
        H = lens.K @ R @ np.linalg.inv(lens.K)
        t0 = time.perf_counter()
        frames = [raw_features(left, cv2.warpPerspective(right, H, right.shape[1::-1], flags=cv2.INTER_CUBIC))
                  for left, right in pairs]  # fmt: skip
        r = calibrate_raw(frames, lens, lens, known=known)
        row = {"axis": axis, "angle_deg": angle, "R": r.R.tolist(), "T": r.T.tolist(),
               "rotation_sigma_deg": r.diagnostics["rotation_sigma_deg"], "pairs": r.diagnostics["pairs"],
               "rms_px": r.diagnostics["rms_px"], "seconds": time.perf_counter() - t0}  # fmt: skip
        with log.open("a") as f:
            f.write(json.dumps(row) + "\n")
        done[(axis, angle)] = row
        print(f"{axis} {angle}: {row['seconds']:.0f} s", flush=True)

    base = np.array(done[("none", 0.0)]["R"])
    rows = []
    for (axis, angle), r in done.items():
        change = cv2.Rodrigues(np.array(r["R"]) @ base.T)[0].ravel()
        applied = cv2.Rodrigues(rotation(axis, angle))[0].ravel()
        error = np.degrees(change - applied)
        rows.append({"axis": axis, "angle_deg": angle, "recovered_deg": np.degrees(change).tolist(),
                     "error_deg": error.tolist(), "max_error_deg": float(np.abs(error).max()),
                     "rotation_sigma_deg": r["rotation_sigma_deg"], "seconds": r["seconds"]})  # fmt: skip
    base_angle = math.degrees(np.linalg.norm(cv2.Rodrigues(base)[0]))
    summary = {"frames": args.frames, "kitti_residual_rotation_deg": base_angle, "cases": rows}
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    lines = [
        "# Drift: KITTI 06's right camera turned by known angles, recovered with the lenses known",
        "",
        f"Command: `python bench/raw_drift.py --frames {args.frames}`; machine: {args.machine}. The undisturbed "
        f"pair's own rotation: {base_angle:.4f} deg (taken out of every case).",
        "",
        "| axis | applied [deg] | recovered change (x, y, z) [deg] | largest error [deg] | sigma [deg] | s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["axis"] == "none":
            continue
        rec = ", ".join(f"{v:+.4f}" for v in r["recovered_deg"])
        lines.append(f"| {r['axis']} | {r['angle_deg']:.2f} | {rec} | {r['max_error_deg']:.4f} "
                     f"| {r['rotation_sigma_deg']:.4f} | {r['seconds']:.0f} |")  # fmt: skip
    atomic_write_text(args.out / "summary.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
