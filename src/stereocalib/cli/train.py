"""`stereocalib train`: train a calibration network (MN/SN, Baseline/CPL-U/CPL-A) on a dataset folder.

Example: ``stereocalib train --config mn-cpl-a --data data/driving --out runs/mn-cpl-a``.
Writes RUN/best.ckpt (lowest validation error; BatchNorm statistics re-estimated on the training set when that
helps validation), RUN/last.ckpt (every epoch; ``--resume`` continues from it after a kill), RUN/config.yaml,
CSV logs (RUN/logs), TensorBoard logs (RUN/tensorboard) and RUN/curves.png. Early stopping watches the
validation split only; the test split is never read.

Several GPUs or nodes: ``--accelerator gpu --devices 4 --strategy ddp [--num-nodes 2]`` (Lightning DDP: one
process per device, each with ``--batch-size`` pairs per step; on a cluster launch one copy per node with
Lightning's usual MASTER_ADDR/NODE_RANK environment or through SLURM).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

from stereocalib.atomic import atomic_open
from stereocalib.errors import StereocalibError

CHECKPOINTS = ("best.ckpt", "last.ckpt")


def register(sub) -> None:
    p = sub.add_parser("train", help="train a calibration network", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--config",
        help="a built-in method config (sn-cpl-a, mn-cpl-a, ...) or a YAML file; optional with --resume "
        "(RUN/config.yaml)",
    )
    p.add_argument("--data", required=True, help="dataset folder (stereocalib generate)")
    p.add_argument("--out", required=True, help="run folder to create (or resume with --resume)")
    p.add_argument("--backbone", help="override the config's backbone")
    p.add_argument("--max-epochs", type=int, help="override max_epochs")
    p.add_argument("--batch-size", type=int, help="override batch_size (per device)")
    p.add_argument("--lr", type=float, help="override lr")
    p.add_argument("--input-size", help="override input_size: network input WxH in px, e.g. 224x112")
    p.add_argument(
        "--split",
        choices=("frames", "episodes"),
        help="the split protocol you expect; checked against the dataset's meta.json",
    )
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--towns", help="train and validate on these town styles only, comma-separated (e.g. 1)")
    p.add_argument("--num-workers", type=int, help="DataLoader worker processes (override num_workers)")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.ckpt")
    p.add_argument("--accelerator", default="auto", help="Lightning accelerator: auto, cpu, gpu (default auto)")
    p.add_argument("--devices", default="auto", help="Lightning devices: auto, N, or a list like 0,1")
    p.add_argument("--strategy", default="auto", help="Lightning strategy: auto, ddp, ddp_spawn, ...")
    p.add_argument("--num-nodes", type=int, default=1, help="nodes for multi-node DDP (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def parse_towns(text: str | None) -> list[int] | None:
    """``--towns 1,2`` -> [1, 2]; None stays None."""
    if text is None:
        return None
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise StereocalibError(f"--towns {text!r}: expected town numbers like 1 or 1,2") from None


def _devices(text: str):
    text = str(text)
    if text == "auto" or text == "-1":
        return text if text == "auto" else -1
    if "," in text:
        return [int(t) for t in text.split(",") if t.strip()]
    try:
        return int(text)
    except ValueError:
        raise StereocalibError(f"--devices {text!r}: expected auto, a count or a list like 0,1") from None


def _prepare_run(out: Path, resume: bool) -> None:
    if resume:
        if not (out / "last.ckpt").is_file():
            raise StereocalibError(f"{out / 'last.ckpt'}: nothing to resume; train without --resume first")
        return
    existing = [name for name in CHECKPOINTS if (out / name).exists()]
    if existing:
        raise StereocalibError(
            f"{out}: already holds {', '.join(existing)}; pass --resume to continue it or choose a new --out"
        )
    out.mkdir(parents=True, exist_ok=True)


def train(
    config,
    data: str | os.PathLike,
    out: str | os.PathLike,
    *,
    resume: bool = False,
    split: str | None = None,
    accelerator: str = "auto",
    devices: Any = "auto",
    strategy: str = "auto",
    num_nodes: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``config`` (a :class:`~stereocalib.training.config.TrainConfig`) on ``data`` into ``out``.

    Returns a summary: best checkpoint, its validation error, epochs run, and the BatchNorm re-estimation
    result. Deterministic for a given seed on the CPU.
    """
    import lightning as L
    import torch
    from lightning.pytorch.callbacks import EarlyStopping, ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    from stereocalib.training.checkpoint import load_checkpoint, update_weights
    from stereocalib.training.curves import plot_curves
    from stereocalib.training.loaders import StereoDataModule, check_split_protocol, label_targets
    from stereocalib.training.module import (
        MONITOR,
        CalibrationModule,
        mean_predictor_error,
        recompute_batchnorm,
        validation_error,
    )

    # Expected here: the run folder holds config.yaml before the first checkpoint; and a Lightning-internal
    # deprecation notice that users cannot act on.
    warnings.filterwarnings("ignore", message=r"Checkpoint directory .* exists and is not empty")
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)")
    out = Path(out)
    check_split_protocol(data, split)
    _prepare_run(out, resume)
    L.seed_everything(config.seed, workers=True, verbose=False)
    datamodule = StereoDataModule(data, config)
    module = CalibrationModule(config.to_dict())
    module.model.codec.fit(*label_targets(datamodule.train_set))
    config.save(out / "config.yaml")
    if config.arch == "average":
        return _fit_average(module, datamodule, out)

    on_cpu = accelerator == "cpu" or (accelerator == "auto" and not torch.cuda.is_available())
    best = ModelCheckpoint(
        dirpath=out, filename="best", monitor=MONITOR, mode="min", save_last=True, enable_version_counter=False
    )
    trainer = L.Trainer(
        max_epochs=config.max_epochs,
        accelerator=accelerator,
        devices=devices,
        strategy=strategy,
        num_nodes=num_nodes,
        deterministic=True if on_cpu else "warn",
        default_root_dir=out,
        logger=[CSVLogger(out, name="logs"), TensorBoardLogger(out, name="tensorboard")],
        callbacks=[best, EarlyStopping(MONITOR, patience=config.patience, mode="min")],
        enable_progress_bar=progress,
        enable_model_summary=progress,
        log_every_n_steps=min(50, datamodule.steps_per_epoch()),
    )
    trainer.fit(module, datamodule=datamodule, ckpt_path=str(out / "last.ckpt") if resume else None)
    summary: dict[str, Any] = {
        "best": str(out / "best.ckpt"),
        "epochs": trainer.current_epoch,
        "global_step": trainer.global_step,
    }
    if not trainer.is_global_zero:
        return summary

    loaded = load_checkpoint(out / "best.ckpt")
    val_loader = datamodule.val_dataloader()
    before = validation_error(loaded.model, val_loader)
    summary.update(
        val_error=before,
        bn_recomputed=False,
        val_error_mean_predictor=mean_predictor_error(loaded.codec, *label_targets(datamodule.val_set)),
    )
    if config.recompute_bn:
        used = recompute_batchnorm(loaded.model, datamodule.bn_dataloader(), config.bn_batches)
        after = validation_error(loaded.model, val_loader) if used else before
        summary.update(val_error_bn=after)
        if used and after < before:
            update_weights(
                out / "best.ckpt",
                loaded.model,
                bn_recomputed=True,
                bn_batches=used,
                val_error_before_bn=before,
                val_error=after,
            )
            summary.update(val_error=after, bn_recomputed=True)
    plot_curves(out)
    return summary


