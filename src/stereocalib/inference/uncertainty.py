"""Per-parameter 1-sigma uncertainty of a network calibration, and its fusion over a sequence of pairs.

The networks predict point estimates only. The sigma of one pair's estimate of parameter p (real units at the
image's own resolution: px for fx, fy, u0, v0, disparity; m for baseline, tx, ty, tz; rad for pitch, yaw,
roll) combines three parts in quadrature, sigma_p = sqrt(validation_p^2 + domain_p^2 + mirror_p^2):

- validation: the model's error scale, sqrt(pi / 2) * its mean absolute error on its validation split (never
  the test split). sqrt(pi / 2) = 1.2533 turns a mean absolute error into the standard deviation of a Gaussian
  with that error. It is measured in the network's scale-free quantities (log(fx / W), (u0 + 0.5) / W, ...;
  :mod:`stereocalib.models.targets`), so it transfers to any resolution, and converted at the estimate
  (fx: sigma_fx = fx sinh(sigma_log) ~ fx sigma_log; u0: sigma * W). It describes validation data like the
  training data (synthetic streets); on real images the true errors are typically larger.
- domain: the real-image term, a scale-free sigma per parameter measured on real pairs with published calibration
  (``bench/real_data.py --store-domain``): synthetic validation cannot see how much worse the network is on real
  streets, so without it the sigmas would be far too small there. Converted like the validation part.
- mirror: half the difference between the estimates from the pair and from its mirrored-and-swapped pair
  (mapped back), i.e. each one's distance from their mean, which is the estimate returned. It flags pairs on
  which the network is unstable; it is 0 without the mirror test-time augmentation.
Without validation statistics (a training checkpoint loaded without validation data), the validation part is
the spread of the training labels (the error of knowing only the prior), an upper bound.

A scene unlike the training data (not a forward road view: :func:`stereocalib.inference.checks.scene_warnings`)
widens the network's baseline and height sigmas by a measured factor (:func:`widened`); the growth goes into the
domain part, since it is the same bias in every frame of such a scene.

Fusing the frames of a sequence: values by inverse-variance weights w_i (normalised to sum 1;
:func:`stereocalib.core.fusion.fuse_many`). The fused variance is that of the weighted mean when the mirror
parts m_i are independent and the validation parts v_i correlate with rho between frames of one drive:
r^2 sum w_i^2 (m_i^2 + (1 - rho) v_i^2) + rho (sum w_i v_i)^2, with r >= 1 the Birge ratio sqrt(chi^2 / (N - 1))
(frames that disagree more than their sigmas say widen the independent part). rho is measured on the validation
split's drives; when unknown it is 1, so fusion never shrinks the validation part.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereocalib.core.fusion import fuse_many
from stereocalib.core.scale_free import from_scale_free, to_scale_free

#: Standard deviation of a Gaussian per unit of its mean absolute error.
GAUSSIAN_SIGMA_PER_MAE = math.sqrt(math.pi / 2.0)


@dataclass
class ValidationStats:
    """A model's measured error scale per parameter, from its validation split.

    sigma: sqrt(pi / 2) * MAE of the scale-free quantity (log ratio for fx, fy, disparity; fraction of the
    side for u0, v0; m or rad otherwise); correlation: of the signed errors of two pairs of one episode
    (clipped to [0, 1]); mae: the MAE in real units (px, m, rad) at the validation images' size ``image_size``;
    mirror_mae: the mean mirror part (real units), for information; domain: the real-image term, a scale-free
    sigma per parameter measured on real pairs (the error synthetic validation does not see; empty: none measured),
    with domain_source saying on what.
    """

    sigma: dict[str, float]
    correlation: dict[str, float] = field(default_factory=dict)
    pairs: int = 0
    image_size: list[int] | None = None
    mae: dict[str, float] = field(default_factory=dict)
    mirror_mae: dict[str, float] = field(default_factory=dict)
    source: str = "validation split"
    domain: dict[str, float] = field(default_factory=dict)
    domain_source: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "sigma_scale_free": self.sigma,
            "correlation": self.correlation,
            "pairs": self.pairs,
            "image_size": self.image_size,
            "mae": self.mae,
            "mirror_mae": self.mirror_mae,
            "source": self.source,
            "domain_sigma_scale_free": self.domain,
            "domain_source": self.domain_source,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ValidationStats:
        return cls(
            dict(d["sigma_scale_free"]),
            dict(d.get("correlation", {})),
            int(d.get("pairs", 0)),
            d.get("image_size"),
            dict(d.get("mae", {})),
            dict(d.get("mirror_mae", {})),
            str(d.get("source", "validation split")),
            dict(d.get("domain_sigma_scale_free", {})),
            str(d.get("domain_source", "")),
        )


def real_sigma(name: str, sigma: float, value: float, size: tuple[int, int]) -> float:
    """A scale-free sigma of output ``name`` as a real-unit sigma at ``value`` for an image of ``size`` (W, H)."""
    s = np.asarray(size, dtype=np.float64)
    q = to_scale_free(name, float(value), s)
    return float(abs(from_scale_free(name, q + sigma, s) - from_scale_free(name, q - sigma, s))) / 2.0


def measure(errors: np.ndarray, episodes: Sequence[Any], names: Sequence[str]) -> tuple[dict, dict]:
    """Signed scale-free errors (N, k) of N validation pairs -> (sigma, correlation) per name.

    correlation = sum over episodes of sum_{i != j} e_i e_j / number of such ordered pairs, divided by mean(e^2):
    the intraclass correlation of the errors of frames of one drive (0 when no episode has two pairs).
    """
    episodes = np.asarray([str(e) for e in episodes])
    sigma, correlation = {}, {}
    for c, name in enumerate(names):
        e = errors[:, c]
        ok = np.isfinite(e)
        if not ok.any():
            continue
        e_ok, ep = e[ok], episodes[ok]
        sigma[name] = float(GAUSSIAN_SIGMA_PER_MAE * np.mean(np.abs(e_ok)))
        cross, count = 0.0, 0
        for episode in np.unique(ep):
            x = e_ok[ep == episode]
            cross += float(x.sum() ** 2 - (x * x).sum())
            count += len(x) * (len(x) - 1)
        power = float(np.mean(e_ok * e_ok))
        correlation[name] = float(np.clip(cross / count / power, 0.0, 1.0)) if count and power > 0 else 0.0
    return sigma, correlation


def fuse_frames(
    values: Sequence[Mapping[str, float]],
    sigmas: Sequence[Mapping[str, float]],
    validation: Sequence[Mapping[str, float]],
    correlation: Mapping[str, float],
) -> tuple[dict[str, float], dict[str, float]]:
    """Fuse per-frame estimates (values, total sigmas s_i, validation parts v_i; real units) -> (values, sigmas).

    See the module docstring; a parameter without a correlation entry counts as fully correlated (rho = 1).
    """
    fused, s_iv = fuse_many(values, sigmas)
    out_sigma = {}
    for name, x in fused.items():
        rows = [
            (float(v[name]), float(s[name]), float(p.get(name, s[name])))
            for v, s, p in zip(values, sigmas, validation)
            if name in v and math.isfinite(v[name]) and math.isfinite(s.get(name, math.nan)) and s[name] > 0
        ]
        if len(rows) < 2:
            out_sigma[name] = s_iv[name]
            continue
        x_i, s_i, v_i = (np.array(c) for c in zip(*rows))
        w = 1.0 / s_i**2
        w /= w.sum()
        birge = max(1.0, math.sqrt(float(np.sum(((x_i - x) / s_i) ** 2) / (len(rows) - 1))))
        rho = float(correlation.get(name, 1.0))
        independent = np.sum(w**2 * (s_i**2 - rho * v_i**2))  # m_i^2 + (1 - rho) v_i^2, as s_i^2 = m_i^2 + v_i^2
        out_sigma[name] = math.sqrt(birge**2 * float(independent) + rho * float(np.sum(w * v_i)) ** 2)
    return fused, out_sigma


def widened(calibration, names: Sequence[str], factor: float):
    """``calibration`` (a :class:`~stereocalib.inference.calibration.Calibration`) with the sigmas of ``names`` that
    come from the network multiplied by ``factor``: the domain part grows, sqrt((factor sigma)^2 - v^2 - m^2), so
    that the total is ``factor`` times the old one. Known values and geometric results keep theirs;
    ``diagnostics["uncertainty_widened"]`` lists the factor per widened parameter."""
    source = calibration.diagnostics.get("source", {})
    parts = dict(calibration.diagnostics.get("uncertainty_parts", {}))
    domain = dict(parts.get("domain", {}))
    sigma = dict(calibration.sigma)
    done = {}
    for name in names:
        s = float(sigma.get(name, math.nan))
        if source.get(name) != "network" or not math.isfinite(s) or s <= 0:
            continue
        others = s**2 - float(domain.get(name, 0.0)) ** 2
        sigma[name] = factor * s
        domain[name] = math.sqrt(max(sigma[name] ** 2 - others, 0.0))
        done[name] = factor
    if not done:
        return calibration
    parts["domain"] = domain
    diagnostics = {**calibration.diagnostics, "uncertainty_parts": parts, "uncertainty_widened": done}
    return calibration.replace(sigma=sigma, diagnostics=diagnostics)
