"""Tests of stereocalib.evaluation.refined: the `geometric` and `hybrid` benchmark rows on a tiny driving dataset.

The dataset is rendered once by the real generator (24 pairs, two episodes of seed 4, 160x80, no supersampling:
~2 s, every pair in the train split). The rigs: pitch 13.2 and -1.0 deg, fx * baseline 57 and 40 px m, road in
view; so the geometric method's fallback pose (the train mean, pitch 6.1 deg) is far from either truth.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from stereocalib import StereoRig
from stereocalib.cli import main
from stereocalib.core.params import OUTPUTS
from stereocalib.errors import StereocalibError
from stereocalib.evaluation.refined import (
    GIVEN,
    NOT_ESTIMATED,
    evaluate_geometric,
    evaluate_refined,
    network_prior,
    pose_fallback,
)
from stereocalib.evaluation.report import write_results
from stereocalib.inference.calibration import Calibration
from stereocalib.refine.stereo import as_uint8
from stereocalib.synth.writer import pair_paths, read_labels, write_dataset

DEG = math.pi / 180.0
REQUIRED = ("method", "dataset", "split", "n", "nmae", "nmae_paper", "mae", "median_ae", "hfov_acc", "auc")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("refined") / "driving"
    write_dataset(root, "driving", 24, seed=4, size=(160, 80), split="episodes", antialias=1, progress=False)
    return root


@pytest.fixture(scope="module")
def geometric(dataset):
    return evaluate_geometric(dataset, split=None, progress=False)


def _errors(predictions: pd.DataFrame, name: str) -> np.ndarray:
    return np.abs(predictions[f"pred_{name}"] - predictions[f"true_{name}"]).to_numpy()


def test_ground_disparity_matches_projection_of_ground_points():
    rig = StereoRig(
        fx=180.0,
        fy=175.0,
        u0=81.0,
        v0=38.0,
        baseline=0.4,
        tx=1.0,
        ty=0.2,
        tz=1.6,
        pitch=4 * DEG,
        yaw=2 * DEG,
        roll=-1.5 * DEG,
    )
    X, Y = np.array([5.0, 12.0, 30.0]), np.array([-2.0, 0.5, 3.0])
    u, v, d = rig.vehicle_to_pixel(X, Y, np.zeros(3))
    assert [rig.ground_disparity(a, b) for a, b in zip(u, v)] == pytest.approx(d, rel=1e-9)
    assert rig.ground_disparity(np.asarray(u), np.asarray(v)) == pytest.approx(d, rel=1e-9)  # vectorised
    assert math.isnan(rig.ground_disparity(80.0, 0.0))  # above the horizon


@pytest.mark.parametrize("synth_right", [False, True])
def test_geometric_recovers_pitch_and_height(dataset, synth_right):
    metrics, predictions = evaluate_geometric(dataset, split=None, synth_right=synth_right, progress=False)
    pitch_deg, tz = _errors(predictions, "pitch") / DEG, _errors(predictions, "tz")
    # measured (rendered / synthesised right view): pitch median 0.34 / 0.12, max 1.25 / 0.66 deg; height
    # median 4.0 / 1.8, max 31 / 9 cm (the -1 deg, fx * b = 40 px m episode is the harder one)
    assert np.median(pitch_deg) < 0.5 and np.median(tz) < 0.06
    assert pitch_deg.max() < 2.0 and tz.max() < 0.5
    assert metrics["median_ae"]["pitch"] == pytest.approx(np.median(pitch_deg))
    assert metrics["mae"]["pitch"] == pytest.approx(pitch_deg.mean())
    assert metrics["median_ae"]["tz"] == pytest.approx(np.median(tz))
    assert metrics["refine"]["n_fallback"] == 0 and metrics["synth_right"] is synth_right
    # The fallback pose (the training mean) is far worse: the fit did the work.
    fallback = pose_fallback(dataset)
    assert np.median(np.abs(fallback["pitch"] - predictions["true_pitch"])) / DEG > 10 * np.median(pitch_deg)


def test_geometric_reports_given_and_unestimated_as_none(geometric, dataset):
    metrics, predictions = geometric
    for p in GIVEN["geometric"] + NOT_ESTIMATED["geometric"]:
        assert all(metrics[block][p] is None for block in ("n_valid", "nmae", "nmae_paper", "mae", "median_ae")), p
    assert metrics["hfov_acc"] == dict.fromkeys("012345") and all(v is None for v in metrics["auc"].values())
    for p in ("pitch", "roll", "tz", "disparity", "Z"):
        assert metrics["mae"][p] is not None and metrics["n_valid"][p] == 24, p
    assert list(metrics["mae"]) == list(OUTPUTS)
    assert metrics["given"] == ["fx", "fy", "u0", "v0", "baseline"]
    # Given values are the truth; unestimated ones are empty; X, Y need tx, ty and yaw.
    np.testing.assert_array_equal(predictions["pred_fx"], predictions["true_fx"])
    assert predictions[[f"pred_{p}" for p in NOT_ESTIMATED["geometric"]]].isna().all().all()
    # Z of the reference point from the measured disparity and the fitted pose, to a few cm.
    assert metrics["median_ae"]["Z"] < 0.15


def test_write_results_round_trip(geometric, tmp_path):
    metrics, predictions = geometric
    path = write_results(tmp_path / "cell", metrics, predictions)
    data = json.loads(path.read_text())
    assert all(k in data for k in REQUIRED)
    assert (data["method"], data["split"], data["n"]) == ("geometric", "all", 24)
    assert set(data["hfov_acc"]) == set("012345") and set(data["auc"]) == {"1", "5", "10"}
    csv = pd.read_csv(tmp_path / "cell" / "predictions.csv", dtype={"id": str})
    assert len(csv) == 24 and csv["id"].tolist() == read_labels(metrics["dataset"])["id"].tolist()
    err = np.degrees(np.abs(csv["pred_pitch"] - csv["true_pitch"]))
    assert data["median_ae"]["pitch"] == pytest.approx(float(np.median(err)), rel=1e-9)
    assert not list((tmp_path / "cell").glob(".*.tmp"))


def test_textureless_pair_falls_back_and_is_counted(dataset, tmp_path):
    root = tmp_path / "degenerate"
    shutil.copytree(dataset, root)
    paths = pair_paths(root, "000003")
    grey = np.full((80, 160, 3), 128, dtype=np.uint8)
    for kind in ("left", "right"):
        Image.fromarray(grey).save(paths[kind])
    metrics, predictions = evaluate_geometric(root, split=None, progress=False)
    assert metrics["n"] == 24 and metrics["refine"]["n_fallback"] == 1
    assert sum(metrics["refine"]["fallback_reasons"].values()) == 1
    row = predictions.set_index("id").loc["000003"]
    assert not row["ground_reliable"] and "too few valid disparities" in row["fallback_reason"]
    fallback = pose_fallback(root)
    assert (row["pred_pitch"], row["pred_roll"], row["pred_tz"]) == (
        fallback["pitch"],
        fallback["roll"],
        fallback["tz"],
    )
    assert row["disparity_source"] == "ground-plane" and math.isfinite(row["pred_disparity"])
    assert all(metrics["mae"][p] is not None for p in ("pitch", "tz", "disparity", "Z"))


class _ShiftedCalibrator:
    """A stand-in network: the truth shifted by known offsets, with known uncertainties. Intrinsics and baseline
    are exact (a wrong fx scales the fitted height: +3 % fx gave +9 cm here)."""

    SHIFT = {"ty": 0.1, "pitch": 1.5 * DEG, "tz": 0.25, "yaw": 0.5 * DEG}
    SIGMA = {"fx": 5.0, "pitch": 1.0 * DEG, "roll": 1.0 * DEG, "tz": 0.2, "yaw": 1.0 * DEG}

    def __init__(self, truth: dict[str, StereoRig]) -> None:
        self.truth = truth
        self.calls = []

    def predict(self, left, right) -> Calibration:
        key = int(np.asarray(left, dtype=np.int64).sum())
        self.calls.append(key)
        rig = self.truth[key]
        shifted = {k: getattr(rig, k) + self.SHIFT.get(k, 0.0) for k in rig.to_dict()}
        size = (left.shape[1], left.shape[0])
        return Calibration(StereoRig(**shifted), sigma=dict(self.SIGMA), image_size=size, disparity=7.0)


def test_hybrid_fuses_network_prior_with_geometry(dataset):
    from stereocalib.datasets.synthetic import SyntheticDataset

    samples = SyntheticDataset(dataset)
    truth = {int(as_uint8(s["left"]).sum()): s["rig"] for s in samples}
    calibrator = _ShiftedCalibrator(truth)
    metrics, predictions = evaluate_refined(dataset, "hybrid", network_prior(calibrator), split=None, progress=False)
    assert len(calibrator.calls) == 24 and metrics["given"] == [] and metrics["not_estimated"] == []
    assert all(metrics["mae"][p] is not None for p in OUTPUTS)
    assert metrics["mae"]["fx"] == 0.0 and metrics["hfov_acc"]["0"] == 1.0
    # Unobservable from the ground plane, so kept from the network (angles in degrees in metrics.json).
    assert metrics["mae"]["yaw"] == pytest.approx(0.5) and metrics["mae"]["ty"] == pytest.approx(0.1)
    # The ground fit (sigma ~0.2-0.3 deg) outweighs the network's 1 deg: the 1.5 deg shift mostly goes away,
    # and the fused value lies between the network's and the truth.
    pitch_err = (predictions["pred_pitch"] - predictions["true_pitch"]).to_numpy() / DEG
    assert np.median(np.abs(pitch_err)) < 0.4 and pitch_err.max() < 1.5
    assert np.median(_errors(predictions, "tz")) < 0.06
    assert (predictions["sigma_pitch"] < 1.0 * DEG).all()
    # The disparity proxy is SGBM's where the reference pixel has a match (about 2/3 of the pairs at 160x80),
    # else the network's; X, Y, Z follow from it and the fused rig.
    source = predictions["disparity_source"]
    assert set(source) == {"sgbm", "network"} and source.eq("sgbm").mean() > 0.5
    assert (predictions.loc[source == "network", "pred_disparity"] == 7.0).all()
    assert np.median(_errors(predictions[source == "sgbm"], "disparity")) < 1.0
    assert np.median(_errors(predictions[source == "sgbm"], "Z")) < 0.15
    assert metrics["refine"]["disparity_source"] == source.value_counts().to_dict()


def test_unknown_method_and_empty_split(dataset):
    with pytest.raises(StereocalibError, match="unknown refined method"):
        evaluate_refined(dataset, "magic", None, split=None)
    with pytest.raises(StereocalibError, match="no pairs in split 'test'"):
        evaluate_geometric(dataset, split="test")  # two train episodes only


def test_evaluate_geometric_and_hybrid_from_the_command_line(dataset, tmp_path, capsys):
    out = tmp_path / "o"
    args = ["evaluate", "--method", "geometric", "--data", str(dataset), "--split", "all", "--out", str(out)]
    assert main(args + ["--limit", "3", "--synth-right", "--quiet"]) == 0
    data = json.loads((out / "metrics.json").read_text())
    assert (data["method"], data["split"], data["n"], data["synth_right"]) == ("geometric", "all", 3, True)
    assert "pitch median" in capsys.readouterr().out
    bad = ["evaluate", "--method", "geometric", "--dataset", "kitti-odometry", "--root", str(tmp_path)]
    assert main(bad + ["--out", str(tmp_path / "k")]) == 2
    assert "synthetic data only" in capsys.readouterr().err


@pytest.fixture(scope="module")
def average_checkpoint(dataset, tmp_path_factory):
    """A checkpoint of an MN network whose every head outputs 0, i.e. the training mean of every output (its
    target codec fitted on the dataset): the Average-FoV predictor in the network's clothes."""
    import torch

    from stereocalib.datasets.synthetic import SyntheticDataset
    from stereocalib.training.checkpoint import build_model
    from stereocalib.training.config import TrainConfig

    config = TrainConfig(input_size=[64, 32])
    model = build_model(config, pretrained=False)
    samples = list(SyntheticDataset(dataset))
    sizes = torch.tensor([[s["left"].shape[-1], s["left"].shape[-2]] for s in samples], dtype=torch.float64)
    model.codec.fit(torch.stack([s["target"] for s in samples]), sizes)
    with torch.no_grad():
        for head in model.heads:
            head.mlp[-1].weight.zero_()
            head.mlp[-1].bias.zero_()
    path = tmp_path_factory.mktemp("ckpt") / "average.ckpt"
    torch.save(
        {
            "hyper_parameters": {"config": config.to_dict()},
            "state_dict": {"model." + k: v for k, v in model.state_dict().items()},
        },
        path,
    )
    return path


