"""The Lightning module training a :class:`stereocalib.models.CalibrationNet` with its own loss.

Logged (CSV and TensorBoard): ``train/loss`` (per step and epoch), ``train_term/<output>`` (each loss term per
epoch), ``val/loss``, ``val/error`` (mean absolute error of the standardised outputs: method-independent, the
early-stopping and best-checkpoint criterion; the training-mean predictor scores about 0.8 on it),
``val/hfov_deg`` (mean absolute HFoV error, degrees), ``val_error/<output>``, and for CPL-A
``cpl_weight/<output>`` = exp(-s_p) every epoch.
"""

from __future__ import annotations

import math
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from stereocalib.core.geometry import deg, fx_to_hfov
from stereocalib.core.params import OUTPUTS
from stereocalib.models.losses import masked_mean
from stereocalib.models.networks import CalibrationNet
from stereocalib.training.checkpoint import build_model
from stereocalib.training.config import TrainConfig
from stereocalib.training.loaders import seed_of

MONITOR = "val/error"


def standardised_errors(model: CalibrationNet, z_pred: Tensor, batch: dict) -> tuple[Tensor, Tensor]:
    """|z_pred - z_true| (B, n) in standardised units and its validity mask (known labels)."""
    z_true = model.codec.encode(batch["target"].to(z_pred.dtype), batch["size"].to(z_pred.dtype))
    valid = torch.isfinite(z_true)
    return torch.where(valid, (z_pred - z_true).abs(), torch.zeros_like(z_pred)), valid


class CalibrationModule(L.LightningModule):
    """Adam on the network and (CPL-A) the loss weights; validation error in standardised units."""

    def __init__(self, config: dict[str, Any], pretrained: bool | None = None) -> None:
        super().__init__()
        self.save_hyperparameters({"config": config})
        self.config = TrainConfig.from_dict(config)
        self.model = build_model(self.config, pretrained)

    def forward(self, left: Tensor, right: Tensor) -> Tensor:
        return self.model(left, right)

    def on_fit_start(self) -> None:
        # Convolution weights in channels-last memory (the Parameters stay the optimizer's): measured 1.15x
        # faster steps for EfficientNet-Lite0 on the CPU, same results to float rounding.
        self.model.to(memory_format=torch.channels_last)

    def on_train_epoch_start(self) -> None:
        # The global generator (dropout) restarts from (seed, epoch): a run resumed at an epoch boundary draws what
        # the uninterrupted run drew. Data order and augmentation have their own seeds (training.loaders).
        torch.manual_seed(seed_of(self.config.seed, self.current_epoch, 0xD80))

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        z = self.model(batch["left"], batch["right"])
        total, terms = self.model.loss(z, batch)
        B = z.shape[0]
        self.log("train/loss", total, on_step=True, on_epoch=True, prog_bar=True, batch_size=B, sync_dist=True)
        for name, value in zip(self.model.names, terms):
            self.log(f"train_term/{name}", value, on_step=False, on_epoch=True, batch_size=B, sync_dist=True)
        return total

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        z = self.model(batch["left"], batch["right"])
        total, _ = self.model.loss(z, batch)
        err, valid = standardised_errors(self.model, z, batch)
        B = z.shape[0]
        self.log("val/loss", total, on_epoch=True, batch_size=B, sync_dist=True)
        self.log(MONITOR, masked_mean(err, valid), on_epoch=True, prog_bar=True, batch_size=B, sync_dist=True)
        for i, name in enumerate(self.model.names):
            self.log(
                f"val_error/{name}", masked_mean(err[:, i], valid[:, i]), on_epoch=True, batch_size=B, sync_dist=True
            )
        if "fx" in self.model.names:
            W = batch["size"][:, 0].to(z.dtype)
            fx = self.model.codec.decode(z, batch["size"].to(z.dtype))[:, self.model.codec.index("fx")]
            true_fx = batch["target"][:, OUTPUTS.index("fx")].to(z.dtype)
            ok = torch.isfinite(true_fx)
            hfov_err = deg((fx_to_hfov(fx, W) - fx_to_hfov(torch.where(ok, true_fx, fx), W)).abs())
            self.log(
                "val/hfov_deg", masked_mean(hfov_err, ok), on_epoch=True, prog_bar=True, batch_size=B, sync_dist=True
            )

    def on_train_epoch_end(self) -> None:
        weights = self.model.criterion.weights()
        if weights is not None:
            for name, w in zip(self.model.names, weights):
                self.log(f"cpl_weight/{name}", w, on_epoch=True, sync_dist=True)

    def configure_optimizers(self):
        c = self.config
        optimizer = torch.optim.Adam(self.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        if c.lr_schedule == "constant":
            return optimizer
        # Computed at every fit (resume included), so a run resumed with more epochs stretches its schedule.
        total = float(self.trainer.estimated_stepping_batches)
        schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: lr_factor(c.lr_schedule, step, total))
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}


def lr_factor(schedule: str, step: int, total: float) -> float:
    """Learning-rate multiplier at ``step`` of ``total``: ``cosine`` decays 1 -> 0; ``onecycle`` warms up from
    1/25 to 1 over the first 30 % (cosine), then anneals to 1/25 * 1e-4 (torch's OneCycleLR defaults)."""
    p = min(step / max(float(total), 1.0), 1.0)
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * p))
    start, end, warm = 1.0 / 25.0, 1.0 / 25.0 * 1e-4, 0.3
    if p < warm:
        return start + (1.0 - start) * 0.5 * (1.0 - math.cos(math.pi * p / warm))
    return end + (1.0 - end) * 0.5 * (1.0 + math.cos(math.pi * (p - warm) / (1.0 - warm)))


@torch.no_grad()
def recompute_batchnorm(model: nn.Module, loader, max_batches: int) -> int:
    """Replace every BatchNorm's running statistics by their exact average over ``max_batches`` batches of
    ``loader`` (the training images); returns the number of batches used (0 if the model has no BatchNorm)."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    if not norms:
        return 0
    momenta = [m.momentum for m in norms]
    was_training = model.training
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.train()
    used = 0
    for batch in loader:
        if used >= max_batches:
            break
        model(batch["left"], batch["right"])
        used += 1
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    model.train(was_training)
    return used


@torch.no_grad()
def validation_error(model: CalibrationNet, loader) -> float:
    """Mean standardised absolute error over a loader (the :data:`MONITOR` quantity, exact over all samples)."""
    model.eval()
    total = torch.zeros(()), torch.zeros(())
    for batch in loader:
        err, valid = standardised_errors(model, model(batch["left"], batch["right"]), batch)
        total = total[0] + err.sum(), total[1] + valid.sum()
    return float(total[0] / total[1].clamp(min=1))


@torch.no_grad()
def mean_predictor_error(codec, targets: Tensor, sizes: Tensor) -> float:
    """The validation error of the training-mean predictor (z = 0 for every standardised output), from labels."""
    z = codec.encode(targets, sizes)
    valid = torch.isfinite(z)
    return float(masked_mean(z.abs(), valid))
