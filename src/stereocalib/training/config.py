"""Training configuration: one YAML file per method (keys = the fields of :class:`TrainConfig`).

The methods' configs ship inside the package (``stereocalib/assets/configs/NAME.yaml``), so ``--config
sn-cpl-a`` works from any folder; a path to a YAML file of one's own works too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from importlib import resources
from os import PathLike
from pathlib import Path
from typing import Any

import yaml

from stereocalib.atomic import atomic_write_text
from stereocalib.errors import StereocalibError
from stereocalib.models.config import OUTPUT_SETS, ModelConfig

LR_SCHEDULES = ("constant", "onecycle", "cosine")
#: Most epochs a run may ask for (a guard against a typo that would train for ever).
MAX_EPOCHS = 10_000


def builtin_configs() -> Path:
    """The folder of the configs that ship with the package (one ``METHOD.yaml`` per method)."""
    return Path(str(resources.files("stereocalib.assets").joinpath("configs")))


def builtin_names() -> list[str]:
    return sorted(p.stem for p in builtin_configs().glob("*.yaml"))


def resolve_config(spec: str | PathLike) -> Path:
    """A config given as a file path, or as the name of a built-in config (``sn-cpl-a``) -> its path."""
    path = Path(spec)
    if path.is_file():
        return path
    builtin = builtin_configs() / f"{path.name}.yaml"
    if path.suffix == "" and path.name == str(spec) and builtin.is_file():
        return builtin
    raise StereocalibError(
        f"{spec}: no such config file, and not a built-in config (built-in: {', '.join(builtin_names())})"
    )


@dataclass
class TrainConfig:
    """Everything a training run needs besides the data folder (defaults: the paper's Adam 1e-3, batch 16).

    method: name written into metrics.json (e.g. ``mn-cpl-a``); arch: ``mn`` | ``sn`` | ``single`` (left image
    only, Deep-Calib) | ``average`` (the training-set mean, no training); head: ``mlp`` (the paper's Dense
    120-84-1 per output) | ``linear`` (one dense layer, Deep-Homo); shared: MN with one
    backbone for both images (Siamese); backbone / pretrained: see :mod:`stereocalib.models.backbones`;
    loss: ``baseline`` | ``cpl-u`` | ``cpl-a``; outputs: ``all`` (15) | ``paper`` (13, the cvgl protocol) |
    ``rig`` (11, baseline loss only); probes: outputs trained through a stop-gradient, so that they do not shape the
    backbone (see :class:`~stereocalib.models.config.ModelConfig`);
    points: CPL points per sample (1 = the reference pixel; K > 1 adds K - 1 pixels from the true disparity map);
    min_disparity: px guard before dividing by a disparity; input_size: network input [W, H] px (images are
    resized, labels are scale-free so nothing else changes); lr_schedule: ``constant`` | ``onecycle`` |
    ``cosine``; patience: early-stopping epochs without a better validation error; mirror: the mirror-and-swap
    augmentation; augment: ``none`` | ``photometric`` (camera and sensor randomisation) | ``full`` (that and a
    centred zoom; :mod:`stereocalib.training.augment`); hide: the probability that a training pair has its upper
    or lower part flattened (``augment.hide``); recompute_bn: re-estimate BatchNorm statistics over the
    training set after training; bn_batches: at most this many training batches for it; towns: train and validate
    on these town styles only (empty: all; the cross-town protocol trains on town 1).
    """

    method: str = "mn-cpl-a"
    # The network's keys, with ModelConfig's defaults (lists here: they are read from and written to YAML).
    arch: str = ModelConfig.arch
    shared: bool = ModelConfig.shared
    head: str = ModelConfig.head
    backbone: str = ModelConfig.backbone
    pretrained: bool = ModelConfig.pretrained
    loss: str = ModelConfig.loss
    outputs: str = ModelConfig.outputs
    probes: list[str] = dataclasses.field(default_factory=lambda: list(ModelConfig.probes))
    points: int = 1
    min_disparity: float = ModelConfig.min_disparity
    input_size: list[int] = dataclasses.field(default_factory=lambda: list(ModelConfig.input_size))
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_schedule: str = "constant"
    max_epochs: int = 30
    patience: int = 5
    mirror: bool = True
    augment: str = "none"
    hide: float = 0.0
    recompute_bn: bool = True
    bn_batches: int = 200
    seed: int = 0
    num_workers: int = 0
    cache: bool = False
    towns: list[int] = dataclasses.field(default_factory=list)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        _ = self.model  # ModelConfig checks the model keys (arch, backbone, loss, outputs, input size, ...)
        from stereocalib.training.transforms import AUGMENTS

        if self.augment not in AUGMENTS:
            raise StereocalibError(f"config augment: {self.augment!r} is not one of {', '.join(AUGMENTS)}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise StereocalibError(f"config lr_schedule: {self.lr_schedule!r} is not one of {', '.join(LR_SCHEDULES)}")
        for name in ("points", "batch_size", "max_epochs", "bn_batches"):
            if int(getattr(self, name)) < 1:
                raise StereocalibError(f"config {name}: must be a positive integer, got {getattr(self, name)}")
        for name in ("patience", "num_workers", "seed"):
            if int(getattr(self, name)) < 0:
                raise StereocalibError(f"config {name}: must be >= 0, got {getattr(self, name)}")
        for name in ("lr", "weight_decay", "min_disparity"):
            if not math.isfinite(float(getattr(self, name))):
                raise StereocalibError(f"config {name}: must be a finite number, got {getattr(self, name)}")
        if not 0.0 <= float(self.hide) <= 1.0:
            raise StereocalibError(f"config hide: a probability in [0, 1], got {self.hide}")
        if not self.lr > 0:
            raise StereocalibError(f"config lr: must be > 0, got {self.lr}")
        if self.weight_decay < 0:
            raise StereocalibError(f"config weight_decay: must be >= 0, got {self.weight_decay}")
        if self.max_epochs > MAX_EPOCHS:
            raise StereocalibError(f"config max_epochs: {self.max_epochs} is more than the limit {MAX_EPOCHS}")

    @property
    def output_names(self) -> tuple[str, ...]:
        return OUTPUT_SETS[self.outputs]

    @property
    def model(self) -> ModelConfig:
        """The network this run trains (what a shipped model stores; inference needs nothing else)."""
        return ModelConfig.from_dict(self.to_dict())

    def replace(self, **changes: Any) -> TrainConfig:
        """A copy with the non-None ``changes`` applied (command-line overrides)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any], source: str = "config") -> TrainConfig:
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise StereocalibError(f"{source}: unknown keys {', '.join(unknown)} (known: {', '.join(known)})")
        try:
            return cls(**{k: _coerce(known[k].type, v, f"{source}: {k}") for k, v in values.items()})
        except (TypeError, ValueError) as e:
            raise StereocalibError(f"{source}: {e}") from None

    @classmethod
    def load(cls, path: str | PathLike) -> TrainConfig:
        """Read a YAML config (a file, or a built-in config's name); unknown keys and bad values are errors.

        A ``base:`` key names another config (a built-in name, or a path relative to this file's folder) whose
        values this file's keys override, so a variant lists only what it changes."""
        values = _read_values(resolve_config(path), ())
        return cls.from_dict(values, str(path))

    def save(self, path: str | PathLike) -> None:
        atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))


