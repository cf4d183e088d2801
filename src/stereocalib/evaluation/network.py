"""Evaluating a network on a dataset split, through the same estimator `stereocalib predict` uses.

Every pair goes through :meth:`stereocalib.inference.calibrator.Calibrator.predict_batch` as the 8-bit images it
was decoded from: the centred crop of the model's aspect ratio, the resize, the mirror pass and the decoding are
those of a user's call, so a benchmark row measures what ships (docs/design.md section 7).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from stereocalib.core.params import OUTPUTS
from stereocalib.datasets.sample import as_uint8, truth
from stereocalib.errors import StereocalibError
from stereocalib.evaluation.metrics import evaluate_predictions
from stereocalib.inference.calibrator import BATCH_SIZE, Calibrator


def open_split(
    data: str | os.PathLike,
    split: str | None,
    kind: str | None = None,
    towns: Sequence[int] | None = None,
    synth_right: bool = False,
):
    """The dataset to evaluate: a synthetic folder's split, or with ``kind`` a real dataset's (None: all pairs)."""
    if kind in (None, "synthetic"):
        from stereocalib.datasets.synthetic import SyntheticDataset

        return SyntheticDataset(data, split=split, towns=towns, synth_right=synth_right)
    from stereocalib import datasets

    options = {"synth_right": True} if synth_right else {}  # else the layout's default (Tsinghua-Daimler: on)
    return datasets.open(kind, data, split=split, **options)


def predict_dataset(calibrator: Calibrator, dataset, limit: int | None = None, progress: bool = False):
    """(ids, truths (N, len(OUTPUTS)), predictions (N, k) in ``calibrator.names`` order, sizes (N, 2) = (W, H) px)
    of the first ``limit`` pairs (all if None), in real units at each pair's own resolution."""
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    ids, true, pred, sizes = [], [], [], []
    bar = tqdm(total=n, unit="pair", desc="evaluate", disable=not progress)
    for start in range(0, n, BATCH_SIZE):
        samples = [dataset[i] for i in range(start, min(n, start + BATCH_SIZE))]
        results = calibrator.predict_batch([(as_uint8(s["left"]), as_uint8(s["right"])) for s in samples])
        for sample, result in zip(samples, results):
            values = result.values()
            pred.append([values[name] for name in calibrator.names])
            known = truth(sample)
            true.append([known[name] for name in OUTPUTS])
            sizes.append(result.image_size)
            ids.append(sample["meta"].get("id", ""))
        bar.update(len(samples))
    bar.close()
    return ids, np.asarray(true, dtype=np.float64), np.asarray(pred, dtype=np.float64), np.asarray(sizes, float)


def evaluate_network(
    model: str | os.PathLike | Calibrator | None,
    data: str | os.PathLike,
    split: str | None = "test",
    method: str | None = None,
    *,
    kind: str | None = None,
    towns: Sequence[int] | None = None,
    synth_right: bool = False,
    limit: int | None = None,
    tta: bool = True,
    progress: bool = False,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """(metrics.json dict, predictions DataFrame) of a network on a dataset split (None = every pair).

    ``model``: a training checkpoint, a shipped-model folder, None (the shipped model) or a loaded Calibrator.
    ``data``: a synthetic dataset folder, or with ``kind`` the root of a real dataset of that kind.
    """
    calibrator = model if isinstance(model, Calibrator) else Calibrator.load(model, tta=tta)
    dataset = open_split(data, split, kind, towns, synth_right)
    if limit is not None and limit < 0:
        raise StereocalibError(f"--limit {limit}: must be >= 0")
    n = len(dataset) if limit is None else min(limit, len(dataset))
    if n == 0:
        what = f"split {split!r}" if split is not None else "the dataset"
        raise StereocalibError(f"{data}: no pairs in {what} to evaluate")
    ids, true, pred, sizes = predict_dataset(calibrator, dataset, n, progress)
    names = calibrator.names
    y_true = {name: true[:, OUTPUTS.index(name)] for name in names}
    y_pred = {name: pred[:, i] for i, name in enumerate(names)}
    metrics = evaluate_predictions(y_true, y_pred, sizes[:, 0], params=list(names))
    head = {
        "method": method or calibrator.info.get("method") or "network",
        "dataset": f"{kind}:{data}" if kind else str(data),
        "split": split if split is not None else "all",
        "synth_right": synth_right,
        "towns": list(towns) if towns else None,
    }
    info = {
        "preset": getattr(dataset, "meta", {}).get("preset"),
        "image_size": getattr(dataset, "meta", {}).get("size"),
        "checkpoint": calibrator.source,
        "backbone": calibrator.config.backbone,
        "input_size": list(calibrator.input_size),
        "mirror_pass": calibrator.tta,
    }
    table: dict[str, Any] = {"id": ids, "width": sizes[:, 0], "height": sizes[:, 1]}
    for name in names:
        table[f"true_{name}"] = y_true[name]
        table[f"pred_{name}"] = y_pred[name]
    return {**head, **metrics, **info}, pd.DataFrame(table)
