"""What does the network read the field of view from? Test-time cue removal on synthetic test rigs.

Each manipulation removes one kind of evidence from both images of every test pair of the benchmark's
``driving-episodes`` dataset (50 rigs never trained on, 40-120 deg HFoV) before :meth:`Calibrator.predict`; the
network is unchanged. Where the HFoV still follows the truth (correlation of predicted and true HFoV over the pairs),
the removed evidence was not what it used; where the correlation collapses, it was. Manipulations: Gaussian blur
(sigma 1.5 and 4 px of a 224x112 window, scaled to each image's own window: fine texture, then everything but coarse
layout), grayscale, the upper or lower half
replaced by its mean colour (the road and the ground against the facades and the sky), the left image as both
views (no disparity), the right image of another test pair (disparity that does not fit). The same manipulations on
the real sets (``../shared/data/real`` and the Middlebury motorcycle) show which evidence moves the real answer.

Usage: python bench/fov_cues.py [--model CKPT_OR_FOLDER] [--name NAME] [--pairs N]
Writes bench/results/fov_cues/<name>.json and .md.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
from ablation import DATA, ROOT, ensure_data
from fov_sweep import diagnostic_parser, rgb, window_hfov, write_json
from real_data import real_sets

from stereocalib.atomic import atomic_write_text
from stereocalib.datasets.sample import as_uint8
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator


def _blur(sigma: float):
    """Gaussian blur of ``sigma`` px of a 224x112 window, scaled to the image's own 2:1 window (a KITTI frame's is
    752x376, so 3.4x more pixels), so that real and synthetic images lose the same share of their detail."""

    def apply(left, right, other):
        scale = min(left.shape[0], left.shape[1] / 2) / 112
        return tuple(cv2.GaussianBlur(im, (0, 0), sigma * scale) for im in (left, right))

    return apply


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


def cue_table(calibrator: Calibrator, pairs: list[tuple[np.ndarray, np.ndarray, float]]) -> dict[str, dict]:
    """Per manipulation: the correlation of predicted and true window HFoV over ``pairs`` (left, right, true fx),
    the median |HFoV error| (deg), the spread of the predictions (deg), the median predicted HFoV and |fx error|."""
    rows = {}
    for name, cue in CUES.items():
        if name == "right of another pair" and len(pairs) < 2:
            continue
        true_h, pred_h, fx_err = [], [], []
        for k, (left, right, fx_true) in enumerate(pairs):
            other = pairs[(k + len(pairs) // 2) % len(pairs)][1]  # another pair's right image, half the list away
            if other.shape != right.shape:
                other = cv2.resize(other, (right.shape[1], right.shape[0]), interpolation=cv2.INTER_AREA)
            a, b = cue(left, right, other)
            fx = calibrator.predict(a, b).rig.fx
            true_h.append(window_hfov(calibrator, fx_true, (a.shape[1], a.shape[0])))
            pred_h.append(window_hfov(calibrator, fx, (a.shape[1], a.shape[0])))
            fx_err.append(100 * abs(fx / fx_true - 1))
        t, p = np.array(true_h), np.array(pred_h)
        rows[name] = {
            "hfov_corr": float(np.corrcoef(t, p)[0, 1]) if t.std() > 0 else None,
            "hfov_abs_median_deg": float(np.median(abs(p - t))),
            "hfov_pred_std_deg": float(p.std()),
            "hfov_pred_median_deg": float(np.median(p)),
            "hfov_true_median_deg": float(np.median(t)),
            "fx_abs_median_pct": float(np.median(fx_err)),
        }
    return rows


def main(argv: list[str] | None = None) -> dict:
    ap = diagnostic_parser(__doc__)
    ap.add_argument("--pairs", type=int, default=200, help="test pairs, evenly spread over the split (default 200)")
    ap.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    args = ap.parse_args(argv)
    ensure_data("driving")
    calibrator = Calibrator.load(args.model)
    test = SyntheticDataset(DATA, split="test")
    picks = np.linspace(0, len(test) - 1, min(args.pairs, len(test))).round().astype(int)
    synthetic = [(as_uint8(s["left"]), as_uint8(s["right"]), s["rig"].fx) for s in (test[int(i)] for i in picks)]
    t0 = time.time()
    sets = {"synthetic test rigs": cue_table(calibrator, synthetic)}
    for s in real_sets(args.real):
        pairs = [(rgb(left), rgb(right), s["truth"].fx) for _name, left, right in s["pairs"]]
        sets[s["name"]] = cue_table(calibrator, pairs)
    command = "python bench/fov_cues.py" + (f" --model {args.model} --name {args.name}" if args.model else "")
    results = {"command": command, "model": args.model or "shipped", "date": time.strftime("%Y-%m-%d"),
               "synthetic_pairs": len(synthetic), "seconds": round(time.time() - t0, 1), "sets": sets}  # fmt: skip
    out = ROOT / "bench" / "results" / "fov_cues"
    write_json(out, args.name, results)
    lines = [f"# Cue removal, model {results['model']} (`{command}`)", ""]
    lines += [
        f"{len(synthetic)} driving-episodes test pairs (rigs never trained on): correlation of predicted and true "
        "HFoV, median |HFoV error|, spread of the predictions. Real sets: median predicted and true HFoV of the "
        "network's window, median |fx error|.",
        "",
        "| removed | synthetic: corr | abs err [deg] | pred median / std [deg] | "
        + " | ".join(f"{n}: pred / true HFoV [deg], fx err [%]" for n in list(sets)[1:])
        + " |",
        "|---" * (4 + len(sets) - 1) + "|",
    ]
    for cue in CUES:
        r = sets["synthetic test rigs"][cue]
        spread = f"{r['hfov_pred_median_deg']:.0f} / {r['hfov_pred_std_deg']:.0f}"
        cells = [cue, f"{r['hfov_corr']:.2f}", f"{r['hfov_abs_median_deg']:.1f}", spread]
        for name in list(sets)[1:]:
            q = sets[name].get(cue)
            cells.append(
                f"{q['hfov_pred_median_deg']:.0f} / {q['hfov_true_median_deg']:.0f}, {q['fx_abs_median_pct']:.0f}"
                if q
                else "-"
            )
        lines.append("| " + " | ".join(cells) + " |")
        print("  ".join(cells))
    atomic_write_text(out / f"{args.name}.md", "\n".join(lines) + "\n")
    return results


if __name__ == "__main__":
    main()
