"""Evaluation metrics (docs/design.md section 7) over a test set, per parameter, on numpy arrays or torch tensors.

Inputs of shape (N,) or (N, P) (one column per parameter) are converted to float64 numpy; every
per-parameter function reduces over axis 0. Samples whose ground truth is NaN are skipped (real datasets
lack some values, e.g. KITTI's mount pitch) and :func:`count_valid` counts the others. A NaN *prediction*
against a known truth is not skipped: it makes MAE, NMAE and the median NaN, and counts as a miss in the
HFoV accuracy and AUC, so a method that fails to predict never looks better for it. A set with no valid
sample, or an NMAE whose denominator is 0 (e.g. roll = 0 on every Cityscapes frame), gives NaN.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from decimal import ROUND_DOWN, Decimal
from typing import Any

import numpy as np

from stereocalib.core.camera import hfov
from stereocalib.core.params import ANGLES, OUTPUTS, UNITS

HFOV_THRESHOLDS_DEG: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
AUC_THRESHOLDS_DEG: tuple[int, ...] = (1, 5, 10)


def as_array(x) -> np.ndarray:
    """A numpy float64 copy of an array-like or a torch tensor (any device, detached)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().double().numpy()
    return np.array(x, dtype=np.float64)


def _result(x: np.ndarray):
    return float(x) if np.ndim(x) == 0 else x


def _valid_errors(y_true, y_pred) -> tuple[np.ndarray, np.ndarray]:
    t, p = as_array(y_true), as_array(y_pred)
    if t.shape != p.shape:
        raise ValueError(f"y_true and y_pred differ in shape: {t.shape} vs {p.shape}")
    valid = ~np.isnan(t)
    return valid, np.where(valid, np.abs(p - t), 0.0)


def count_valid(y_true) -> int | np.ndarray:
    """Number of samples with known (non-NaN) ground truth, per column."""
    count = (~np.isnan(as_array(y_true))).sum(axis=0)
    return int(count) if np.ndim(count) == 0 else count


def _mean_over_valid(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    n = valid.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(valid, values, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)


def mae(y_true, y_pred):
    """Mean absolute error over samples with known truth (units of the input)."""
    valid, err = _valid_errors(y_true, y_pred)
    return _result(_mean_over_valid(err, valid))


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den != 0, num / np.where(den != 0, den, 1.0), np.nan)


def nmae(y_true, y_pred):
    """NMAE = MAE / mean(|y|) over samples with known truth (paper Eq. NMAE; dimensionless)."""
    valid, err = _valid_errors(y_true, y_pred)
    t = np.nan_to_num(as_array(y_true))
    return _result(_ratio(_mean_over_valid(err, valid), _mean_over_valid(np.abs(t), valid)))


def truncate(x, decimals: int = 3):
    """Truncate toward zero (not round) to ``decimals`` decimal places (NaN stays).

    Works on the decimal value after rounding binary noise away at 12 significant digits, so that a value
    that is mathematically 0.125 but computes as 0.12499999999999997 truncates to 0.125, not 0.124.
    """
    quantum = Decimal(1).scaleb(-decimals)

    def one(v: float) -> float:
        if not math.isfinite(v):
            return v
        return float(Decimal(f"{v:.12g}").quantize(quantum, rounding=ROUND_DOWN))

    return _result(np.vectorize(one, otypes=[np.float64])(as_array(x)))


def nmae_paper(y_true, y_pred):
    """The reference code's NMAE variant, only to sit beside the paper's tables (docs/design.md section 2).

    MAE / mean(y) with the *signed* mean in the denominator (hence the paper's negative NMAE for parameters
    with negative values), truncated toward zero to 3 decimals (0.1239 -> 0.123, -0.1239 -> -0.123).
    """
    valid, err = _valid_errors(y_true, y_pred)
    t = np.nan_to_num(as_array(y_true))
    return truncate(_ratio(_mean_over_valid(err, valid), _mean_over_valid(t, valid)), 3)