def test_hybrid_end_to_end_with_checkpoint(dataset, average_checkpoint, tmp_path):
    from stereocalib.evaluation.refined import evaluate_hybrid

    metrics, predictions = evaluate_hybrid(dataset, average_checkpoint, split=None, progress=False)
    p = predictions
    assert np.allclose(p["pred_fy"], p["pred_fy"][0]) and abs(p["pred_fy"][0] - p["true_fy"][0]) > 10  # the mean
    # The ground plane fixes the horizon row v_h = v0 - fy tan(pitch) (true values); read with the network's
    # v0 and fy it implies pitch = atan((v0 - v_h) / fy): geometry measures the horizon, the intrinsics it
    # inherits. The fused pitch lies between that and the network's (the train mean), nearer the one with the
    # smaller sigma; the network's fy uncertainty makes the implied pitch uncertain by sin(p) cos(p) sigma_fy / fy,
    # so it wins on the level episode (true pitch -1 deg) but not fully on the 13 deg one.
    horizon = p["true_v0"] - p["true_fy"] * np.tan(p["true_pitch"])
    implied = np.arctan((p["pred_v0"] - horizon) / p["pred_fy"]).to_numpy() / DEG
    network = pose_fallback(dataset)["pitch"] / DEG
    fused = p["pred_pitch"].to_numpy() / DEG
    slack = 1.0  # deg: the fit's own error (measured: median 0.3 deg from the formula with exact intrinsics)
    inside = (fused >= np.minimum(implied, network) - slack) & (fused <= np.maximum(implied, network) + slack)
    assert inside.mean() > 0.9
    level = (p["episode"] == 1).to_numpy()
    assert np.median(np.abs(fused - implied)[level]) < 0.6
    assert np.median(np.abs(fused - network)[level]) > 3.0
    assert metrics["checkpoint"] == str(average_checkpoint) and metrics["backbone"] == "small"
    assert all(metrics["mae"][p] is not None for p in OUTPUTS) and metrics["given"] == []
    assert metrics["refine"]["n_reliable"] + metrics["refine"]["n_fallback"] == 24
    write_results(tmp_path, metrics, predictions)
    assert json.loads((tmp_path / "metrics.json").read_text())["method"] == "hybrid"


