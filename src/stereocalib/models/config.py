"""`ModelConfig`: what a trained network is (architecture, backbone, outputs, input size), without how it was trained.

Inference needs only this: a shipped model's ``model.json`` stores it under ``model``, a training checkpoint's
config holds it among the training keys (:meth:`ModelConfig.from_dict` takes those and ignores the rest).
:func:`build` makes the network it describes (docs/design.md section 2).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from stereocalib.core.params import OUTPUTS, PAPER_PARAMS, POINT, RIG_FIELDS
from stereocalib.errors import StereocalibError

#: Output sets: ``all`` = the paper's 10 parameters + yaw, roll + X, Y, Z; ``paper`` = the paper's 13; ``rig`` = the
#: 11 rig parameters alone, without the reference pixel's disparity and 3D point (which the image cannot show: the
#: pixel is drawn at random), for the baseline loss (the CPL compares 3D points, so it needs them).
OUTPUT_SETS: dict[str, tuple[str, ...]] = {"all": OUTPUTS, "paper": PAPER_PARAMS + POINT, "rig": RIG_FIELDS}
#: What a config may name, here without PyTorch so that a shipped model.json validates in the core install
#: (``models.networks``, ``models.losses`` and ``models.backbones`` build them; a test keeps the lists equal).
ARCHS = ("mn", "sn", "single", "average")
#: Output layers: ``mlp`` = one Dense 120-84-1 head per output (the paper's); ``linear`` = one dense layer to all
#: outputs (HomographyNet's regression layer, for Deep-Homo).
HEADS = ("mlp", "linear")
LOSSES = ("baseline", "cpl-u", "cpl-a")
BACKBONE_NAMES = (
    "small",
    "mobilenet_v3_small",
    "mobilenet_v3_large",
    "resnet18",
    "resnet34",
    "efficientnet_lite0",
    "inception_v3",
    "homographynet",
)


@dataclass(frozen=True)
class ModelConfig:
    """A calibration network: arch ``mn`` | ``sn`` | ``single`` | ``average``; backbone (one of
    :data:`BACKBONE_NAMES`); shared (MN with one backbone for both images); head ``mlp`` | ``linear``; loss
    ``baseline`` | ``cpl-u`` | ``cpl-a`` (CPL-A holds learned weights); outputs ``all`` | ``paper``; min_disparity
    (px guard of the CPL layers); input_size (W, H) px the images are resized to; pretrained: start from ImageNet
    weights when built for training; probes: outputs whose heads read the features through a stop-gradient
    (still trained and predicted, but their errors do not shape the backbone)."""

    arch: str = "mn"
    backbone: str = "small"
    shared: bool = False
    head: str = "mlp"
    loss: str = "cpl-a"
    outputs: str = "all"
    min_disparity: float = 0.01
    input_size: tuple[int, int] = (224, 112)
    pretrained: bool = False
    probes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_size", tuple(int(v) for v in self.input_size))
        object.__setattr__(self, "probes", tuple(str(v) for v in self.probes))
        choices = {"arch": ARCHS, "head": HEADS, "backbone": BACKBONE_NAMES, "loss": LOSSES,
                   "outputs": tuple(OUTPUT_SETS)}  # fmt: skip
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise StereocalibError(f"config {name}: {getattr(self, name)!r} is not one of {', '.join(allowed)}")
        if self.loss != "baseline" and not set(POINT) <= set(OUTPUT_SETS[self.outputs]):
            raise StereocalibError(
                f"config outputs: {self.outputs!r} has no 3D point, which loss {self.loss!r} compares; "
                "use loss 'baseline' or outputs 'all'"
            )
        unknown = [n for n in self.probes if n not in OUTPUT_SETS[self.outputs]]
        if unknown or len(self.probes) >= len(OUTPUT_SETS[self.outputs]):
            raise StereocalibError(
                f"config probes: {', '.join(unknown) or 'every output'} cannot be a probe; name some of the "
                f"outputs {', '.join(OUTPUT_SETS[self.outputs])} and leave at least one to train the backbone"
            )
        if len(self.input_size) != 2 or min(self.input_size) < 16:
            raise StereocalibError(f"config input_size: expected [W, H] >= 16 px, got {list(self.input_size)}")
        if not (self.min_disparity > 0 and self.min_disparity < float("inf")):
            raise StereocalibError("config min_disparity must be > 0")

    @property
    def output_names(self) -> tuple[str, ...]:
        return OUTPUT_SETS[self.outputs]

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["input_size"] = list(self.input_size)
        out["probes"] = list(self.probes)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any], source: str = "config") -> ModelConfig:
        """The model keys of ``values`` (a model config, or a whole training config); other keys are ignored."""
        if not isinstance(values, dict):
            raise StereocalibError(f"{source}: expected a mapping of model config keys")
        try:
            return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})
        except (TypeError, ValueError) as e:
            raise StereocalibError(f"{source}: {e}") from None


def build(config: ModelConfig, pretrained: bool | None = None):
    """The network ``config`` describes (``pretrained`` overrides the config's, e.g. False when weights follow)."""
    from stereocalib.models.networks import CalibrationNet

    return CalibrationNet(
        config.arch,
        config.backbone,
        pretrained=config.pretrained if pretrained is None else pretrained,
        shared=config.shared,
        outputs=config.output_names,
        loss=config.loss,
        min_disparity=config.min_disparity,
        head=config.head,
        probes=config.probes,
    )


#: Prefix of the network's keys in a training checkpoint's state_dict (the Lightning module holds it as ``model``).
CHECKPOINT_PREFIX = "model."


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """The raw dict of a training checkpoint (``RUN/best.ckpt``); a missing or foreign file is a one-line error."""
    import torch

    path = Path(path)
    if path.is_dir():
        raise StereocalibError(
            f"{path}: is a folder but not a shipped model (no model.json); pass RUN/best.ckpt or a folder written "
            "by `stereocalib export --ship`"
        )
    if not path.is_file():
        raise StereocalibError(f"{path}: checkpoint not found (train one with `stereocalib train`)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unpickling or zip error means "not a checkpoint"
        raise StereocalibError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "config" not in ckpt.get("hyper_parameters", {}) or "state_dict" not in ckpt:
        raise StereocalibError(f"{path}: not a stereocalib training checkpoint (no config or state_dict)")
    return ckpt


def load_network(path: str | os.PathLike):
    """(network in eval mode, its ModelConfig, info {epoch, global_step, stereocalib, method}) of a checkpoint."""
    ckpt = read_checkpoint(path)
    config = ModelConfig.from_dict(dict(ckpt["hyper_parameters"]["config"]), f"{path}: config")
    model = build(config, pretrained=False)
    state = {k[len(CHECKPOINT_PREFIX) :]: v for k, v in ckpt["state_dict"].items() if k.startswith(CHECKPOINT_PREFIX)}
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise StereocalibError(f"{path}: weights do not fit the config's network ({e})") from None
    info = {k: ckpt.get(k) for k in ("epoch", "global_step", "stereocalib") if k in ckpt}
    info["method"] = dict(ckpt["hyper_parameters"]["config"]).get("method")
    return model.eval(), config, info
