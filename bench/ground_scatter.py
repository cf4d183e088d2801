"""Frame-to-frame spread of the ground plane on real drives: what `refine.ground.MODEL_SIGMA` is measured from.

    python bench/ground_scatter.py [--step 3] [--out bench/results/ground_scatter]

Every ``--step``-th frame of each real drive in ../shared/data/real (KITTI 00 and 06, Karlsruhe 0023), with the
published intrinsics and baseline: SGBM disparity and the RANSAC ground plane (`fit_ground`, a level prior at
1.65 m). Per drive: the reliable frames, the median and the standard deviation of pitch, roll and height. The
spread holds the road's unevenness and the body's motion on its springs, both errors for a mount pose; the
statistical sigma of one fit is far smaller. Written atomically to ``results.json`` and ``results.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selfcal import ROOT, real_jobs  # noqa: E402

from stereocalib.atomic import atomic_write_text  # noqa: E402
from stereocalib.refine.ground import fit_ground  # noqa: E402
from stereocalib.refine.stereo import compute_disparity, max_disparity_from_rig  # noqa: E402


def scatter(pairs, truth, step: int) -> dict:
    """Pitch, roll [deg] and tz [m] of the reliable ground fits of every ``step``-th pair: median and std."""
    rig = truth.replace(pitch=0.0, roll=0.0, tz=1.65)
    rows = []
    for _, a, b in pairs[::step]:
        left, right = (np.array(Image.open(p).convert("RGB")) for p in (a, b))
        g = fit_ground(compute_disparity(left, right, max_disparity=max_disparity_from_rig(rig)), rig)
        if g.reliable:
            rows.append((math.degrees(g.pitch), math.degrees(g.roll), g.tz))
    r = np.array(rows).reshape(-1, 3)
    out = {"frames": len(pairs[::step]), "reliable": len(r)}
    for c, name in enumerate(("pitch_deg", "roll_deg", "tz_m")):
        out[name] = {"median": float(np.median(r[:, c])), "std": float(r[:, c].std(ddof=1)) if len(r) > 1 else None}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--step", type=int, default=3)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "ground_scatter")
    args = p.parse_args()
    results = {name: scatter(pairs, truth, args.step) for name, pairs, truth in real_jobs()}
    head = "| drive | frames (reliable) | pitch median / std [deg] | roll median / std [deg] | tz median / std [cm] |"
    lines = [head, "|---|---|---|---|---|"]
    for name, r in results.items():
        cells = [f"{r[k]['median'] * s:.2f} / {r[k]['std'] * s:.2f}" if r[k]["std"] is not None else "-"
                 for k, s in (("pitch_deg", 1), ("roll_deg", 1), ("tz_m", 100))]  # fmt: skip
        lines.append(f"| {name} | {r['frames']} ({r['reliable']}) | " + " | ".join(cells) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "results.json", json.dumps(results, indent=1) + "\n")
    command = f"Command: `python bench/ground_scatter.py --step {args.step}`; published intrinsics and baseline.\n\n"
    atomic_write_text(args.out / "results.md", command + "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