def median_ae(y_true, y_pred):
    """Median absolute error over samples with known truth (units of the input)."""
    valid, err = _valid_errors(y_true, y_pred)
    columns = zip(err.reshape(len(err), -1).T, valid.reshape(len(valid), -1).T)
    # np.median propagates the NaN error of a missing prediction (on purpose, see the module doc).
    med = np.array([np.median(e[v]) if v.any() else np.nan for e, v in columns])
    return _result(med.reshape(err.shape[1:]))


def hfov_deg(fx, width):
    """Horizontal field of view in degrees (:func:`stereocalib.core.camera.hfov`; fx <= 0 has none: NaN)."""
    return _result(np.degrees(hfov(as_array(fx), as_array(width))))


def hfov_error_deg(fx_true, fx_pred, width):
    """|H(fx_pred) - H(fx_true)| in degrees per sample; NaN where fx_true is NaN (skipped downstream),
    +inf where only the prediction is NaN (a miss)."""
    true, pred = as_array(fx_true), as_array(fx_pred)
    err = np.abs(as_array(hfov_deg(pred, width)) - as_array(hfov_deg(true, width)))
    return np.where(np.isnan(true), np.nan, np.where(np.isnan(err), np.inf, err))


def _finite_or_inf(err_deg) -> np.ndarray:
    e = as_array(err_deg).ravel()
    return e[~np.isnan(e)]


def hfov_accuracy(err_deg, thresholds: Iterable[float] = HFOV_THRESHOLDS_DEG) -> dict[str, float]:
    """Fraction of samples with error <= t degrees, for each t, keyed ``f"{t:g}"`` ("0".."5").

    ``<=`` (not ``<``) so that t = 0 counts exact hits; with real-valued predictions almost nothing is
    exactly 0, so the t = 0 column is ~0 (as in the paper's tables). NaN errors are skipped.
    """
    e = _finite_or_inf(err_deg)
    return {f"{t:g}": (float(np.mean(e <= t)) if e.size else math.nan) for t in thresholds}


def auc(err_deg, max_deg: float) -> float:
    """Area under the recall-vs-threshold curve on [0, max_deg], normalised to [0, 1] (GeoCalib's protocol).

    The curve joins (0, 0) and the points (e_(i), i / N) of the sorted errors below ``max_deg`` linearly
    and holds its last recall up to ``max_deg``; trapezoidal area divided by ``max_deg``. NaN errors are
    skipped; +inf errors count as misses. Not rounded (GeoCalib rounds to 4 decimals for display).
    """
    e = np.sort(_finite_or_inf(err_deg))
    if e.size == 0:
        return math.nan
    k = int(np.searchsorted(e, max_deg, side="left"))
    x = np.concatenate([[0.0], e[:k], [max_deg]])
    recall = np.concatenate([[0.0], np.arange(1, k + 1) / e.size, [k / e.size]])
    return float(np.sum(np.diff(x) * (recall[1:] + recall[:-1]) / 2.0) / max_deg)


# --- the metrics.json structure (docs/design.md section 7) ---------------------------------------------------------
def _columns(y, names: Sequence[str] | None, what: str) -> dict[str, np.ndarray]:
    if isinstance(y, Mapping):
        return {k: as_array(v).reshape(-1) for k, v in y.items()}
    a = as_array(y)
    if names is None or a.ndim != 2 or a.shape[1] != len(names):
        raise ValueError(f"{what}: an (N, P) array needs names with P entries (got shape {a.shape})")
    return {name: a[:, i] for i, name in enumerate(names)}


def _json_value(x) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else x


