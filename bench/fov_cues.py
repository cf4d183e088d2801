"""What does the network read the field of view from? Test-time cue removal on synthetic test rigs.

Each manipulation removes one kind of evidence from both images of every test pair of the benchmark's
``driving-episodes`` dataset (50 rigs never trained on, 40-120 deg HFoV) before :meth:`Calibrator.predict`; the
network is unchanged. Where the HFoV still follows the truth (correlation of predicted and true HFoV over the pairs),
the removed evidence was not what it used; where the correlation collapses, it was. Manipulations: Gaussian blur
(sigma 1.5 and 4 px at 224x112: fine texture, then everything but coarse layout), grayscale, the upper or lower half
replaced by its mean colour (the road and the ground against the facades and the sky), the left image as both
views (no disparity), the right image of another test pair (disparity that does not fit).

Usage: python bench/fov_cues.py [--model CKPT_OR_FOLDER] [--name NAME] [--pairs N]
Writes bench/results/fov_cues/<name>.json and .md.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cv2
import numpy as np
from ablation import DATA, ROOT, ensure_data

from stereocalib.atomic import atomic_write_text
from stereocalib.datasets.sample import as_uint8
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator


def _blur(sigma: float):
    return lambda left, right, other: tuple(cv2.GaussianBlur(im, (0, 0), sigma) for im in (left, right))


def _gray(left, right, other):
    return tuple(np.repeat(cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)[..., None], 3, -1) for im in (left, right))


def _flat(half: str):
    def apply(left, right, other):
        out = []
        for im in (left, right):
            im = im.copy()
            rows = slice(0, im.shape[0] // 2) if half == "upper" else slice(im.shape[0] // 2, None)
            im[rows] = im[rows].reshape(-1, 3).mean(0).round().astype(np.uint8)
            out.append(im)
        return tuple(out)

    return apply


#: name -> f(left, right, another pair's right) -> (left, right); uint8 (H, W, 3) RGB at the label resolution.
CUES = {
    "none": lambda left, right, other: (left, right),
    "blur 1.5 px": _blur(1.5),
    "blur 4 px": _blur(4.0),
    "grayscale": _gray,
    "upper half flat": _flat("upper"),
    "lower half flat": _flat("lower"),
    "left image twice": lambda left, right, other: (left, left),
    "right of another pair": lambda left, right, other: (left, other),
}


def hfov_deg(fx: float, width: float) -> float:
    return math.degrees(2.0 * math.atan(width / (2.0 * fx)))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="checkpoint or shipped-model folder (default: the shipped model)")
    ap.add_argument("--name", default="shipped", help="results name (default: shipped)")
    ap.add_argument("--pairs", type=int, default=200, help="test pairs, evenly spread over the split (default 200)")
    args = ap.parse_args(argv)
    ensure_data("driving")
    calibrator = Calibrator.load(args.model)
    test = SyntheticDataset(DATA, split="test")
    picks = np.linspace(0, len(test) - 1, min(args.pairs, len(test))).round().astype(int)
    pairs = [test[int(i)] for i in picks]
    t0 = time.time()
    rows = {}
    for name, cue in CUES.items():
        true_h, pred_h = [], []
        for k, s in enumerate(pairs):
            other = as_uint8(pairs[(k + len(pairs) // 2) % len(pairs)]["right"])  # another rig, half the split away
            left, right = cue(as_uint8(s["left"]), as_uint8(s["right"]), other)
            W = left.shape[1]
            fx = calibrator.predict(left, right).rig.fx
            true_h.append(hfov_deg(s["rig"].fx, W))
            pred_h.append(hfov_deg(fx, W))
        t, p = np.array(true_h), np.array(pred_h)
        rows[name] = {"hfov_corr": float(np.corrcoef(t, p)[0, 1]), "hfov_abs_median_deg": float(np.median(abs(p - t))),
                      "hfov_pred_std_deg": float(p.std())}  # fmt: skip
        print(
            f"{name:24s} corr {rows[name]['hfov_corr']:.2f}  |HFoV err| median {rows[name]['hfov_abs_median_deg']:5.1f}"
        )
    command = "python bench/fov_cues.py" + (f" --model {args.model} --name {args.name}" if args.model else "")
    results = {"command": command, "model": args.model or "shipped", "date": time.strftime("%Y-%m-%d"),
               "pairs": len(pairs), "seconds": round(time.time() - t0, 1), "true_hfov_std_deg": float(t.std()),
               "cues": rows}  # fmt: skip
    out = ROOT / "bench" / "results" / "fov_cues"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / f"{args.name}.json", json.dumps(results, indent=1) + "\n")
    lines = [
        f"# Cue removal, model {results['model']} ({len(pairs)} driving-episodes test pairs; `{command}`)",
        "",
        "| removed | HFoV corr | HFoV abs err median [deg] | predicted HFoV std [deg] |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n} | {r['hfov_corr']:.2f} | {r['hfov_abs_median_deg']:.1f} | {r['hfov_pred_std_deg']:.1f} |"
              for n, r in rows.items()]  # fmt: skip
    lines += ["", f"True HFoV std over these pairs: {results['true_hfov_std_deg']:.1f} deg."]
    atomic_write_text(out / f"{args.name}.md", "\n".join(lines) + "\n")
    return results


if __name__ == "__main__":
    main()
