"""Which training renders does a real image look like to the network? Nearest neighbours in its feature space.

The network's shared features (the backbone's output, before the heads) of every training pair of the benchmark's
``driving-episodes`` dataset form a pool; each real pair's features find their k nearest pool pairs (cosine
similarity of the features standardised over the pool). The true HFoV of those neighbours says which field of view
the training data taught for images that look like this one. Synthetic test pairs (rigs never trained on) are the
control: there the neighbours' HFoV should follow the truth. A figure shows real frames beside their nearest
renders, as the network sees them (its input size), so one can look at what the renderer makes that resembles them.

Usage: python bench/fov_neighbours.py [--model CKPT_OR_FOLDER] [--name NAME] [-k 8]
Writes bench/results/fov_neighbours/<name>.json and .png.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch
from ablation import DATA, REAL, ROOT, ensure_data
from fov_sweep import diagnostic_parser, predicted_hfov, rgb, window_hfov, write_json
from real_data import real_sets

from stereocalib.datasets.sample import as_uint8
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator

OUT = ROOT / "bench" / "results" / "fov_neighbours"
SHOWN = 5  # neighbours drawn per real frame in the figure


@torch.no_grad()
def _features(calibrator: Calibrator, pairs) -> tuple[np.ndarray, list[np.ndarray]]:
    """(N, F) shared features and the network-size left images (h, w, 3) uint8 of ``pairs`` [(left, right)]."""
    feats, thumbs = [], []
    for start in range(0, len(pairs), 64):
        lefts, rights = [], []
        for left, right in pairs[start : start + 64]:
            x0, y0, w, h = calibrator.crop_box((left.shape[1], left.shape[0]))
            lefts.append(calibrator.network_input(left[y0 : y0 + h, x0 : x0 + w]))
            rights.append(calibrator.network_input(right[y0 : y0 + h, x0 : x0 + w]))
        L, R = torch.from_numpy(np.stack(lefts)), torch.from_numpy(np.stack(rights))
        feats.append(calibrator.model.features(L, R).float().numpy())
        thumbs += [(im.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for im in L]
    return np.concatenate(feats), thumbs


def _pool(calibrator: Calibrator, split: str) -> dict:
    """Pairs, features, true window HFoV (deg) and thumbnails of every pair of one split of the benchmark data."""
    ds = SyntheticDataset(DATA, split=split)
    pairs, hfov = [], []
    for i in range(len(ds)):
        s = ds[i]
        left, right = as_uint8(s["left"]), as_uint8(s["right"])
        pairs.append((left, right))
        hfov.append(window_hfov(calibrator, s["rig"].fx, (left.shape[1], left.shape[0])))
    feats, thumbs = _features(calibrator, pairs)
    return {"pairs": pairs, "features": feats, "hfov": np.array(hfov), "thumbs": thumbs}


def _neighbours(query: np.ndarray, pool: np.ndarray, mean, std, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (Q, k) of the k most similar pool rows and their cosine similarities."""
    a, b = (query - mean) / std, (pool - mean) / std
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    sim = a @ b.T
    idx = np.argsort(-sim, axis=1)[:, :k]
    return idx, np.take_along_axis(sim, idx, 1)


def _figure(rows: list[tuple[str, np.ndarray, list[np.ndarray], list[str]]], out: Path) -> None:
    import matplotlib.pyplot as plt

    from stereocalib.evaluation.plots import save_figure

    fig, axes = plt.subplots(len(rows), SHOWN + 1, figsize=(2.1 * (SHOWN + 1), 1.35 * len(rows)), squeeze=False)
    for r, (title, real, near, labels) in enumerate(rows):
        for c, (im, label) in enumerate(zip([real, *near], [title, *labels])):
            ax = axes[r, c]
            ax.imshow(im)
            ax.set_xticks([]), ax.set_yticks([])
            ax.set_title(label, fontsize=6.5)
    fig.suptitle("real frames (left) and their nearest training renders in the network's feature space", fontsize=8)
    save_figure(fig, out, dpi=110)


def main(argv: list[str] | None = None) -> dict:
    ap = diagnostic_parser(__doc__)
    ap.add_argument("-k", type=int, default=8, help="neighbours per query (default 8)")
    args = ap.parse_args(argv)
    ensure_data("driving")
    t0 = time.time()
    calibrator = Calibrator.load(args.model, backend="torch")  # the features are the PyTorch network's
    train, test = _pool(calibrator, "train"), _pool(calibrator, "test")
    mean, std = train["features"].mean(0), train["features"].std(0) + 1e-6

    def summarise(query_feats, truth, predicted) -> tuple[dict, np.ndarray, np.ndarray]:
        idx, sim = _neighbours(query_feats, train["features"], mean, std, args.k)
        near = np.median(train["hfov"][idx], axis=1)
        row = {
            "pairs": len(truth),
            "true_hfov_deg_median": float(np.median(truth)),
            "predicted_hfov_deg_median": float(np.median(predicted)),
            "neighbour_hfov_deg_median": float(np.median(near)),
            "neighbour_hfov_abs_error_deg_median": float(np.median(np.abs(near - truth))),
            "similarity_median": float(np.median(sim)),
        }
        if np.std(truth) > 1e-3:  # a real set has one camera (its HFoVs differ by rounding): no correlation
            row["corr_neighbour_vs_true"] = float(np.corrcoef(near, truth)[0, 1])
        return row, idx, sim

    results, shown = {}, []
    test_pred = np.array([predicted_hfov(calibrator, left, right) for left, right in test["pairs"]])
    results["synthetic test rigs (control)"], _, _ = summarise(test["features"], test["hfov"], test_pred)
    for real in real_sets(REAL):
        pairs = [(rgb(left), rgb(right)) for _, left, right in real["pairs"]]
        feats, thumbs = _features(calibrator, pairs)
        size = (pairs[0][0].shape[1], pairs[0][0].shape[0])
        truth = np.full(len(pairs), window_hfov(calibrator, real["truth"].fx, size))
        pred = np.array([predicted_hfov(calibrator, left, right) for left, right in pairs])
        row, idx, sim = summarise(feats, truth, pred)
        results[real["name"]] = row
        labels = [f"{train['hfov'][j]:.0f} deg (sim {s:.2f})" for j, s in zip(idx[0, :SHOWN], sim[0, :SHOWN])]
        title = f"{real['name'].split(' (')[0]}: true {truth[0]:.0f}, net {pred[0]:.0f} deg"
        shown.append((title, thumbs[0], [train["thumbs"][j] for j in idx[0, :SHOWN]], labels))
    record = {
        "model": args.model or "shipped",
        "pool": f"{DATA.relative_to(ROOT)} train split ({len(train['hfov'])} pairs)",
        "k": args.k,
        "sets": results,
        "seconds": round(time.time() - t0, 1),
    }
    write_json(OUT, args.name, record)
    _figure(shown, OUT / f"{args.name}.png")
    print(json.dumps(record, indent=1))
    return record


if __name__ == "__main__":
    main()
