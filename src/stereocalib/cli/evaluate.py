"""`stereocalib evaluate`: a trained checkpoint on a dataset split -> DIR/metrics.json and DIR/predictions.csv.

Example: ``stereocalib evaluate --checkpoint runs/mn-cpl-a/best.ckpt --data data/driving --split test
--out results/mn-cpl-a``. metrics.json is DESIGN section 6's (method, dataset, split, n, nmae, nmae_paper, mae
(px, m; angles in degrees), median_ae, hfov_acc, auc, plus n_valid, preset, image_size, checkpoint);
predictions.csv has one row per pair: id, width, height, ``true_P`` and ``pred_P`` for every output P. The
network's input may be resized; predictions are always at the dataset's own image resolution.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a trained checkpoint on a dataset split",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="RUN/best.ckpt of `stereocalib train`")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", default="test", choices=("train", "val", "test", "all"), help="default test")
    p.add_argument("--out", required=True, help="folder for metrics.json and predictions.csv")
    p.add_argument("--method", help="method name in metrics.json (default: the checkpoint config's)")
    p.add_argument("--batch-size", type=int, default=32, help="pairs per forward pass (default 32)")
    p.add_argument("--num-workers", type=int, default=0, help="DataLoader worker processes (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def predict_dataset(loaded, dataset, batch_size: int = 32, num_workers: int = 0, progress: bool = False):
    """Real-unit predictions of a :class:`~stereocalib.training.checkpoint.LoadedModel` over a dataset whose
    transform is :class:`~stereocalib.training.data.PrepareSample` -> (ids, true (N, len(OUTPUTS)),
    pred (N, n) in ``loaded.model.names`` order, sizes (N, 2) = (W, H) px)."""
    import torch
    from torch.utils.data import DataLoader
    from tqdm import tqdm

    from stereocalib.data.sample import collate

    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers, collate_fn=collate)
    ids, true, pred, sizes = [], [], [], []
    loaded.model.eval()
    with torch.no_grad():
        for batch in tqdm(loader, unit="batch", desc="evaluate", disable=not progress):
            pred.append(loaded.model.predict(batch["left"], batch["right"], batch["size"]).double())
            true.append(batch["target"].double())
            sizes.append(batch["size"].double())
            ids += [m.get("id", "") for m in batch["meta"]]
    return ids, torch.cat(true), torch.cat(pred), torch.cat(sizes)


def evaluate_checkpoint(
    checkpoint: str | os.PathLike, data: str | os.PathLike, split: str | None = "test", method: str | None = None,
    batch_size: int = 32, num_workers: int = 0, progress: bool = False,
):
    """(metrics.json dict, predictions DataFrame) of a checkpoint on a dataset split (None = every pair)."""
    import pandas as pd

    from stereocalib.metrics import evaluate_predictions
    from stereocalib.params import OUTPUTS
    from stereocalib.training.checkpoint import load_checkpoint
    from stereocalib.training.data import PrepareSample, open_dataset

    loaded = load_checkpoint(checkpoint)
    dataset = open_dataset(data, split, PrepareSample(tuple(loaded.config.input_size)))
    if len(dataset) == 0:
        raise StereocalibError(f"{data}: no pairs in split {split!r} to evaluate")
    ids, true, pred, sizes = predict_dataset(loaded, dataset, batch_size, num_workers, progress)
    names = loaded.model.names
    y_true = {n: true[:, OUTPUTS.index(n)].numpy() for n in names}
    y_pred = {n: pred[:, i].numpy() for i, n in enumerate(names)}
    metrics = evaluate_predictions(y_true, y_pred, sizes[:, 0].numpy(), params=list(names))
    head = {"method": method or loaded.config.method, "dataset": str(data),
            "split": split if split is not None else "all"}
    info = {"preset": dataset.meta.get("preset"), "image_size": dataset.meta.get("size"),
            "checkpoint": str(checkpoint), "backbone": loaded.config.backbone}
    table: dict[str, Any] = {"id": ids, "width": sizes[:, 0].numpy(), "height": sizes[:, 1].numpy()}
    for n in names:
        table[f"true_{n}"] = y_true[n]
        table[f"pred_{n}"] = y_pred[n]
    return {**head, **metrics, **info}, pd.DataFrame(table)


def run(args) -> int:
    from stereocalib.atomic import atomic_write_text

    if args.batch_size < 1:
        raise StereocalibError(f"--batch-size {args.batch_size}: must be >= 1")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise StereocalibError(f"{out}: exists and is not a folder; choose another --out")
    split = None if args.split == "all" else args.split
    metrics, predictions = evaluate_checkpoint(args.checkpoint, args.data, split, args.method, args.batch_size,
                                               args.num_workers, progress=not args.quiet)
    atomic_write_text(out / "predictions.csv", predictions.to_csv(index=False))
    atomic_write_text(out / "metrics.json", json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    hfov = metrics["hfov_acc"].get("2")
    hfov_text = f", HFoV within 2 deg {hfov:.1%}" if hfov is not None else ""
    print(f"{out / 'metrics.json'}: {metrics['method']} on {metrics['n']} {metrics['split']} pairs{hfov_text}")
    return 0
