"""Does the network read the field of view from real images? A zoom sweep on real pairs with known calibration.

Cropping the centred window of s x the image size out of both images of a rectified pair gives the image of a
narrower camera that exists: the same fx and fy in pixels, the principal point moved by the crop offset, the same
baseline. Sweeping s from 1 down to 0.6 therefore sweeps the true horizontal field of view of the window the network
sees (the centred window of its aspect ratio) without rendering anything, on KITTI and Middlebury images whose
calibration is published: a real-image counterpart of the paper authors' CARLA FoV sweep. The same sweep on
synthetic test pairs of ``driving-episodes`` (rigs never trained on) is the reference.

Per set and crop: the median over its pairs of the true and the predicted HFoV (deg) of the network's window, and
the |fx error| (%). Per set: the slope of predicted against true HFoV (least squares over all its pairs and crops):
1 for a network that reads the field of view, 0 for one that answers the same whatever it sees.

Usage: python bench/fov_sweep.py [--model CKPT_OR_FOLDER] [--name NAME] [--real ../shared/data/real]
Writes bench/results/fov_sweep/<name>.json and .png (name: ``shipped`` for the shipped model).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from real_data import ROOT, real_sets

from stereocalib.atomic import atomic_write_bytes, atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.core.geometry import fx_to_hfov
from stereocalib.datasets.sample import as_uint8
from stereocalib.inference.calibrator import Calibrator

SCALES = (1.0, 0.9, 0.8, 0.7, 0.6)
SYNTHETIC = ROOT / "bench" / "work" / "data" / "driving-episodes-full"
SYNTHETIC_PAIRS = 12  # first frame of every 50th test pair: 12 of the 50 test rigs


def rgb(image) -> np.ndarray:
    """A path or an (h, w, 3) uint8 array -> (h, w, 3) uint8 RGB."""
    if isinstance(image, (str, Path)):
        from PIL import Image

        return np.asarray(Image.open(image).convert("RGB"))
    return image


def crop(left: np.ndarray, right: np.ndarray, truth: StereoRig, scale: float):
    """The centred window of ``scale`` x the image size from both images, and the rig that took it."""
    H, W = left.shape[:2]
    w, h = round(W * scale), round(H * scale)
    x0, y0 = (W - w) // 2, (H - h) // 2
    rig = truth.replace(u0=truth.u0 - x0, v0=truth.v0 - y0)
    return left[y0 : y0 + h, x0 : x0 + w], right[y0 : y0 + h, x0 : x0 + w], rig


def diagnostic_parser(doc: str) -> argparse.ArgumentParser:
    """The options every field-of-view diagnostic takes: ``--model`` (default: the shipped model) and ``--name``
    (the results' file name); ``doc``'s first line describes the script."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--model", help="checkpoint or shipped-model folder (default: the shipped model)")
    ap.add_argument("--name", default="shipped", help="results name (default: shipped)")
    return ap


def write_json(folder: Path, name: str, record: dict) -> None:
    """Write ``folder/<name>.json`` atomically, making the folder if needed; a NaN in ``record`` is an error."""
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / f"{name}.json", json.dumps(record, indent=1, allow_nan=False) + "\n")


def window_hfov(calibrator: Calibrator, fx: float, size: tuple[int, int]) -> float:
    """HFoV (deg) of the centred window of the network's aspect ratio in an image of ``size`` (W, H), for ``fx``."""
    w = calibrator.crop_box(size)[2]
    return math.degrees(float(fx_to_hfov(torch.tensor(float(fx)), w)))


def predicted_hfov(calibrator: Calibrator, left: np.ndarray, right: np.ndarray) -> float:
    """The network's HFoV (deg) of its window of a pair ((h, w, 3) uint8 RGB images)."""
    return window_hfov(calibrator, calibrator.predict(left, right).rig.fx, (left.shape[1], left.shape[0]))


