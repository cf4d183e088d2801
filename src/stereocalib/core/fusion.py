"""Inverse-variance fusion of independent estimates of the calibration parameters, per parameter.

Each estimate is a dict of values (the section-1 units) with a dict of 1-sigma uncertainties in the same
units. For a parameter, the estimates with a finite value and a finite sigma > 0 combine as
x = sum(x_i / s_i^2) / sum(1 / s_i^2), s = sum(1 / s_i^2)^-1/2. A sigma of 0 is exact: those values win
(averaged if several). A missing or infinite sigma is uninformative: such a value is used only when no
estimate has a finite sigma (the first one, with sigma inf). NaN values are ignored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence


def _fuse_one(pairs: list[tuple[float, float]]) -> tuple[float, float]:
    pairs = [(x, s) for x, s in pairs if math.isfinite(x) and not math.isnan(s)]
    exact = [x for x, s in pairs if s == 0.0]
    if exact:
        return sum(exact) / len(exact), 0.0
    weighted = [(x, 1.0 / (s * s)) for x, s in pairs if math.isfinite(s) and s > 0]
    if weighted:
        total = sum(w for _, w in weighted)
        return sum(x * w for x, w in weighted) / total, 1.0 / math.sqrt(total)
    return (pairs[0][0], math.inf) if pairs else (math.nan, math.nan)


def fuse_many(
    estimates: Sequence[Mapping[str, float]], sigmas: Sequence[Mapping[str, float]]
) -> tuple[dict[str, float], dict[str, float]]:
    """Fuse a sequence of estimates (e.g. one per frame) -> (values, sigmas) for every parameter named."""
    if len(estimates) != len(sigmas):
        raise ValueError(f"{len(estimates)} estimates but {len(sigmas)} sigma dicts")
    names = list(dict.fromkeys(k for e in estimates for k in e))
    values, out_sigma = {}, {}
    for name in names:
        pairs = [(float(e[name]), float(s.get(name, math.inf))) for e, s in zip(estimates, sigmas) if name in e]
        values[name], out_sigma[name] = _fuse_one(pairs)
    return values, out_sigma


def fuse(
    prior: Mapping[str, float],
    prior_sigma: Mapping[str, float],
    geometric: Mapping[str, float],
    geometric_sigma: Mapping[str, float],
) -> tuple[dict[str, float], dict[str, float]]:
    """Fuse a prior (e.g. the network's) with a geometric estimate; parameters of either are returned."""
    return fuse_many([prior, geometric], [prior_sigma, geometric_sigma])
