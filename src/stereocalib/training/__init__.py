"""Training library: config, data preparation, the Lightning module, checkpoints and curves.

Entry points: :func:`stereocalib.cli.train.train` (what ``stereocalib train`` runs) and
:func:`stereocalib.training.checkpoint.load_checkpoint` (a trained network for prediction and evaluation).
"""

from stereocalib.training.checkpoint import LoadedModel, load_checkpoint
from stereocalib.training.config import TrainConfig

__all__ = ["LoadedModel", "TrainConfig", "load_checkpoint"]