def synthetic_pairs(root: Path) -> list[tuple[str, np.ndarray, np.ndarray, StereoRig]]:
    """Test pairs of the benchmark's driving-episodes dataset (empty if it was not generated here)."""
    if not (root / "meta.json").is_file():
        return []
    from stereocalib.datasets.synthetic import SyntheticDataset

    ds = SyntheticDataset(root, split="test")
    picks = range(0, len(ds), max(1, len(ds) // SYNTHETIC_PAIRS))[:SYNTHETIC_PAIRS]
    return [(ds[i]["meta"]["id"], as_uint8(ds[i]["left"]), as_uint8(ds[i]["right"]), ds[i]["rig"]) for i in picks]


def sweep(calibrator: Calibrator, pairs) -> dict:
    """Per crop scale: medians of true and predicted window HFoV and |fx error| over ``pairs``; the slope."""
    rows, points = [], []
    for scale in SCALES:
        true_h, pred_h, fx_err = [], [], []
        for _name, left, right, truth in pairs:
            l_crop, r_crop, rig = crop(left, right, truth, scale)
            size = (l_crop.shape[1], l_crop.shape[0])
            fx = calibrator.predict(l_crop, r_crop).rig.fx
            true_h.append(window_hfov(calibrator, rig.fx, size))
            pred_h.append(window_hfov(calibrator, fx, size))
            fx_err.append(100 * abs(fx / rig.fx - 1))
        points += list(zip(true_h, pred_h))
        rows.append({"scale": scale, "hfov_true_deg": float(np.median(true_h)),
                     "hfov_pred_deg": float(np.median(pred_h)), "fx_error_pct": float(np.median(fx_err))})  # fmt: skip
    x, y = np.array(points).T
    slope = float(np.polyfit(x, y, 1)[0]) if np.ptp(x) > 0 else None
    hfov_err = np.abs(y - x)
    return {"pairs": len(pairs), "slope": slope, "hfov_error_median_deg": float(np.median(hfov_err)), "rows": rows}


def sweep_sets(calibrator: Calibrator, real: Path) -> dict[str, dict]:
    """:func:`sweep` on the synthetic reference (when generated here) and on every real set in ``real``."""
    sets = {}
    synthetic = synthetic_pairs(SYNTHETIC)
    if synthetic:
        sets["synthetic"] = sweep(calibrator, synthetic)
    for s in real_sets(real):
        pairs = [(name, rgb(left), rgb(right), s["truth"]) for name, left, right in s["pairs"]]
        sets[s["name"]] = sweep(calibrator, pairs)
    return sets


def plot(results: dict, path: Path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = results["sets"]
    values = [r[k] for s in sets.values() for r in s["rows"] for k in ("hfov_true_deg", "hfov_pred_deg")]
    lo, hi = min(values) - 5, max(values) + 5  # one scale for every panel
    fig, axes = plt.subplots(1, len(sets), figsize=(3.0 * len(sets), 4.0), squeeze=False)
    for ax, (name, s) in zip(axes[0], sets.items()):
        t = [r["hfov_true_deg"] for r in s["rows"]]
        p = [r["hfov_pred_deg"] for r in s["rows"]]
        ax.plot([lo, hi], [lo, hi], color="0.6", lw=1, label="exact")
        ax.plot(t, p, "o-", color="C0" if name == "synthetic" else "C3", label="network (median)")
        ax.set(title=f"{name}\nslope {s['slope']:.2f}", xlabel="true HFoV of the window (deg)", xlim=(lo, hi),
               ylim=(lo, hi))  # fmt: skip
        ax.title.set_fontsize(9)
        ax.set_aspect("equal")
    axes[0][0].set_ylabel("predicted HFoV (deg)")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Zoom sweep (centred crops {SCALES[0]:g}-{SCALES[-1]:g} of each pair), model {results['model']}")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> dict:
    ap = diagnostic_parser(__doc__)
    ap.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "fov_sweep")
    args = ap.parse_args(argv)
    calibrator = Calibrator.load(args.model)
    t0 = time.time()
    sets = sweep_sets(calibrator, args.real)
    results = {
        "command": "python bench/fov_sweep.py" + (f" --model {args.model} --name {args.name}" if args.model else ""),
        "model": args.model or "shipped",
        "date": time.strftime("%Y-%m-%d"),
        "seconds": round(time.time() - t0, 1),
        "scales": list(SCALES),
        "sets": sets,
    }
    write_json(args.out, args.name, results)
    plot(results, args.out / f"{args.name}.png")
    for name, s in sets.items():
        cells = "  ".join(f"{r['hfov_true_deg']:.0f}->{r['hfov_pred_deg']:.0f}" for r in s["rows"])
        print(f"{name:32s} slope {s['slope']:.2f}  HFoV |err| median {s['hfov_error_median_deg']:5.1f} deg  {cells}")
    return results


if __name__ == "__main__":
    main()
