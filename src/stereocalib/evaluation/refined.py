"""The benchmark rows of the geometric refinement (beyond the paper): ``geometric`` and ``hybrid``.

Both run :func:`stereocalib.refine.refine` on every pair of a synthetic dataset split (docs/design.md section 3) and
build the metrics.json of docs/design.md section 7 (with ``method``, ``dataset`` and ``split``):

- ``geometric``: geometry alone, given the pair's true fx, fy, u0, v0 and baseline. The ground-plane fit of the
  SGBM disparity gives pitch, roll and tz; the same disparity map gives the disparity proxy at the reference
  pixel, and with the fitted pose the reference point's height Z (Z needs neither yaw nor tx, ty). tx, ty, yaw
  (unobservable from a ground plane) and X, Y (which need them) are not estimated.
- ``hybrid``: nothing given. A checkpoint's network (:class:`stereocalib.Calibrator`) predicts every output with
  its uncertainty; ``refine`` with the network's intrinsics and baseline fuses the network's pitch, roll and tz
  with the ground fit's by their sigmas (the fit's own, plus what the network's v0, fy and baseline sigmas do to
  it); the disparity proxy comes from SGBM, X, Y, Z from the fused rig.

Outputs a method did not estimate: metrics.json names them in ``given`` (the truth was an input) and
``not_estimated``; their ``n_valid``, ``nmae``, ``nmae_paper``, ``mae`` and ``median_ae`` are None, as are
``hfov_acc`` and ``auc`` (computed from fx) when fx was given, so a row never claims them. predictions.csv holds
``true_P`` and ``pred_P`` for every output P (the given value for a given P, empty for one not estimated),
``sigma_P`` for the rig fields, and the fit's diagnostics, one row per pair.

Weak evidence (textureless or sky-only pair, no ground in view): ``refine`` keeps the prior's pitch, roll and tz,
which for ``hybrid`` are the network's and for ``geometric`` the training split's mean (what the ``average`` method
predicts: the only pose knowledge short of geometry; it is also the fit's upright prior). Where SGBM leaves the
reference pixel without disparity, the disparity is the refined ground plane's there (``geometric``) or the
network's (``hybrid``). A network prior ``refine`` cannot use (a non-positive fx, fy, u0, v0 or baseline) is kept
as it is. Such pairs stay in the metrics and are counted under ``refine``.

``synth_right``: the right image is replaced by :func:`stereocalib.synth.warp.synthesize_right` of the left image
and the ground-truth disparity (the paper's real-data protocol), for the network and SGBM alike.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import GROUND_POSE, OUTPUTS, POINT, RIG_FIELDS, STEREO
from stereocalib.datasets.synthetic import SyntheticDataset
from stereocalib.errors import StereocalibError
from stereocalib.evaluation.metrics import evaluate_predictions
from stereocalib.refine import RefineResult, refine
from stereocalib.refine.stereo import as_uint8
from stereocalib.synth.warp import synthesize_right
from stereocalib.synth.writer import read_labels

METHODS: tuple[str, ...] = ("geometric", "hybrid")
#: Per method: the outputs whose truth it is given as input, and those it does not estimate.
GIVEN: dict[str, tuple[str, ...]] = {"geometric": STEREO, "hybrid": ()}
NOT_ESTIMATED: dict[str, tuple[str, ...]] = {"geometric": ("tx", "ty", "yaw", "X", "Y"), "hybrid": ()}
#: The per-parameter blocks of metrics.json that are None for outputs a method did not estimate.
PER_PARAM_BLOCKS: tuple[str, ...] = ("n_valid", "nmae", "nmae_paper", "mae", "median_ae")
POSE: tuple[str, ...] = GROUND_POSE

#: A method's knowledge of one pair before geometry: (sample, left, right) -> (prior rig, its 1-sigma per rig field
#: (a missing one is uninformative), the disparity at the reference pixel to use where SGBM has none, or None for
#: the refined ground plane's).
PriorFn = Callable[[dict[str, Any], Any, Any], tuple[StereoRig, dict[str, float], float | None]]


def synth_right_view(sample: dict[str, Any]):
    """The sample's right view synthesised from its left image and ground-truth disparity (same layout)."""
    if sample.get("disparity") is None:
        raise StereocalibError(
            f"sample {sample['meta'].get('id', '?')}: --synth-right needs a ground-truth "
            "disparity map, and this dataset has none"
        )
    return synthesize_right(sample["left"], sample["disparity"])[0]


