"""`stereocalib evaluate`: a trained checkpoint on a dataset split -> DIR/metrics.json and DIR/predictions.csv.

Examples: ``stereocalib evaluate --checkpoint runs/mn-cpl-a/best.ckpt --data data/driving --split test
--out results/mn-cpl-a``; a real dataset in its published layout: ``--dataset kitti-odometry --root
sequences/00`` (kinds of :mod:`stereocalib.datasets`; parameters the dataset does not know are skipped and
counted); geometry instead of a network: ``--method geometric`` (true intrinsics and baseline given) or
``--method hybrid`` (the checkpoint's prediction refined by the pair's geometry).

metrics.json is DESIGN section 6's (method, dataset, split, n, nmae, nmae_paper, mae (px, m; angles in
degrees), median_ae, hfov_acc, auc, plus n_valid, preset, image_size, checkpoint);
predictions.csv has one row per pair: id, width, height, ``true_P`` and ``pred_P`` for every output P. The
network's input may be resized; predictions are always at the dataset's own image resolution.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate a trained checkpoint on a dataset split", description=__doc__.split("\n\n")[0]
    )
    from stereocalib.datasets import KINDS
    from stereocalib.evaluation.refined import register_evaluate_options

    p.add_argument("--checkpoint", help="RUN/best.ckpt of `stereocalib train` (not needed for --method geometric)")
    p.add_argument("--data", help="a synthetic dataset folder (stereocalib generate)")
    p.add_argument("--dataset", choices=KINDS, help="a real dataset kind, read from --root in its published layout")
    p.add_argument("--root", help="the real dataset's root folder (with --dataset)")
    p.add_argument(
        "--split",
        help="split to evaluate (synthetic: train, val, test or all, default test; real "
        "datasets: their own split names, default all)",
    )
    p.add_argument("--out", required=True, help="folder for metrics.json and predictions.csv")
    p.add_argument(
        "--method",
        help="geometric or hybrid (geometry, see above), else the method name written in "
        "metrics.json (default: the checkpoint config's)",
    )
    p.add_argument("--towns", help="synthetic data: evaluate only these town styles, comma-separated")
    register_evaluate_options(p)  # --synth-right, --limit
    p.add_argument("--batch-size", type=int, default=32, help="pairs per forward pass (default 32)")
    p.add_argument("--num-workers", type=int, default=0, help="DataLoader worker processes (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def predict_dataset(loaded, dataset, batch_size: int = 32, num_workers: int = 0, progress: bool = False):
    """Real-unit predictions of a :class:`~stereocalib.training.checkpoint.LoadedModel` over a dataset whose
    transform is :class:`~stereocalib.training.transforms.PrepareSample` -> (ids, true (N, len(OUTPUTS)),
    pred (N, n) in ``loaded.model.names`` order, sizes (N, 2) = (W, H) px)."""
    import torch
    from torch.utils.data import DataLoader
    from tqdm import tqdm

    from stereocalib.datasets.sample import collate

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


class Mapped:
    """A dataset with a transform applied to each item (for datasets that take none of their own)."""

    def __init__(self, base, transform) -> None:
        self.base, self.transform = base, transform
        self.meta = getattr(base, "meta", {})

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int):
        return self.transform(self.base[i])


def evaluate_checkpoint(
    checkpoint: str | os.PathLike,
    data: str | os.PathLike,
    split: str | None = "test",
    method: str | None = None,
    batch_size: int = 32,
    num_workers: int = 0,
    progress: bool = False,
    *,
    kind: str | None = None,
    towns: list[int] | None = None,
    synth_right: bool = False,
    limit: int | None = None,
):
    """(metrics.json dict, predictions DataFrame) of a checkpoint on a dataset split (None = every pair).

    ``data`` is a synthetic dataset folder, or with ``kind`` the root of a real dataset of that kind.
    """
    import pandas as pd
    from torch.utils.data import Subset

    from stereocalib import datasets
    from stereocalib.core.params import OUTPUTS
    from stereocalib.evaluation.metrics import evaluate_predictions
    from stereocalib.training.checkpoint import load_checkpoint
    from stereocalib.training.loaders import open_dataset
    from stereocalib.training.transforms import PrepareSample

    loaded = load_checkpoint(checkpoint)
    prepare = PrepareSample(tuple(loaded.config.input_size))
    if kind in (None, "synthetic"):
        dataset = open_dataset(data, split, prepare, towns=towns, synth_right=synth_right)
    else:
        options = {"synth_right": True} if synth_right else {}  # else the layout's default (Tsinghua-Daimler: on)
        dataset = Mapped(datasets.open(kind, data, split=split, **options), prepare)
    if limit is not None:
        meta = dataset.meta
        dataset = Subset(dataset, range(min(limit, len(dataset))))
        dataset.meta = meta
    if len(dataset) == 0:
        raise StereocalibError(f"{data}: no pairs in split {split!r} to evaluate")
    ids, true, pred, sizes = predict_dataset(loaded, dataset, batch_size, num_workers, progress)
    names = loaded.model.names
    y_true = {n: true[:, OUTPUTS.index(n)].numpy() for n in names}
    y_pred = {n: pred[:, i].numpy() for i, n in enumerate(names)}
    metrics = evaluate_predictions(y_true, y_pred, sizes[:, 0].numpy(), params=list(names))
    head = {
        "method": method or loaded.config.method,
        "dataset": f"{kind}:{data}" if kind else str(data),
        "split": split if split is not None else "all",
        "synth_right": synth_right,
        "towns": towns,
    }
    info = {
        "preset": dataset.meta.get("preset"),
        "image_size": dataset.meta.get("size"),
        "checkpoint": str(checkpoint),
        "backbone": loaded.config.backbone,
    }
    table: dict[str, Any] = {"id": ids, "width": sizes[:, 0].numpy(), "height": sizes[:, 1].numpy()}
    for n in names:
        table[f"true_{n}"] = y_true[n]
        table[f"pred_{n}"] = y_pred[n]
    return {**head, **metrics, **info}, pd.DataFrame(table)


def run(args) -> int:
    from stereocalib.cli.train import parse_towns
    from stereocalib.evaluation.refined import run_refined, write_results

    if args.batch_size < 1:
        raise StereocalibError(f"--batch-size {args.batch_size}: must be >= 1")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise StereocalibError(f"{out}: exists and is not a folder; choose another --out")
    if args.dataset and args.dataset != "synthetic":
        if not args.root or args.data:
            raise StereocalibError("--dataset KIND needs --root DIR (the dataset's root), and no --data")
        data, split = args.root, None if args.split in (None, "all") else args.split
    else:
        data = args.data or args.root
        if not data:
            raise StereocalibError("give --data DIR (a synthetic dataset) or --dataset KIND --root DIR")
        split = None if args.split == "all" else (args.split or "test")
        args.data, args.split = data, args.split or "test"
        rc = run_refined(args)
        if rc is not None:
            return rc
    if not args.checkpoint:
        raise StereocalibError("--checkpoint is required (a network to evaluate), unless --method geometric")
    metrics, predictions = evaluate_checkpoint(
        args.checkpoint,
        data,
        split,
        args.method,
        args.batch_size,
        args.num_workers,
        progress=not args.quiet,
        kind=args.dataset,
        towns=parse_towns(args.towns),
        synth_right=args.synth_right,
        limit=args.limit,
    )
    write_results(out, metrics, predictions)
    hfov = metrics["hfov_acc"].get("2")
    hfov_text = f", HFoV within 2 deg {hfov:.1%}" if hfov is not None else ""
    print(f"{out / 'metrics.json'}: {metrics['method']} on {metrics['n']} {metrics['split']} pairs{hfov_text}")
    return 0
