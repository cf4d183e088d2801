"""Does the network's field of view depend on how sharp its input is? The same scenes rendered at two resolutions.

Real images reach the network heavily downsampled (a 752x376 KITTI window to 128x64: 5.9x), synthetic training
pairs only 1.75x (224x112), so real inputs carry more detail per pixel. If the network read the field of view from
that detail density, it would misread real images. Test: the first 1,200 pairs of the benchmark's
``driving-episodes`` dataset (seed 0) rendered again at 448x224 (same rigs, scenes and scale-free labels; 3.5x
downsampled), and the network's HFoV of the same test pairs (rigs never trained on) at both resolutions.

Usage: python bench/render_resolution.py [--model CKPT_OR_FOLDER] [--name NAME]
Writes bench/results/render_resolution/<name>.json (the render takes about 20 minutes with one worker).
"""

from __future__ import annotations

import json
import time

import numpy as np
from ablation import DATA, ROOT, WORK, ensure_data, stereocalib_cli
from fov_sweep import diagnostic_parser, window_hfov, write_json

from stereocalib.datasets.sample import as_uint8
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator

PAIRS = 1200  # 100 episodes, 10 of them test rigs
SHARP = WORK / "data" / "driving-episodes-448"


def main(argv: list[str] | None = None) -> dict:
    ap = diagnostic_parser(__doc__)
    ap.add_argument("--workers", type=int, default=1, help="rendering processes")
    args = ap.parse_args(argv)
    ensure_data("driving")
    gen = ["generate", "--preset", "driving", "--pairs", str(PAIRS), "--size", "448x224", "--seed", "0", "--split",
           "episodes", "--workers", str(args.workers), "--out", str(SHARP.relative_to(ROOT)), "--quiet"]  # fmt: skip
    stereocalib_cli(gen, WORK / "logs" / f"generate-{SHARP.name}.log")
    calibrator = Calibrator.load(args.model)
    sharp = SyntheticDataset(SHARP, split="test")
    base = SyntheticDataset(DATA, split="test")
    by_id = {base.labels["id"].iloc[i]: i for i in range(len(base))}
    t0 = time.time()
    rows = []
    for i in range(len(sharp)):
        pair = (base[by_id[sharp.labels["id"].iloc[i]]], sharp[i])
        row = []
        for s in pair:
            fx = calibrator.predict(as_uint8(s["left"]), as_uint8(s["right"])).rig.fx
            truth = s["rig"].fx
            size = (s["left"].shape[-1], s["left"].shape[-2])
            row.append((window_hfov(calibrator, fx, size), window_hfov(calibrator, truth, size), fx / truth - 1))
        rows.append(row)
    a = np.array(rows)  # (pairs, resolution, (predicted HFoV, true HFoV, relative fx error))
    assert np.allclose(a[:, 0, 1], a[:, 1, 1]), "the two renders must share their scale-free labels"
    sizes = {}
    for k, size in enumerate(("224x112", "448x224")):
        err = a[:, k, 0] - a[:, k, 1]
        sizes[size] = {
            "hfov_signed_median_deg": float(np.median(err)),
            "hfov_abs_median_deg": float(np.median(abs(err))),
            "fx_abs_median_pct": float(100 * np.median(abs(a[:, k, 2]))),
        }
    shift = a[:, 1, 0] - a[:, 0, 0]
    command = "python bench/render_resolution.py" + (f" --model {args.model} --name {args.name}" if args.model else "")
    results = {
        "command": command,
        "model": args.model or "shipped",
        "date": time.strftime("%Y-%m-%d"),
        "pairs": len(a),
        "seconds": round(time.time() - t0, 1),
        "by_resolution": sizes,
        "hfov_shift_448_minus_224_deg": {
            "median": float(np.median(shift)),
            "mean": float(shift.mean()),
            "p10": float(np.percentile(shift, 10)),
            "p90": float(np.percentile(shift, 90)),
        },
    }
    out = ROOT / "bench" / "results" / "render_resolution"
    write_json(out, args.name, results)
    print(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    main()
