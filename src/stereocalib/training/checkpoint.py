"""Load a training checkpoint (``RUN/best.ckpt`` or ``last.ckpt``) for prediction and evaluation.

The checkpoint holds the config (Lightning hyper-parameters) and the whole network state, target statistics
included, so no data or pretrained weights are needed: the network is rebuilt from the config without
pretrained weights, then its state is loaded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from stereocalib.atomic import atomic_open
from stereocalib.errors import StereocalibError
from stereocalib.models.networks import CalibrationNet
from stereocalib.models.targets import TargetCodec
from stereocalib.training.config import TrainConfig

PREFIX = "model."


def build_model(config: TrainConfig, pretrained: bool | None = None) -> CalibrationNet:
    """The network a config describes (``pretrained`` overrides the config, e.g. False when weights follow)."""
    return CalibrationNet(
        config.arch,
        config.backbone,
        pretrained=config.pretrained if pretrained is None else pretrained,
        shared=config.shared,
        outputs=config.output_names,
        loss=config.loss,
        min_disparity=config.min_disparity,
        head=config.head,
    )


@dataclass
class LoadedModel:
    """A trained network in eval mode, its training config, and the checkpoint it came from."""

    model: CalibrationNet
    config: TrainConfig
    path: Path
    info: dict[str, Any]

    @property
    def codec(self) -> TargetCodec:
        return self.model.codec


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The raw checkpoint dict; a missing or foreign file is a StereocalibError naming it."""
    path = Path(path)
    if not path.is_file():
        raise StereocalibError(f"{path}: checkpoint not found (train one with `stereocalib train`)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unpickling or zip error means "not a checkpoint"
        raise StereocalibError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "config" not in ckpt.get("hyper_parameters", {}) or "state_dict" not in ckpt:
        raise StereocalibError(f"{path}: not a stereocalib training checkpoint (no config or state_dict)")
    return ckpt


def load_checkpoint(path: str | os.PathLike) -> LoadedModel:
    """Rebuild the network of a checkpoint and load its weights (eval mode, CPU)."""
    ckpt = read_checkpoint(path)
    config = TrainConfig.from_dict(ckpt["hyper_parameters"]["config"], f"{path}: config")
    model = build_model(config, pretrained=False)
    state = {k[len(PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(PREFIX)}
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise StereocalibError(f"{path}: weights do not fit the config's network ({e})") from None
    model.eval()
    info = {k: ckpt.get(k) for k in ("epoch", "global_step", "stereocalib") if k in ckpt}
    return LoadedModel(model, config, Path(path), info)


def update_weights(path: str | os.PathLike, model: CalibrationNet, **info: Any) -> None:
    """Replace the network weights stored in a checkpoint (atomically), adding ``info`` under ``stereocalib``."""
    ckpt = read_checkpoint(path)
    ckpt["state_dict"].update({PREFIX + k: v.detach().cpu() for k, v in model.state_dict().items()})
    ckpt.setdefault("stereocalib", {}).update(info)
    with atomic_open(path, "wb") as fh:
        torch.save(ckpt, fh)
