"""Training a calibration network: :func:`train` is what ``stereocalib train`` runs (docs/design.md section 2).

Writes RUN/best.ckpt (lowest validation error; BatchNorm statistics re-estimated on the training set when that
helps validation), RUN/last.ckpt (every epoch; ``resume=True`` continues from it after a kill), RUN/config.yaml,
CSV logs (RUN/logs), TensorBoard logs (RUN/tensorboard) and RUN/curves.png. Early stopping watches the validation
split only; the test split is never read.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import Any

from stereocalib.atomic import atomic_open
from stereocalib.errors import StereocalibError

CHECKPOINTS = ("best.ckpt", "last.ckpt")


def _prepare_run(out: Path, resume: bool) -> bool:
    """Check the run folder; returns whether to resume from RUN/last.ckpt. A run killed during its first epoch has
    no last.ckpt yet (at most a best.ckpt): --resume starts it over."""
    if resume:
        if not (out / "last.ckpt").is_file():
            if (out / "config.yaml").is_file() or (out / "best.ckpt").is_file():
                print(f"{out}: no last.ckpt (stopped in its first epoch); starting the run over", file=sys.stderr)
                (out / "best.ckpt").unlink(missing_ok=True)
                return False
            raise StereocalibError(f"{out / 'last.ckpt'}: nothing to resume; train without --resume first")
        from stereocalib.models.config import read_checkpoint

        read_checkpoint(out / "last.ckpt")  # a truncated or foreign file is a one-line error, not Lightning's traceback
        return True
    existing = [name for name in CHECKPOINTS if (out / name).exists()]
    if existing:
        raise StereocalibError(
            f"{out}: already holds {', '.join(existing)}; pass --resume to continue it or choose a new --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    return False


def atomic_checkpoint_io():
    """Lightning's checkpoint writer, made atomic: a kill while saving leaves the previous file whole."""
    import torch
    from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

    class AtomicCheckpointIO(TorchCheckpointIO):
        def save_checkpoint(self, checkpoint, path, storage_options=None) -> None:
            with atomic_open(path, "wb") as fh:
                torch.save(checkpoint, fh)

    return AtomicCheckpointIO()


def lightning_to_stderr(progress: bool) -> None:
    """Lightning's banners and tips go to stderr (stdout carries only our result), and none at all when quiet."""
    import logging

    for name in ("lightning.pytorch", "lightning.fabric"):
        logger = logging.getLogger(name)
        for handler in list(logger.handlers):
            if isinstance(handler, logging.StreamHandler) and getattr(handler, "stream", None) is sys.stdout:
                handler.setStream(sys.stderr)
        logger.setLevel(logging.INFO if progress else logging.WARNING)


def check_devices(accelerator: str) -> None:
    """A GPU accelerator asked for on a machine without one is a user error, before anything is written."""
    import torch

    if accelerator in ("gpu", "cuda") and not torch.cuda.is_available():
        raise StereocalibError(
            f"--accelerator {accelerator}: no CUDA GPU is visible here; use --accelerator cpu or auto"
        )


def make_trainer(**options):
    """A Lightning Trainer; options Lightning rejects (an unknown strategy, a bad device list) are one-line errors."""
    import lightning as L
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        return L.Trainer(**options)
    except (MisconfigurationException, ValueError, TypeError) as e:
        raise StereocalibError(f"trainer options rejected: {' '.join(str(e).split())}") from None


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
    lightning_to_stderr(progress)
    check_devices(accelerator)
    devices_options = {"accelerator": accelerator, "devices": devices, "strategy": strategy, "num_nodes": num_nodes}
    make_trainer(
        **devices_options,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )  # fmt: skip  (rejects bad options before anything is written)
    resume = _prepare_run(out, resume)
    L.seed_everything(config.seed, workers=True, verbose=False)
    datamodule = StereoDataModule(data, config)
    module = CalibrationModule(config.to_dict())
    module.model.codec.fit(*label_targets(datamodule.train_set))
    config.save(out / "config.yaml")
    if config.arch == "average":
        return _fit_average(module, datamodule, out)

    on_cpu = accelerator == "cpu" or (accelerator == "auto" and not torch.cuda.is_available())
    # best.ckpt: the lowest validation error. last.ckpt: the end of every epoch, what --resume continues from (its
    # own callback: Lightning's save_last only writes when a top-k checkpoint is written, i.e. when val improves).
    best = ModelCheckpoint(dirpath=out, filename="best", monitor=MONITOR, mode="min", enable_version_counter=False)
    latest = ModelCheckpoint(
        dirpath=out, filename="last", monitor=None, save_top_k=1, every_n_epochs=1, enable_version_counter=False
    )
    trainer = make_trainer(
        max_epochs=config.max_epochs,
        accelerator=accelerator,
        devices=devices,
        strategy=strategy,
        num_nodes=num_nodes,
        deterministic=True if on_cpu else "warn",
        default_root_dir=out,
        logger=[CSVLogger(out, name="logs"), TensorBoardLogger(out, name="tensorboard")],
        callbacks=[best, latest, EarlyStopping(MONITOR, patience=config.patience, mode="min")],
        enable_progress_bar=progress,
        enable_model_summary=progress,
        log_every_n_steps=min(50, datamodule.steps_per_epoch()),
        plugins=[atomic_checkpoint_io()],
        use_distributed_sampler=False,  # EpochSampler shards itself (and must see set_epoch)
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
