"""Training checkpoints (``RUN/best.ckpt``, ``last.ckpt``): load one with its training config, rewrite its weights.

Reading the network alone is :func:`stereocalib.models.config.load_network` (what inference uses); this module
adds the training side: the whole :class:`TrainConfig`, and :func:`update_weights` after BatchNorm re-estimation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from stereocalib.atomic import atomic_open
from stereocalib.models.config import CHECKPOINT_PREFIX, build, load_network, read_checkpoint
from stereocalib.models.networks import CalibrationNet
from stereocalib.training.config import TrainConfig


def build_model(config: TrainConfig, pretrained: bool | None = None) -> CalibrationNet:
    """The network a training config describes (see :func:`stereocalib.models.config.build`)."""
    return build(config.model, pretrained)


@dataclass
class LoadedModel:
    """A trained network in eval mode, its training config, and the checkpoint it came from."""

    model: CalibrationNet
    config: TrainConfig
    path: Path
    info: dict[str, Any]

    @property
    def codec(self):
        return self.model.codec


def load_checkpoint(path: str | os.PathLike) -> LoadedModel:
    """Rebuild the network of a checkpoint, load its weights (eval mode, CPU) and its whole training config."""
    model, _, info = load_network(path)
    config = TrainConfig.from_dict(dict(read_checkpoint(path)["hyper_parameters"]["config"]), f"{path}: config")
    return LoadedModel(model, config, Path(path), info)


def update_weights(path: str | os.PathLike, model: CalibrationNet, **info: Any) -> None:
    """Replace the network weights stored in a checkpoint (atomically), adding ``info`` under ``stereocalib``."""
    ckpt = read_checkpoint(path)
    ckpt["state_dict"].update({CHECKPOINT_PREFIX + k: v.detach().cpu() for k, v in model.state_dict().items()})
    ckpt.setdefault("stereocalib", {}).update(info)
    with atomic_open(path, "wb") as fh:
        torch.save(ckpt, fh)
