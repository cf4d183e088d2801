"""Writing an evaluation's results: metrics.json, metrics.md, predictions.csv and the figures of one cell."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pandas as pd

from stereocalib.atomic import atomic_write_text
from stereocalib.errors import StereocalibError


def metrics_markdown(metrics: dict[str, Any]) -> str:
    """One method's metrics as Markdown: NMAE, MAE and median error per parameter, HFoV accuracy and AUC."""
    from stereocalib.evaluation.metrics import metrics_table_markdown

    name = metrics.get("method", "method")
    row = {name: metrics}
    parts = [f"# {name} on {metrics.get('dataset')} ({metrics.get('split')}, n = {metrics.get('n')})\n"]
    for key, title in (
        ("nmae", "NMAE"),
        ("mae", "MAE (px, m; angles in degrees)"),
        ("median_ae", "Median error"),
        ("hfov_acc", "HFoV accuracy (fraction within t degrees)"),
        ("auc", "HFoV AUC"),
    ):
        parts += [f"\n## {title}\n\n", metrics_table_markdown(row, None, key)]
    return "".join(parts)


def write_results(out_dir: str | os.PathLike, metrics: dict[str, Any], predictions: pd.DataFrame) -> Path:
    """Write ``predictions.csv``, the figures, ``metrics.md`` (a Markdown table) and last ``metrics.json`` (each
    atomically; metrics.json last marks the cell done)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StereocalibError(f"{out}: exists and is not a folder; choose another --out")
    from stereocalib.evaluation.plots import evaluation_figures

    atomic_write_text(out / "predictions.csv", predictions.to_csv(index=False))
    evaluation_figures(predictions, out, metrics.get("method", ""), given=metrics.get("given", ()))
    atomic_write_text(out / "metrics.md", metrics_markdown(metrics))
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    return out / "metrics.json"


def summary_line(metrics: dict[str, Any]) -> str:
    """One line: method, split, pairs, median and mean pitch (deg) and height (cm) errors, fallbacks."""
    med, mean = metrics["median_ae"], metrics["mae"]

    def fmt(x: float | None, scale: float = 1.0) -> str:
        return "-" if x is None else f"{x * scale:.2f}"

    return (
        f"{metrics['method']} on {metrics['dataset']} [{metrics['split']}], {metrics['n']} pairs: pitch median "
        f"{fmt(med['pitch'])} / mean {fmt(mean['pitch'])} deg, height median {fmt(med['tz'], 100)} / mean "
        f"{fmt(mean['tz'], 100)} cm; {metrics['refine']['n_fallback']} fell back to the prior"
    )
