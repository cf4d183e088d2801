"""Where in a real frame does the network's field of view come from? Occlusion maps.

A patch of a quarter of the window's width and height, filled with the image's mean colour, slides over the
network's window of both images of a pair (the same place in both, stride an eighth); at every place the network's
HFoV is measured again. The map of HFoV(occluded) - HFoV(untouched) shows which parts of the frame push the answer
wide (covering them narrows it: red) or narrow (blue). Real frames of ``../shared/data/real`` and the Middlebury
motorcycle, and a synthetic test pair of ``driving-episodes`` as the control.

Usage: python bench/fov_occlusion.py [--model CKPT_OR_FOLDER] [--name NAME]
Writes bench/results/fov_occlusion/<name>.json and .png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from ablation import DATA, REAL, ROOT, ensure_data
from fov_sweep import diagnostic_parser, predicted_hfov, rgb, window_hfov, write_json
from real_data import real_sets

from stereocalib.datasets.sample import as_uint8
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.inference.calibrator import Calibrator

OUT = ROOT / "bench" / "results" / "fov_occlusion"
GRID = 7  # patch positions per axis: a quarter-size patch at strides of an eighth


def occlusion_map(calibrator: Calibrator, left: np.ndarray, right: np.ndarray) -> tuple[float, np.ndarray]:
    """(untouched HFoV, (GRID, GRID) HFoV change [deg] with the patch at each place) of the network's window."""
    x0, y0, w, h = calibrator.crop_box((left.shape[1], left.shape[0]))
    base = predicted_hfov(calibrator, left, right)
    pw, ph = w // 4, h // 4
    changes = np.zeros((GRID, GRID))
    fills = [im[y0 : y0 + h, x0 : x0 + w].reshape(-1, 3).mean(0).round().astype(np.uint8) for im in (left, right)]
    for r in range(GRID):
        for c in range(GRID):
            u, v = x0 + c * w // 8, y0 + r * h // 8
            occluded = []
            for im, fill in zip((left, right), fills):
                im = im.copy()
                im[v : v + ph, u : u + pw] = fill
                occluded.append(im)
            changes[r, c] = predicted_hfov(calibrator, *occluded) - base
    return base, changes


def _figure(rows: list[tuple[str, np.ndarray, np.ndarray]], out: Path) -> None:
    import matplotlib.pyplot as plt

    from stereocalib.evaluation.plots import save_figure

    fig, axes = plt.subplots(1, len(rows), figsize=(3.3 * len(rows), 2.3), squeeze=False)
    limit = max(1.0, max(float(np.abs(m).max()) for _, _, m in rows))
    for ax, (title, window, changes) in zip(axes[0], rows):
        ax.imshow(window)
        H, W = window.shape[:2]
        # the map's cell (r, c) is the patch centred at ((c + 1) W / 8, (r + 1) H / 8)
        shown = ax.imshow(changes, cmap="RdBu", vmin=-limit, vmax=limit, alpha=0.55, interpolation="bicubic",
                          extent=(W / 16, W - W / 16, H - H / 16, H / 16))  # fmt: skip
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(title, fontsize=7)
    fig.colorbar(shown, ax=axes[0, -1], shrink=0.9, label="HFoV change when covered [deg]")
    fig.suptitle(
        "red: covering it narrows the network's field of view (it reads wide); blue: covering it widens", fontsize=8
    )
    save_figure(fig, out, dpi=100)


def main(argv: list[str] | None = None) -> dict:
    args = diagnostic_parser(__doc__).parse_args(argv)
    ensure_data("driving")
    calibrator = Calibrator.load(args.model)
    test = SyntheticDataset(DATA, split="test")
    s = test[0]
    cases = [("synthetic test pair", as_uint8(s["left"]), as_uint8(s["right"]), s["rig"].fx)]
    for real in real_sets(REAL):
        _, left, right = real["pairs"][0]
        cases.append((real["name"].split(" (")[0], rgb(left), rgb(right), real["truth"].fx))
    record, rows = {"model": args.model or "shipped", "patch": "1/4 x 1/4 of the window", "sets": {}}, []
    for name, left, right, fx in cases:
        base, changes = occlusion_map(calibrator, left, right)
        truth = window_hfov(calibrator, fx, (left.shape[1], left.shape[0]))
        record["sets"][name] = {"true_hfov_deg": truth, "predicted_hfov_deg": base,
                                "change_deg": np.round(changes, 2).tolist()}  # fmt: skip
        x0, y0, w, h = calibrator.crop_box((left.shape[1], left.shape[0]))
        rows.append((f"{name}: true {truth:.0f}, net {base:.0f} deg", left[y0 : y0 + h, x0 : x0 + w], changes))
        print(f"{name:28s} true {truth:5.1f}  net {base:5.1f}  change {changes.min():+.1f} .. {changes.max():+.1f} deg")
    write_json(OUT, args.name, record)
    _figure(rows, OUT / f"{args.name}.png")
    return record


if __name__ == "__main__":
    main()
