"""Does an open scene look wide-angle to the network? One fixed camera in enclosed and in open streets.

Hypothesis under test: the renderer's streets are lined with buildings, so much sky and small, distant buildings
come with a wide field of view in the training data, and the network reads open real scenes (KITTI 00: a wide
junction, low houses) as wide-angle. Test: render many streets of the ``driving`` and ``varied`` presets (``varied``
leaves up to 95 % of the building plots empty in 40 % of its towns) with one camera, KITTI's rig at 224x112
(HFoV ``--hfov``, height 1.65 m, level, baseline 0.54 m), and compare the network's HFoV of the most and the least
open third of the frames (openness: the share of the upper half that is sky, disparity 0: no surface within the
preset's 400 m). Under the hypothesis the open frames read wider.

Usage: python bench/fov_openness.py [--model CKPT_OR_FOLDER] [--name NAME] [--frames 90] [--hfov 55]
Writes bench/results/fov_openness/<name>.json and .png (the most and the least open frames with their HFoV).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from fov_sweep import diagnostic_parser, predicted_hfov, write_json
from real_data import KITTI_HEIGHT, ROOT

from stereocalib.inference.calibrator import Calibrator
from stereocalib.synth import presets
from stereocalib.synth.render import render_sample

OUT = ROOT / "bench" / "results" / "fov_openness"
SIZE = (224, 112)
SEED = 7  # not the benchmark's seed 0: streets no network was trained on
SHOWN = 4  # frames of each extreme in the figure


def _fixed_camera(base: str, hfov: float) -> str:
    """Register (for this process) a preset: ``base``'s streets, every episode seen by the one KITTI-like rig."""
    name = f"{base}-kitti-rig-{hfov:g}"
    fixed = {"hfov_deg": (hfov, hfov), "tz": (KITTI_HEIGHT, KITTI_HEIGHT), "baseline": (0.54, 0.54), "tx": (1.0, 1.0),
             "ty": (0.0, 0.0), "pitch_deg": (0.0, 0.0), "yaw_deg": (0.0, 0.0), "roll_deg": (0.0, 0.0),
             "fy_over_fx": (1.0, 1.0)}  # fmt: skip
    presets.PRESETS[name] = dataclasses.replace(presets.get_preset(base), name=name, principal_offset=0.0, **fixed)
    return name


def _figure(panels: list[tuple[str, np.ndarray]], out: Path) -> None:
    import matplotlib.pyplot as plt

    from stereocalib.evaluation.plots import save_figure

    rows = len(panels) // SHOWN
    fig, axes = plt.subplots(rows, SHOWN, figsize=(2.4 * SHOWN, 1.45 * rows), squeeze=False)
    for ax, (title, image) in zip(axes.ravel(), panels):
        ax.imshow(image)
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_title(title, fontsize=6.5)
    save_figure(fig, out, dpi=100)


def main(argv: list[str] | None = None) -> dict:
    ap = diagnostic_parser(__doc__)
    ap.add_argument("--frames", type=int, default=90, help="frames per preset, one per street (default 90)")
    ap.add_argument("--hfov", type=float, default=55.0, help="camera HFoV [deg] (default 55: KITTI's window)")
    args = ap.parse_args(argv)
    calibrator = Calibrator.load(args.model)
    record = {"model": args.model or "shipped", "true_hfov_deg": args.hfov, "frames": args.frames, "presets": {}}
    panels = []
    for base in ("driving", "varied"):
        name = _fixed_camera(base, args.hfov)
        frames_per_episode = presets.get_preset(name).frames_per_episode
        openness, hfov, images = [], [], []
        for episode in range(args.frames):
            s = render_sample(name, SEED, episode * frames_per_episode + frames_per_episode // 2, size=SIZE)
            openness.append(float((s.disparity[: SIZE[1] // 2] <= 0.0).mean()))
            hfov.append(predicted_hfov(calibrator, s.left, s.right))
            images.append(s.left)
        openness, hfov = np.array(openness), np.array(hfov)
        order = np.argsort(openness)
        third = max(1, len(order) // 3)
        closed, open_ = order[:third], order[-third:]
        record["presets"][base] = {
            "predicted_hfov_deg_median": float(np.median(hfov)),
            "least_open_third": {"openness_mean": float(openness[closed].mean()),
                                 "predicted_hfov_deg_median": float(np.median(hfov[closed]))},
            "most_open_third": {"openness_mean": float(openness[open_].mean()),
                                "predicted_hfov_deg_median": float(np.median(hfov[open_]))},
            "corr_openness_vs_predicted": float(np.corrcoef(openness, hfov)[0, 1]) if openness.std() > 0 else None,
        }  # fmt: skip
        for label, picks in (("most open", open_[::-1][:SHOWN]), ("least open", closed[:SHOWN])):
            panels += [(f"{base}, {label}: {openness[i]:.2f} open, net {hfov[i]:.0f} deg", images[i]) for i in picks]
    write_json(OUT, args.name, record)
    _figure(panels, OUT / f"{args.name}.png")
    print(json.dumps(record, indent=1))
    return record


if __name__ == "__main__":
    main()
