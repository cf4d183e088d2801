"""`Calibration`: the typed result of calibrating a rig (docs/design.md section 5).

A :class:`Calibration` holds the rig (px, m, rad at the images' own resolution), the 1-sigma of each reported
parameter in the same units, the image size, the network's disparity at its reference pixel, one-line warnings,
and diagnostics (plain values: how the estimate was made). It is immutable; :meth:`Calibration.to_json` is its
JSON view, a Cityscapes camera JSON plus those fields, with null wherever a value is unknown (never NaN).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import POINT, RIG_FIELDS


def json_safe(value: Any) -> Any:
    """Nested mappings and sequences with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:  # numpy / torch scalars
        return json_safe(value.item())
    return value


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class Calibration:
    """A rig's calibration with its uncertainty.

    rig: the estimate (fields not estimated are NaN); sigma: {parameter: 1-sigma} for the rig fields and
    ``disparity`` (px, m, rad; NaN unknown); image_size: (W, H) px of the images calibrated; disparity: px at the
    model's reference pixel (NaN if the model predicts none); point: that pixel's (X, Y, Z) in the vehicle frame, m
    (NaN if none); warnings: one line each; diagnostics: ``model``,
    ``crop`` [x0, y0, w, h], ``uncertainty_parts`` {validation, mirror}, ``uncertainty_source``, and when they
    apply ``refine`` (the ground-plane fit) and ``frames`` (frames fused).
    """

    rig: StereoRig
    sigma: Mapping[str, float]
    image_size: tuple[int, int]
    disparity: float = math.nan
    point: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    warnings: tuple[str, ...] = ()
    diagnostics: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _frozen({k: float(v) for k, v in self.sigma.items()}))
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        object.__setattr__(self, "disparity", float(self.disparity))
        object.__setattr__(self, "point", tuple(float(x) for x in self.point))
        object.__setattr__(self, "warnings", tuple(str(w) for w in self.warnings))
        object.__setattr__(self, "diagnostics", _frozen(self.diagnostics))

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view of the rig at :attr:`image_size`, degrees."""
        return math.degrees(self.rig.hfov(self.image_size[0]))

    def interval(self, name: str) -> tuple[float, float]:
        """The 1-sigma interval of a parameter. fx and fy are log-normal in the network's quantities (their sigma is
        fx sinh(s) for a log sigma s), so theirs is [fx e^-s, fx e^s] with s = asinh(sigma / fx), which stays
        positive however wide; every other parameter's is value +- sigma."""
        value, sigma = getattr(self.rig, name), self.sigma.get(name, math.nan)
        if name in ("fx", "fy") and value > 0 and math.isfinite(sigma):
            s = math.asinh(sigma / value)
            return value * math.exp(-s), value * math.exp(s)
        return value - sigma, value + sigma

    def values(self) -> dict[str, float]:
        """Every estimated output by name: the rig fields, ``disparity`` and the point's X, Y, Z (NaN unknown)."""
        return {**self.rig.to_dict(), "disparity": self.disparity, **dict(zip(POINT, self.point))}

    def replace(self, **changes: Any) -> Calibration:
        return dataclasses.replace(self, **changes)

    def with_diagnostics(self, **entries: Any) -> Calibration:
        return self.replace(diagnostics={**self.diagnostics, **entries})

    def to_json(self) -> dict[str, Any]:
        """A Cityscapes camera JSON (extrinsic, intrinsic) plus hfov_deg, uncertainty (1-sigma), uncertainty_interval
        (the 1-sigma interval, see :meth:`interval`), image_size, disparity, warnings and diagnostics; unknown values
        are null."""
        from stereocalib.io import cityscapes

        out = cityscapes.to_dict(self.rig)
        out.update(
            hfov_deg=self.hfov_deg,
            uncertainty={k: v for k, v in self.sigma.items() if k in RIG_FIELDS},
            uncertainty_interval={k: list(self.interval(k)) for k in RIG_FIELDS if k in self.sigma},
            image_size={"width": self.image_size[0], "height": self.image_size[1]},
            disparity=self.disparity,
            warnings=list(self.warnings),
            diagnostics=dict(self.diagnostics),
        )
        return json_safe(out)