def pose_fallback(root: str | os.PathLike) -> dict[str, float]:
    """The training split's mean pitch, roll (rad) and tz (m): the ``geometric`` method's prior pose."""
    labels = read_labels(root)
    train = labels[labels["split"] == "train"]
    if train.empty:
        raise StereocalibError(
            f"{root}: no train pairs to take the geometric method's fallback pose from "
            "(its mean pitch, roll and height); use a dataset with a train split"
        )
    return {k: float(train[k].mean()) for k in POSE}


def geometric_prior(pose: dict[str, float]) -> PriorFn:
    """The ``geometric`` prior: the pair's true intrinsics and baseline, ``pose`` (uninformative), the rest NaN."""

    def prior_of(sample: dict[str, Any], left, right) -> tuple[StereoRig, dict[str, float], float | None]:
        truth = sample["rig"]
        return StereoRig(**{k: getattr(truth, k) for k in GIVEN["geometric"]}, **pose), {}, None

    return prior_of


def network_prior(calibrator) -> PriorFn:
    """The ``hybrid`` prior: a :class:`stereocalib.Calibrator`'s prediction, its per-parameter sigma and its
    disparity (``predict`` gets uint8 (H, W, 3) arrays; the prediction is at the images' own resolution)."""

    def prior_of(sample: dict[str, Any], left, right) -> tuple[StereoRig, dict[str, float], float | None]:
        estimate = calibrator.predict(as_uint8(left), as_uint8(right))
        return estimate.rig, dict(estimate.sigma), estimate.disparity

    return prior_of


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _unrefined(prior: StereoRig, prior_sigma: dict[str, float], reason: str) -> RefineResult:
    """The prior as the result, with the diagnostics of a ground fit that did not run."""
    ground = {
        "reliable": False,
        "reason": reason,
        "inlier_ratio": math.nan,
        "residual_m": math.nan,
        "residual_px": math.nan,
    }
    return RefineResult(
        rig=prior,
        sigma={k: prior_sigma.get(k, math.nan) for k in RIG_FIELDS},
        diagnostics={"ground": ground, "valid_fraction": math.nan},
        warnings=[reason],
    )


def evaluate_pair(sample: dict[str, Any], method: str, prior_of: PriorFn, synth_right: bool = False) -> dict:
    """One pair -> its predictions.csv row (truth, prediction and sigma per output, fit diagnostics)."""
    left, right = sample["left"], sample["right"]
    if synth_right:
        right = synth_right_view(sample)
    prior, prior_sigma, network_disparity = prior_of(sample, left, right)
    u_ref, v_ref = (float(x) for x in sample["ref"])
    has_ref = math.isfinite(u_ref) and math.isfinite(v_ref)
    t0 = time.perf_counter()
    try:
        result = refine(left, right, prior, prior_sigma, ref=(u_ref, v_ref) if has_ref else None)
    except StereocalibError as e:  # a prior without positive intrinsics or baseline: nothing to refine with
        result = _unrefined(prior, prior_sigma, str(e))
    seconds = time.perf_counter() - t0
    rig = result.rig

    disparity, source = float(result.diagnostics.get("disparity", math.nan)), "sgbm"
    if has_ref and not math.isfinite(disparity):
        if network_disparity is None:
            disparity, source = rig.ground_disparity(u_ref, v_ref), "ground-plane"
        else:
            disparity, source = network_disparity, "network"
    point = rig.pixel_to_vehicle(u_ref, v_ref, disparity) if math.isfinite(disparity) else (math.nan,) * 3
    pred = {**rig.to_dict(), "disparity": disparity, **{k: float(x) for k, x in zip(POINT, point)}}
    pred.update(dict.fromkeys(NOT_ESTIMATED[method], math.nan))
    target = sample["target"].tolist()
    truth = {**dict(zip(OUTPUTS, target)), **sample["rig"].to_dict()}  # rig fields in float64

    ground = result.diagnostics["ground"]
    meta = sample["meta"]
    row: dict[str, Any] = {
        "id": meta.get("id"),
        "episode": meta.get("episode"),
        "frame": meta.get("frame"),
        "width": int(left.shape[-1]),
        "height": int(left.shape[-2]),
        "ground_reliable": bool(ground["reliable"]),
        "fallback_reason": ground["reason"],
        "inlier_ratio": ground["inlier_ratio"],
        "residual_m": ground["residual_m"],
        "residual_px": ground["residual_px"],
        "valid_fraction": result.diagnostics["valid_fraction"],
        "disparity_source": source if has_ref else "",
        "seconds": seconds,
    }
    row.update({f"true_{k}": truth[k] for k in OUTPUTS})
    row.update({f"pred_{k}": pred[k] for k in OUTPUTS})
    row.update({f"sigma_{k}": result.sigma.get(k, math.nan) for k in RIG_FIELDS})
    return row


