"""Layer 6: training (docs/design.md section 2): config, data loaders, the Lightning module, checkpoints, curves.

Entry points: :func:`stereocalib.training.trainer.train` (what ``stereocalib train`` runs),
:func:`stereocalib.training.checkpoint.load_checkpoint` (a run's network with its training config) and
:func:`stereocalib.training.shipping.ship` (a checkpoint -> the shipped-model folder).
"""

from stereocalib.training.checkpoint import LoadedModel, load_checkpoint
from stereocalib.training.config import TrainConfig

__all__ = ["LoadedModel", "TrainConfig", "load_checkpoint"]
