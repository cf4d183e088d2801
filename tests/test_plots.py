"""Figures are written as valid PNGs from arrays with NaNs, and atomically (no temp files left)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from stereocalib.evaluation import plots


def test_figures_written(tmp_path):
    rng = np.random.default_rng(0)
    t = {"fx": rng.uniform(100, 200, 50), "pitch": rng.uniform(-0.1, 0.2, 50), "tz": np.full(50, np.nan)}
    p = {k: v + rng.normal(0, 0.05, 50) for k, v in t.items()}
    t["fx"][3] = np.nan
    plots.scatter_pred_vs_true(t, p, tmp_path / "scatter.png", title="test")
    plots.error_histograms(t, p, tmp_path / "hist.png")
    plots.hfov_accuracy_curve({"a": rng.uniform(0, 5, 50), "b": np.array([])}, tmp_path / "hfov.png")
    plots.parameter_boxplots({"synthetic": t, "other": p}, ["fx", "pitch", "tz"], tmp_path / "box.png")
    plots.nmae_bars({"a": {"fx": 0.1, "tz": None, "tx": 5.0}, "b": {"fx": 0.2, "tz": 0.3}}, tmp_path / "nmae.png")
    for name in ("scatter", "hist", "hfov", "box", "nmae"):
        with Image.open(tmp_path / f"{name}.png") as im:
            assert im.size[0] > 200 and im.size[1] > 200
    assert sorted(f.name for f in tmp_path.iterdir()) == ["box.png", "hfov.png", "hist.png", "nmae.png", "scatter.png"]