def metrics_of(predictions: pd.DataFrame, method: str) -> dict[str, Any]:
    """The metrics.json blocks (docs/design.md section 7) of a method's predictions.csv rows; see the module docstring
    for the None of outputs it was given or did not estimate, and the ``refine`` block of fit statistics."""
    skipped = set(GIVEN[method]) | set(NOT_ESTIMATED[method])
    estimated = [p for p in OUTPUTS if p not in skipped]
    true = {p: predictions[f"true_{p}"].to_numpy(dtype=np.float64) for p in estimated}
    pred = {p: predictions[f"pred_{p}"].to_numpy(dtype=np.float64) for p in estimated}
    metrics = evaluate_predictions(true, pred, predictions["width"].to_numpy(dtype=np.float64), params=estimated)
    for block in PER_PARAM_BLOCKS:
        metrics[block] = {p: metrics[block].get(p) for p in OUTPUTS}
    reliable = predictions["ground_reliable"].to_numpy(dtype=bool)
    reasons = Counter(r.split(" (")[0] for r in predictions.loc[~reliable, "fallback_reason"])
    metrics.update(
        given=list(GIVEN[method]),
        not_estimated=list(NOT_ESTIMATED[method]),
        refine={
            "n_reliable": int(reliable.sum()),
            "n_fallback": int((~reliable).sum()),
            "fallback_reasons": dict(reasons.most_common()),
            "disparity_source": {k: int(v) for k, v in predictions["disparity_source"].value_counts().items()},
            "median_inlier_ratio": _finite_or_none(float(predictions.loc[reliable, "inlier_ratio"].median())),
            "seconds_per_pair": _finite_or_none(float(predictions["seconds"].mean())),
        },
    )
    return metrics


def evaluate_refined(
    data_root: str | os.PathLike,
    method: str,
    prior_of: PriorFn,
    split: str | None = "test",
    synth_right: bool = False,
    limit: int | None = None,
    progress: bool = True,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """Run ``method`` with ``prior_of`` on the first ``limit`` pairs (all if None) of a dataset split (None:
    every pair) -> (metrics.json dict, predictions DataFrame)."""
    if method not in METHODS:
        raise StereocalibError(f"unknown refined method {method!r}; choose one of {', '.join(METHODS)}")
    dataset = SyntheticDataset(data_root, split=split)
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    if n == 0:
        raise StereocalibError(f"{data_root}: no pairs in split {split!r} to evaluate")
    bar = tqdm(range(n), unit="pair", desc=f"evaluate {method}", disable=not progress)
    predictions = pd.DataFrame([evaluate_pair(dataset[i], method, prior_of, synth_right) for i in bar])
    head = {"method": method, "dataset": str(data_root), "split": split if split is not None else "all"}
    info = {
        "preset": dataset.meta.get("preset"),
        "image_size": dataset.meta.get("size"),
        "synth_right": bool(synth_right),
    }
    return {**head, **metrics_of(predictions, method), **info}, predictions


def evaluate_geometric(
    data_root: str | os.PathLike,
    split: str | None = "test",
    synth_right: bool = False,
    limit: int | None = None,
    progress: bool = True,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """The ``geometric`` row: true intrinsics and baseline given, pitch, roll, tz from the ground fit alone."""
    pose = pose_fallback(data_root)
    metrics, predictions = evaluate_refined(
        data_root, "geometric", geometric_prior(pose), split, synth_right, limit, progress
    )
    metrics["fallback_pose"] = {
        "pitch_deg": math.degrees(pose["pitch"]),
        "roll_deg": math.degrees(pose["roll"]),
        "tz": pose["tz"],
        "source": "train-split mean",
    }
    return metrics, predictions


def evaluate_hybrid(
    data_root: str | os.PathLike,
    checkpoint: str | os.PathLike | None,
    split: str | None = "test",
    synth_right: bool = False,
    limit: int | None = None,
    progress: bool = True,
) -> tuple[dict[str, Any], pd.DataFrame]:
    """The ``hybrid`` row: the network prior (a checkpoint or shipped folder; None: the shipped model), refined
    and fused with the pair's geometry."""
    from stereocalib.inference.calibrator import Calibrator

    calibrator = Calibrator.load(checkpoint)
    metrics, predictions = evaluate_refined(
        data_root, "hybrid", network_prior(calibrator), split, synth_right, limit, progress
    )
    metrics.update(
        checkpoint=calibrator.source, backbone=calibrator.config.backbone, uncertainty_source=calibrator.stats.source
    )
    return metrics, predictions
