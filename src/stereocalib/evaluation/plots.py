"""Evaluation figures: predicted-vs-true scatter, error histograms, HFoV accuracy curves, label box plots.

Inputs are plain arrays in real units (px, m, rad); angles are shown in degrees. Every figure is written
atomically (temp file, then rename) as PNG.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stereocalib.atomic import atomic_open  # noqa: E402
from stereocalib.core.params import ANGLES, UNITS  # noqa: E402
from stereocalib.evaluation.metrics import hfov_error_deg  # noqa: E402


def _display(name: str, values: np.ndarray) -> tuple[np.ndarray, str]:
    values = np.asarray(values, dtype=np.float64)
    return (np.degrees(values), "deg") if name in ANGLES else (values, UNITS.get(name, ""))


def _grid(n: int) -> tuple[plt.Figure, np.ndarray]:
    cols = min(5, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.0 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    return fig, axes.flat


def _panels(y_true: Mapping[str, np.ndarray], y_pred: Mapping[str, np.ndarray]):
    """A grid with one panel per parameter known in both; rows (axis, name, truth, prediction, display unit)."""

    def known(values) -> bool:
        return bool(np.isfinite(np.asarray(values, float)).any())

    names = [n for n in y_true if n in y_pred and known(y_true[n]) and known(y_pred[n])]
    if not names:  # e.g. a model that predicts NaN: an empty figure that says so, not a crash
        fig, axes = _grid(1)
        axes[0].text(0.5, 0.5, "no finite predictions", ha="center", va="center")
        axes[0].axis("off")
        return fig, []
    fig, axes = _grid(len(names))
    rows = []
    for ax, name in zip(axes, names):
        t, unit = _display(name, y_true[name])
        rows.append((ax, name, t, _display(name, y_pred[name])[0], unit))
    return fig, rows


def save_figure(fig: plt.Figure, path: str | os.PathLike, dpi: int = 110) -> None:
    """Write a figure as PNG atomically and close it."""
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)


def scatter_pred_vs_true(
    y_true: Mapping[str, np.ndarray], y_pred: Mapping[str, np.ndarray], path: str | os.PathLike, title: str = ""
) -> None:
    """One panel per parameter: prediction against ground truth with the identity line."""
    fig, panels = _panels(y_true, y_pred)
    for ax, name, t, p, unit in panels:
        ok = np.isfinite(t) & np.isfinite(p)
        ax.scatter(t[ok], p[ok], s=4, alpha=0.4, linewidths=0)
        lo, hi = np.nanmin(np.r_[t[ok], p[ok]]), np.nanmax(np.r_[t[ok], p[ok]])
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.set_xlabel("true", fontsize=8)
        ax.set_ylabel("predicted", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path)


def error_histograms(
    y_true: Mapping[str, np.ndarray], y_pred: Mapping[str, np.ndarray], path: str | os.PathLike, title: str = ""
) -> None:
    """One histogram per parameter of the signed error (prediction - truth), with its MAE."""
    fig, panels = _panels(y_true, y_pred)
    for ax, name, t, p, unit in panels:
        err = (p - t)[np.isfinite(p - t)]
        ax.hist(err, bins=40, color="tab:blue", alpha=0.8)
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(f"{name}: MAE {np.abs(err).mean():.3g} {unit}", fontsize=9)
        ax.set_xlabel(f"error [{unit}]", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path)


def hfov_accuracy_curve(
    errors_deg: Mapping[str, np.ndarray], path: str | os.PathLike, max_deg: float = 10.0, title: str = ""
) -> None:
    """Fraction of samples with HFoV error <= t, for t in [0, max_deg] degrees, one line per method."""
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    t = np.linspace(0.0, max_deg, 201)
    for name, err in errors_deg.items():
        err = np.asarray(err, dtype=np.float64)
        err = err[np.isfinite(err)]
        ax.plot(t, (err[None, :] <= t[:, None]).mean(axis=1) if err.size else np.zeros_like(t), label=name)
    ax.set_xlabel("HFoV error threshold [deg]")
    ax.set_ylabel("fraction within threshold")
    ax.set_xlim(0, max_deg)
    ax.set_ylim(0, 1.01)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "HFoV accuracy", fontsize=10)
    save_figure(fig, path)


def nmae_bars(
    nmae: Mapping[str, Mapping[str, float | None]], path: str | os.PathLike, title: str = "", cap: float = 2.0
) -> None:
    """Grouped bars of NMAE per parameter, one colour per method (``nmae``: method -> parameter -> value; None =
    not estimated, left empty). Bars above ``cap`` are clipped and labelled with their value."""
    methods = list(nmae)
    params = list(dict.fromkeys(p for m in methods for p, v in nmae[m].items() if v is not None))
    fig, ax = plt.subplots(figsize=(10.0, 4.0))
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(params))
    for i, method in enumerate(methods):
        values = np.array([np.nan if nmae[method].get(p) is None else nmae[method][p] for p in params], float)
        bars = ax.bar(x + (i - (len(methods) - 1) / 2) * width, np.minimum(values, cap), width, label=method)
        for bar, v in zip(bars, values):
            if np.isfinite(v) and v > cap:
                ax.text(bar.get_x() + bar.get_width() / 2, cap, f"{v:.3g}", ha="center", va="bottom", fontsize=6,
                        rotation=90)  # fmt: skip
    ax.set_xticks(x, params)
    ax.set_ylabel("NMAE (MAE / mean |y|)")
    finite = [v for m in methods for v in nmae[m].values() if v is not None and np.isfinite(v)]
    ax.set_ylim(0, min(cap, max(finite, default=cap)) * 1.15)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title or "NMAE per parameter", fontsize=10)
    save_figure(fig, path)


def parameter_boxplots(
    labels: Mapping[str, Mapping[str, np.ndarray]], names: Sequence[str], path: str | os.PathLike, title: str = ""
) -> None:
    """The paper's box-plot figure: per parameter, one box per dataset (``labels[dataset][param]``)."""
    fig, axes = _grid(len(names))
    for ax, name in zip(axes, names):
        data, ticks = [], []
        unit = ""
        for dataset, cols in labels.items():
            if name not in cols:
                continue
            values, unit = _display(name, cols[name])
            values = values[np.isfinite(values)]
            if values.size:
                data.append(values)
                ticks.append(dataset)
        if data:
            ax.boxplot(data, showfliers=False)
            ax.set_xticks(range(1, len(ticks) + 1), ticks, rotation=30, fontsize=7)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    save_figure(fig, path)