def _fit_average(module, datamodule, out: Path) -> dict[str, Any]:
    """The Average-FoV comparison: no optimisation, the training-set mean of every output, saved in the same
    checkpoint format (best.ckpt = last.ckpt) so evaluate, predict and export treat it like any model."""
    import torch

    from stereocalib.models.config import CHECKPOINT_PREFIX as PREFIX
    from stereocalib.training.checkpoint import load_checkpoint
    from stereocalib.training.loaders import label_targets
    from stereocalib.training.module import validation_error

    module.model.fit_average(*label_targets(datamodule.train_set))
    ckpt = {
        "state_dict": {PREFIX + k: v for k, v in module.model.state_dict().items()},
        "hyper_parameters": {"config": module.config.to_dict()},
        "epoch": 0,
        "global_step": 0,
        "stereocalib": {"average": "training-set mean, no optimisation"},
    }
    for name in CHECKPOINTS:
        with atomic_open(out / name, "wb") as fh:
            torch.save(ckpt, fh)
    error = validation_error(load_checkpoint(out / "best.ckpt").model, datamodule.val_dataloader())
    return {
        "best": str(out / "best.ckpt"),
        "epochs": 0,
        "global_step": 0,
        "val_error": error,
        "val_error_mean_predictor": error,
        "bn_recomputed": False,
    }


def run(args) -> int:
    from stereocalib.cli.generate import parse_size
    from stereocalib.training.config import TrainConfig

    out = Path(args.out)
    if args.config is None:
        if not args.resume:
            raise StereocalibError("--config is required (e.g. --config sn-cpl-a) unless --resume is given")
        config = TrainConfig.load(out / "config.yaml")
    else:
        config = TrainConfig.load(args.config)
    input_size = list(parse_size(args.input_size)) if args.input_size else None
    towns = parse_towns(args.towns)
    config = config.replace(
        input_size=input_size,
        backbone=args.backbone,
        max_epochs=args.max_epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        num_workers=args.num_workers,
        towns=towns,
    )
    config.validate()
    summary = train(
        config,
        args.data,
        out,
        resume=args.resume,
        split=args.split,
        accelerator=args.accelerator,
        devices=_devices(args.devices),
        strategy=args.strategy,
        num_nodes=args.num_nodes,
        progress=not args.quiet,
    )
    if "val_error" in summary:
        bn = " (BatchNorm statistics re-estimated)" if summary["bn_recomputed"] else ""
        print(
            f"{summary['best']}: validation error {summary['val_error']:.4f}{bn} (training-mean predictor "
            f"{summary['val_error_mean_predictor']:.4f}) after {summary['epochs']} epochs "
            f"({summary['global_step']} steps); curves in {out / 'curves.png'}"
        )
    return 0
