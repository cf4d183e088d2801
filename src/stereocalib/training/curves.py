"""``RUN/curves.png``: training and validation loss, validation error and (CPL-A) the loss weights per epoch.

Reads the CSV logs ``RUN/logs/version_*/metrics.csv`` (one version per start of training, so a resumed run
continues the curves; a later version's value for an epoch replaces an earlier one's).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pandas as pd

from stereocalib.atomic import atomic_write_bytes


def read_epoch_metrics(run: str | os.PathLike) -> pd.DataFrame:
    """One row per epoch, one column per epoch-level metric, from all CSV log versions of a run."""
    files = sorted(
        Path(run).glob("logs/version_*/metrics.csv"), key=lambda p: int(re.sub(r"\D", "", p.parent.name) or 0)
    )
    frames = [pd.read_csv(f) for f in files if f.stat().st_size > 0]
    if not frames:
        return pd.DataFrame()
    logs = pd.concat(frames, ignore_index=True)
    if "epoch" not in logs:
        return pd.DataFrame()
    logs = logs.drop(columns=[c for c in ("step", "train/loss_step") if c in logs])
    return logs.groupby("epoch").last().sort_index()


def plot_curves(run: str | os.PathLike, out: str | os.PathLike | None = None) -> Path | None:
    """Write the curves figure (default ``RUN/curves.png``); None if the run has no epoch logs yet."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = read_epoch_metrics(run)
    if epochs.empty:
        return None
    weights = [c for c in epochs.columns if c.startswith("cpl_weight/")]
    panels = 3 if weights else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 3.8))
    x = epochs.index.to_numpy() + 1
    for key, label in (("train/loss_epoch", "train"), ("val/loss", "validation")):
        if key in epochs:
            axes[0].plot(x, epochs[key], marker="o", label=label)
    axes[0].set(title="loss", xlabel="epoch")
    axes[0].legend()
    if "val/error" in epochs:
        axes[1].plot(x, epochs["val/error"], marker="o", color="C0")
    axes[1].set(title="validation", xlabel="epoch", ylabel="error (standardised MAE)")
    if "val/hfov_deg" in epochs:
        twin = axes[1].twinx()
        twin.plot(x, epochs["val/hfov_deg"], marker="s", color="C1")
        twin.set_ylabel("HFoV error [deg]", color="C1")
    if weights:
        for i, key in enumerate(weights):
            axes[2].plot(x, epochs[key], color=plt.cm.tab20(i % 20), label=key.split("/", 1)[1])
        axes[2].set(title="CPL-A weights exp(-s)", xlabel="epoch", yscale="log")
        axes[2].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    path = Path(out) if out is not None else Path(run) / "curves.png"
    atomic_write_bytes(path, buffer.getvalue())
    return path
