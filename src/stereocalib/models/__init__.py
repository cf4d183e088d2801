"""Calibration networks (MN, SN), their backbones and target parameterisation."""

from stereocalib.models.backbones import BACKBONES, build_backbone
from stereocalib.models.networks import ARCHS, CalibrationNet
from stereocalib.models.targets import TargetCodec

__all__ = ["ARCHS", "BACKBONES", "CalibrationNet", "TargetCodec", "build_backbone"]
