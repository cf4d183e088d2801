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


#: float16 holds |x| <= 65504; a floating tensor beyond this stays float32 in a compact checkpoint.
HALF_LIMIT = 6.0e4
#: Lightning checkpoint entries that only resuming training needs.
TRAINING_STATE = ("optimizer_states", "lr_schedulers", "loops", "callbacks")


def _fits_half(tensor: torch.Tensor) -> bool:
    """Whether a float32 tensor can be stored as float16 without overflow."""
    return tensor.dtype == torch.float32 and (tensor.numel() == 0 or float(tensor.abs().max()) < HALF_LIMIT)


def write_compact(src: str | os.PathLike, dst: str | os.PathLike, resumable: bool = True) -> None:
    """Write a small copy of the checkpoint ``src`` to ``dst`` (atomically), for keeping a run in a repository.

    Floating weights are stored as float16 (float32 where a value would overflow it) and the optimizer's per-weight
    state (Adam's two moments: two thirds of a ``last.ckpt``) is left out. With ``resumable`` the epoch, step,
    learning-rate schedule, loop progress and callback state (best score, early stopping) are kept whole, so
    :func:`expand_compact` gives a ``last.ckpt`` that ``--resume`` continues from; resuming restarts Adam's moments
    and rounds the weights to float16, so the run goes on close to, not bit for bit like, an uninterrupted one
    (docs/design.md section 2.4). Without ``resumable`` only the network and its config are kept."""
    ckpt = read_checkpoint(src)
    ckpt["state_dict"] = {k: v.half() if _fits_half(v) else v for k, v in ckpt["state_dict"].items()}
    if resumable:
        for optimizer in ckpt.get("optimizer_states", []):
            optimizer["state"] = {}
    else:
        for key in TRAINING_STATE:
            ckpt.pop(key, None)
    with atomic_open(dst, "wb") as fh:
        torch.save(ckpt, fh)


def expand_compact(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Turn a checkpoint written by :func:`write_compact` back into a float32 Lightning checkpoint at ``dst``.

    The checkpoint callbacks' folder and file paths are moved to ``dst``'s folder: Lightning drops the best score
    of a checkpoint written in another folder, which would let the first resumed epoch count as the best."""
    ckpt = read_checkpoint(src)
    ckpt["state_dict"] = {k: v.float() if v.dtype == torch.float16 else v for k, v in ckpt["state_dict"].items()}
    for state in ckpt.get("callbacks", {}).values():
        if "dirpath" in state:
            _relocate(state, os.path.realpath(os.path.dirname(os.path.abspath(dst))))
    with atomic_open(dst, "wb") as fh:
        torch.save(ckpt, fh)


def _relocate(state: dict[str, Any], folder: str) -> None:
    """Point a ModelCheckpoint callback state (its ``dirpath`` and the checkpoint paths under it) at ``folder``."""
    old = state["dirpath"]

    def moved(path: str) -> str:
        return folder + path[len(old) :] if old and path.startswith(old + os.sep) else path

    for key in ("best_model_path", "kth_best_model_path", "last_model_path"):
        if isinstance(state.get(key), str):
            state[key] = moved(state[key])
    if isinstance(state.get("best_k_models"), dict):
        state["best_k_models"] = {moved(path): score for path, score in state["best_k_models"].items()}
    state["dirpath"] = folder