def _read_values(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """A config file's keys merged over those of its ``base`` chain (``chain``: the files that led here)."""
    if path.resolve() in chain:
        raise StereocalibError(f"{path}: its base chain comes back to it; remove the cycle from the base keys")
    try:
        values = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as e:
        raise StereocalibError(f"{path}: unreadable YAML ({e})") from None
    if not isinstance(values, dict):
        raise StereocalibError(f"{path}: expected a mapping of config keys")
    base = values.pop("base", None)
    if base is None:
        return values
    if not isinstance(base, str):
        raise StereocalibError(f"{path}: base must name a config (a built-in name or a YAML path), got {base!r}")
    local = path.parent / base
    inherited = _read_values(local if local.is_file() else resolve_config(base), (*chain, path.resolve()))
    return {**inherited, **values}


def _coerce(kind: str, value: Any, where: str) -> Any:
    """Values as their field types (YAML reads 1e-3 as a string; ints given as floats are fine)."""
    try:
        if kind == "bool":
            if not isinstance(value, bool):
                raise ValueError
            return value
        if kind == "int":
            if float(value) != int(float(value)):
                raise ValueError
            return int(float(value))
        if kind == "float":
            return float(value)
        if kind == "str":
            return str(value)
        if kind == "list[str]":
            if isinstance(value, str):
                raise ValueError
            return [str(v) for v in value]
        return [int(v) for v in value]
    except (TypeError, ValueError):
        raise StereocalibError(f"{where}: expected {kind}, got {value!r}") from None