def test_refine_adds_prior_intrinsic_uncertainty_to_the_ground_fit(dataset):
    # refine's ground fit measures the horizon row and the height in baselines: an uncertain prior v0 or baseline
    # makes the geometric pitch or height uncertain too, which the fusion must know (else a network's baseline
    # error passes straight into the fused height).
    from stereocalib.datasets.synthetic import SyntheticDataset
    from stereocalib.refine import refine

    sample = SyntheticDataset(dataset)[0]
    rig = sample["rig"]
    plain = refine(sample["left"], sample["right"], rig, {"pitch": 0.1, "tz": 1.0})
    uncertain = refine(
        sample["left"], sample["right"], rig, {"pitch": 0.1, "tz": 1.0, "v0": 2.0, "baseline": 0.1 * rig.baseline}
    )
    g = plain.diagnostics["ground"]
    p, tz = g["pitch"], g["tz"]
    added_pitch = math.cos(p) ** 2 * 2.0 / rig.fy

    def fused(prior_sigma: float, geometric_sigma: float) -> float:
        return (prior_sigma**-2 + geometric_sigma**-2) ** -0.5

    from stereocalib.refine.ground import road_sigma  # what a real road adds to the reported sigma, after fusing

    def reported(name: str, value: float) -> float:
        return road_sigma({name: value})[name]

    assert plain.sigma["tz"] == pytest.approx(reported("tz", fused(1.0, g["sigma"]["tz"])), rel=1e-9)
    # With an uncertain baseline, height and baseline are re-estimated jointly from their ratio (fuse_scale).
    from stereocalib.refine.refiner import fuse_scale

    scale = fuse_scale(tz, g["sigma"]["tz"], rig, {"tz": 1.0, "baseline": 0.1 * rig.baseline})
    assert uncertain.sigma["tz"] == pytest.approx(reported("tz", scale["sigma_tz"]), rel=1e-9)
    assert uncertain.rig.baseline == pytest.approx(scale["baseline"], rel=1e-9)
    fused_pitch = fused(0.1, math.hypot(g["sigma"]["pitch"], added_pitch))
    assert uncertain.sigma["pitch"] == pytest.approx(reported("pitch", fused_pitch), rel=1e-9)
