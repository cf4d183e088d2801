"""Which focal length do the Karlsruhe 0023 drive's own motions agree with? The INS track as an independent check.

    python bench/karlsruhe_ins.py [--out bench/results/karlsruhe_ins]

For each focal length tried (the published 645.24 px and the self-calibration's, read from
bench/results/selfcal/sequences.jsonl), the frame-to-frame motions are adjusted with the intrinsics held (principal
point published, the drive's measured disparity offset) and compared with the INS track of insdata.txt (x, y in a
local metric frame; heading from the path's direction): the total yaw over the 64 frames, the median ratio of
yaw per turning pair (INS yaw over 1 deg), and the median ratio of step lengths. A camera's rotation flow is
fx x angle, so a focal length too large by s shrinks every rotation by s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

import numpy as np

from stereocalib.atomic import atomic_write_text
from stereocalib.core.images import read_pair
from stereocalib.refine import adjustment, selfcal

ROOT = Path(__file__).resolve().parents[1]
DRIVE = ROOT.parent / "shared" / "data" / "real" / "karlsruhe_2010_03_09_drive_0023"
PUBLISHED = {"fx": 645.2401, "u0": 635.9587, "v0": 194.1291, "baseline": 368.2632 / 645.2401}
TURNING_DEG = 1.0


def motions(pairs, intrinsics) -> np.ndarray:
    """(P, 6) motions of the pairs with the intrinsics held (Cauchy, then Huber at 0.25 px)."""
    held = selfcal._problem(pairs, [], dict(zip(selfcal.INTRINSICS, intrinsics)), {})
    x, _, _ = adjustment.adjust(held, selfcal._initial_vector(held, pairs, intrinsics), 1.0, loss="cauchy")
    x, _, _ = adjustment.adjust(held, x, 0.25)
    return x[: 6 * len(pairs)].reshape(-1, 6)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "karlsruhe_ins")
    p.add_argument("--machine", default=f"{os.cpu_count()}-core CPU (this project's dev machine)")
    args = p.parse_args()
    if not DRIVE.is_dir():
        raise SystemExit(f"{DRIVE} not found")
    run = {}
    for line in (ROOT / "bench" / "results" / "selfcal" / "sequences.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r["name"] == DRIVE.name:
            run = r
    offset = (run.get("disparity_offset_px") or {}).get("value", 0.0)
    names = sorted(f.name for f in (DRIVE / "image_0").iterdir())
    frames = [selfcal.stereo_features(*read_pair(DRIVE / "image_0" / n, DRIVE / "image_1" / n)) for n in names]
    ins = np.loadtxt(DRIVE / "insdata.txt")
    xy = ins[:, 4:6]
    heading = np.unwrap(np.arctan2(*np.diff(xy, axis=0)[:, ::-1].T))  # direction of step k, k -> k + 1

    rows = []
    tried = {"published": PUBLISHED["fx"]}
    if run:
        tried["self-calibrated"] = run["fx"]["estimate"]
    for label, fx in tried.items():
        intrinsics = (fx, 1.0, PUBLISHED["u0"], PUBLISHED["v0"], offset)
        pairs, _ = selfcal.select_pairs(frames, intrinsics)
        pairs, _ = selfcal._longest_chain(pairs)
        m = motions(pairs, intrinsics)
        yaw = np.degrees(m[:, 1])  # about the optical y axis (down): the vehicle's yaw, sign as the INS heading's
        ins_yaw = np.array([math.degrees(heading[min(q.j, len(heading) - 1)] - heading[max(q.i - 1, 0)])
                            * (q.j - q.i) / (min(q.j, len(heading) - 1) - max(q.i - 1, 0)) for q in pairs])  # fmt: skip
        steps = np.linalg.norm(m[:, 3:], axis=1) * PUBLISHED["baseline"]
        ins_steps = np.array([np.linalg.norm(xy[q.j] - xy[q.i]) for q in pairs])
        turning = np.abs(ins_yaw) > TURNING_DEG
        rows.append({
            "focal": label, "fx": fx, "pairs": len(pairs), "total_yaw_deg": float(-yaw.sum()),
            "ins_total_yaw_deg": float(-math.degrees(heading[-1] - heading[0])),
            "turning_pairs": int(turning.sum()),
            "yaw_ratio_median": float(np.median(np.abs(yaw[turning]) / np.abs(ins_yaw[turning]))),
            "step_ratio_median": float(np.median(steps / ins_steps)),
        })  # fmt: skip
        print(rows[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "summary.json", json.dumps(rows, indent=2, allow_nan=False) + "\n")
    lines = [
        "# Karlsruhe 0023: the drive's motions against its INS track",
        "",
        f"Command: `python bench/karlsruhe_ins.py`; machine: {args.machine}. Intrinsics held (principal point "
        f"published, disparity offset {offset:+.2f} px as the self-calibration measured it), motions adjusted.",
        "",
        "| focal length | fx [px] | pairs | total yaw (ours / INS) [deg] | yaw ratio, turning pairs (median) | "
        "step length ratio (median) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['focal']} | {r['fx']:.1f} | {r['pairs']} | {r['total_yaw_deg']:.1f} / "
                     f"{r['ins_total_yaw_deg']:.1f} | {r['yaw_ratio_median']:.3f} ({r['turning_pairs']} pairs) | "
                     f"{r['step_ratio_median']:.3f} |")  # fmt: skip
    atomic_write_text(args.out / "summary.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