def columns(predictions, prefix: str) -> dict[str, np.ndarray]:
    """``{P: values}`` of a predictions table's ``<prefix>P`` columns (``true_`` or ``pred_``)."""
    return {c[len(prefix) :]: predictions[c].to_numpy(dtype=float) for c in predictions.columns if c.startswith(prefix)}


def hfov_errors_deg(predictions) -> np.ndarray:
    """|HFoV error| (deg) per row of a predictions table with true_fx, pred_fx and width (NaN where unknown)."""
    width = predictions["width"].to_numpy(dtype=float)
    true, pred = (predictions[c].to_numpy(dtype=float) for c in ("true_fx", "pred_fx"))
    return hfov_error_deg(true, pred, width)


def evaluation_figures(
    predictions, out_dir: str | os.PathLike, title: str = "", given: Sequence[str] = ()
) -> list[str]:
    """The evaluate figures from a predictions table (``true_P``/``pred_P`` columns, ``width``): scatter.png,
    errors.png, hfov_accuracy.png (when fx was estimated) and labels.png (the test labels' box plots).
    ``given``: parameters the method was given rather than estimated (left out of the figures)."""
    from pathlib import Path

    out = Path(out_dir)
    y_true, y_pred = columns(predictions, "true_"), columns(predictions, "pred_")
    y_pred = {k: v for k, v in y_pred.items() if np.isfinite(v).any() and k not in given}  # estimated ones
    written = []
    scatter_pred_vs_true(y_true, y_pred, out / "scatter.png", title)
    error_histograms(y_true, y_pred, out / "errors.png", title)
    written += ["scatter.png", "errors.png"]
    if "fx" in y_pred and "width" in predictions:
        hfov_accuracy_curve({title or "method": hfov_errors_deg(predictions)}, out / "hfov_accuracy.png", title=title)
        written.append("hfov_accuracy.png")
    parameter_boxplots({"test labels": y_true}, list(y_true), out / "labels.png", title=title)
    written.append("labels.png")
    return written