def evaluate_predictions(
    y_true: Mapping[str, Any] | Any,
    y_pred: Mapping[str, Any] | Any,
    width,
    params: Sequence[str] | None = None,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """All metrics of one method on one test set, in the ``metrics.json`` layout of docs/design.md section 7.

    ``y_true``/``y_pred``: {param: (N,)} dicts, or (N, P) arrays/tensors with column ``names``; angles in
    radians. ``width``: image width in px (scalar or per sample) for the HFoV metrics, computed from fx.
    ``params``: the parameters to report (default: those in both, in OUTPUTS order, then the rest).
    Returns ``{"n", "n_valid", "nmae", "nmae_paper", "mae", "median_ae", "hfov_acc", "auc"}`` (the caller
    adds method, dataset and split); MAE and median in px and m, angles in degrees; NaN -> None.
    """
    true, pred = _columns(y_true, names, "y_true"), _columns(y_pred, names, "y_pred")
    if params is None:
        common = [p for p in true if p in pred]
        params = [p for p in OUTPUTS if p in common] + [p for p in common if p not in OUTPUTS]
    missing = [p for p in params if p not in true or p not in pred]
    if missing:
        raise ValueError(f"parameters missing from y_true or y_pred: {missing}")
    lengths = {len(true[p]) for p in params} | {len(pred[p]) for p in params}
    if len(lengths) > 1:
        raise ValueError(f"parameters have different sample counts: {sorted(lengths)}")
    n = lengths.pop() if lengths else 0

    out: dict[str, Any] = {"n": n, "n_valid": {}, "nmae": {}, "nmae_paper": {}, "mae": {}, "median_ae": {}}
    for p in params:
        t, y = true[p], pred[p]
        scale = math.degrees(1.0) if p in ANGLES else 1.0
        out["n_valid"][p] = count_valid(t)
        out["nmae"][p] = _json_value(nmae(t, y))
        out["nmae_paper"][p] = _json_value(nmae_paper(t, y))
        out["mae"][p] = _json_value(mae(t, y) * scale)
        out["median_ae"][p] = _json_value(median_ae(t, y) * scale)

    if "fx" in true and "fx" in pred:
        err = hfov_error_deg(true["fx"], pred["fx"], width)
        out["hfov_acc"] = {k: _json_value(v) for k, v in hfov_accuracy(err).items()}
        out["auc"] = {f"{t:g}": _json_value(auc(err, t)) for t in AUC_THRESHOLDS_DEG}
    else:
        out["hfov_acc"] = {f"{t:g}": None for t in HFOV_THRESHOLDS_DEG}
        out["auc"] = {f"{t:g}": None for t in AUC_THRESHOLDS_DEG}
    return out


_HIGHER_IS_BETTER = {"hfov_acc", "auc"}
_UNIT_LABEL = {"px": "px", "m": "m", "rad": "deg"}


def metrics_table_markdown(
    metrics_by_method: Mapping[str, Mapping[str, Any]],
    params: Sequence[str] | None = None,
    metric: str = "nmae",
    digits: int = 3,
) -> str:
    """A Markdown table: one row per method, one column per parameter (or threshold for ``hfov_acc`` and
    ``auc``), the best value of each column in bold; missing values as "-".

    ``metric``: ``nmae``, ``nmae_paper``, ``mae``, ``median_ae`` (columns labelled with units, angles in
    degrees), ``hfov_acc`` (columns are thresholds in degrees) or ``auc``.
    """
    blocks = {name: m.get(metric, {}) for name, m in metrics_by_method.items()}
    if params is None:
        params = list(dict.fromkeys(k for block in blocks.values() for k in block))
    if metric in ("mae", "median_ae"):
        headers = [f"{p} [{_UNIT_LABEL.get(UNITS.get(p, ''), UNITS.get(p, '?'))}]" for p in params]
    elif metric in _HIGHER_IS_BETTER:
        headers = [f"{p} deg" for p in params]
    else:
        headers = list(params)
    best = {}
    for p in params:
        values = [b[p] for b in blocks.values() if b.get(p) is not None]
        if values:
            best[p] = max(values) if metric in _HIGHER_IS_BETTER else min(values, key=abs)
    lines = ["| Method | " + " | ".join(headers) + " |", "|---|" + "---|" * len(params)]
    for name, block in blocks.items():
        cells = []
        for p in params:
            v = block.get(p)
            text = "-" if v is None else f"{v:.{digits}f}"
            cells.append(f"**{text}**" if v is not None and v == best.get(p) else text)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
