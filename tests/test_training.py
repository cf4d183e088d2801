"""Trainer: configs, mirror augmentation, BatchNorm re-estimation, an end-to-end run on rendered pairs, resume,
determinism, and `stereocalib evaluate`."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from stereocalib.cli import main
from stereocalib.core.camera import StereoRig
from stereocalib.core.params import OUTPUTS, RIG_FIELDS
from stereocalib.datasets.sample import make_sample
from stereocalib.errors import StereocalibError
from stereocalib.training.checkpoint import expand_compact, load_checkpoint, write_compact
from stereocalib.training.config import TrainConfig
from stereocalib.training.loaders import StereoDataModule, check_split_protocol
from stereocalib.training.module import lr_factor, recompute_batchnorm
from stereocalib.training.trainer import train
from stereocalib.training.transforms import PrepareSample

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "stereocalib" / "assets" / "configs"
METHODS = ("mn-baseline", "mn-cpl-u", "mn-cpl-a", "sn-baseline", "sn-cpl-u", "sn-cpl-a")
SIZE = (64, 32)
RIG = StereoRig(
    fx=50.0, fy=49.0, u0=30.2, v0=17.1, baseline=0.4, tx=1.5, ty=0.3, tz=1.4, pitch=0.06, yaw=0.05, roll=-0.03
)


def quick_config(method: str = "mn-baseline", **changes) -> TrainConfig:
    quick = {"input_size": list(SIZE), "batch_size": 8, "max_epochs": 2, **changes}
    return TrainConfig.load(CONFIGS / f"{method}.yaml").replace(**quick)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A few hundred pairs from the real renderer (driving preset, 64x32, frames protocol)."""
    from stereocalib.synth.writer import write_dataset

    root = tmp_path_factory.mktemp("data") / "driving"
    write_dataset(root, "driving", 480, seed=3, size=SIZE, split="frames", workers=2, antialias=1, progress=False)
    return root


def test_method_configs_load():
    for method in METHODS:
        config = TrainConfig.load(CONFIGS / f"{method}.yaml")
        assert config.method == method
        assert f"{config.arch}-{config.loss}" == method
        assert (config.lr, config.batch_size) == (1e-3, 16)


def test_builtin_configs_resolve_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no configs/ folder here: the name must resolve to the package's own file
    for method in METHODS:
        assert TrainConfig.load(method) == TrainConfig.load(CONFIGS / f"{method}.yaml")
    with pytest.raises(StereocalibError, match="built-in: .*sn-cpl-a"):
        TrainConfig.load("sn-cpl-x")


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("backbone: small\nlerning_rate: 0.1\n")
    with pytest.raises(StereocalibError, match="lerning_rate"):
        TrainConfig.load(bad)
    bad.write_text("loss: cpl-b\n")
    with pytest.raises(StereocalibError, match="loss"):
        TrainConfig.load(bad)
    bad.write_text("batch_size: many\n")
    with pytest.raises(StereocalibError, match="batch_size"):
        TrainConfig.load(bad)


def test_a_config_with_a_base_changes_only_its_own_keys(tmp_path):
    builtin = TrainConfig.load("sn-baseline")
    (tmp_path / "variant.yaml").write_text("base: sn-baseline\nmethod: variant\nlr: 5.0e-4\n")
    (tmp_path / "deeper.yaml").write_text("base: variant.yaml\nhide: 0.25\n")  # a path beside the file
    deeper = TrainConfig.load(tmp_path / "deeper.yaml")
    assert deeper == builtin.replace(method="variant", lr=5e-4, hide=0.25)
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(StereocalibError, match="cycle"):
        TrainConfig.load(tmp_path / "loop.yaml")
    (tmp_path / "missing.yaml").write_text("base: sn-cpl-x\n")
    with pytest.raises(StereocalibError, match="sn-cpl-x: no such config"):
        TrainConfig.load(tmp_path / "missing.yaml")


def test_the_ablation_configs_are_their_base_plus_what_they_name():
    for path in sorted((CONFIGS.parents[3] / "bench" / "ablation").glob("*.yaml")):
        config, text = TrainConfig.load(path), path.read_text()
        assert config.method == path.stem and "base: " in text, path


def right_camera(rig: StereoRig) -> StereoRig:
    """The right camera of a rectified rig as a rig of its own (same intrinsics, at y_cam = -baseline)."""
    t = rig.translation() + rig.rotation() @ np.array([0.0, -rig.baseline, 0.0])
    return rig.replace(tx=t[0], ty=t[1], tz=t[2])


def test_mirror_rig_is_the_mirror_image_of_the_right_camera():
    W = 64
    mirrored = RIG.mirrored(W)
    rng = np.random.default_rng(0)
    points = np.stack([rng.uniform(5, 40, 20), rng.uniform(-5, 5, 20), rng.uniform(-1, 3, 20)], -1)
    for X, Y, Z in points:
        u_r, v_r, _ = right_camera(RIG).vehicle_to_pixel(X, Y, Z)
        u_l, v_l, d = RIG.vehicle_to_pixel(X, Y, Z)
        # The new left image is the flipped old right image; the mirrored point is (X, -Y, Z).
        u_new, v_new, d_new = mirrored.vehicle_to_pixel(X, -Y, Z)
        assert (u_new, v_new, d_new) == pytest.approx((W - 1 - u_r, v_r, d), abs=1e-9)
        # The new right camera sees the flipped old left image.
        u_nr, v_nr, _ = right_camera(mirrored).vehicle_to_pixel(X, -Y, Z)
        assert (u_nr, v_nr) == pytest.approx((W - 1 - u_l, v_l), abs=1e-9)
    assert (mirrored.yaw, mirrored.roll, mirrored.pitch) == pytest.approx((-RIG.yaw, -RIG.roll, RIG.pitch))
    assert mirrored.mirrored(W).to_dict() == pytest.approx(RIG.to_dict())
    flat = RIG.replace(yaw=0.0, roll=0.0)
    assert flat.mirrored(W).ty == pytest.approx(flat.baseline - flat.ty)


def test_mirrored_sample_labels_follow_the_geometry(monkeypatch):
    W, H = SIZE
    left, right = torch.rand(3, H, W), torch.rand(3, H, W)
    disparity = np.full((H, W), np.nan, np.float32)
    disparity[20, 10] = 4.0
    sample = make_sample(left, right, RIG, disparity, u_ref=12.0, v_ref=25.0, d_ref=3.0, meta={"id": "x"})
    monkeypatch.setattr(torch, "rand", lambda *a, **k: torch.zeros(()))  # always mirror
    out = PrepareSample(SIZE, points=3, mirror=True)(sample)
    assert torch.equal(out["left"], right.flip(-1)) and torch.equal(out["right"], left.flip(-1))
    X, Y, Z = (float(sample["target"][OUTPUTS.index(n)]) for n in ("X", "Y", "Z"))
    t = out["target"]
    assert [float(t[OUTPUTS.index(n)]) for n in ("X", "Y", "Z")] == pytest.approx([X, -Y, Z], abs=1e-5)
    assert out["ref"].tolist() == pytest.approx([W - 1 - 12.0 + 3.0, 25.0])
    assert out["size"].tolist() == [W, H]
    # Dense points move the same way: their 3D points are mirrored.
    new_rig = RIG.mirrored(W)
    for u, v, d in out["points"].tolist():
        assert (u, v, d) == pytest.approx((W - 1 - 10 + 4.0, 20.0, 4.0))
        assert np.array(new_rig.pixel_to_vehicle(u, v, d)) == pytest.approx(
            np.array(RIG.pixel_to_vehicle(10, 20, 4.0)) * [1, -1, 1]
        )


def test_batchnorm_statistics_are_recomputed_exactly():
    torch.manual_seed(0)
    data = [torch.randn(4, 3, 5, 5) * 2 + 7 for _ in range(3)]

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.bn = torch.nn.BatchNorm2d(3)

        def forward(self, left, right):
            return self.bn(left)

    net = Net().eval()
    used = recompute_batchnorm(net, [{"left": x, "right": x} for x in data], max_batches=10)
    assert used == 3 and not net.training
    all_x = torch.cat(data)
    torch.testing.assert_close(net.bn.running_mean, all_x.mean((0, 2, 3)))
    batch_vars = torch.stack([x.var((0, 2, 3), unbiased=True) for x in data])
    torch.testing.assert_close(net.bn.running_var, batch_vars.mean(0))
    assert net.bn.momentum == 0.1


def test_learning_rate_schedules():
    assert lr_factor("onecycle", 0, 100) == pytest.approx(1 / 25)
    assert lr_factor("onecycle", 30, 100) == pytest.approx(1.0)
    assert lr_factor("onecycle", 100, 100) == pytest.approx(4e-6)
    assert lr_factor("onecycle", 500, 100) == pytest.approx(4e-6)  # past the end: stays annealed
    rising = [lr_factor("onecycle", s, 100) for s in range(31)]
    falling = [lr_factor("onecycle", s, 100) for s in range(30, 101)]
    assert rising == sorted(rising) and falling == sorted(falling, reverse=True)
    assert (lr_factor("cosine", 0, 10), lr_factor("cosine", 5, 10), lr_factor("cosine", 10, 10)) == pytest.approx(
        (1.0, 0.5, 0.0)
    )


def mean_predictor_error(codec, loader) -> float:
    """The training-mean predictor's validation error: it predicts z = 0 for every standardised output."""
    total = count = 0.0
    for batch in loader:
        z = codec.encode(batch["target"], batch["size"])
        ok = torch.isfinite(z)
        total += float(z.abs()[ok].sum())
        count += float(ok.sum())
    return total / count


def test_end_to_end_training_beats_the_training_mean(dataset, tmp_path):
    run = tmp_path / "run"
    summary = train(quick_config("mn-baseline"), dataset, run, split="frames", progress=False)
    for name in ("best.ckpt", "last.ckpt", "config.yaml", "curves.png"):
        assert (run / name).is_file(), name
    assert list(run.glob("logs/version_0/metrics.csv")) and list(run.glob("tensorboard/version_0/events.*"))
    loaded = load_checkpoint(run / "best.ckpt")
    datamodule = StereoDataModule(dataset, loaded.config)
    baseline = mean_predictor_error(loaded.codec, datamodule.val_dataloader())
    assert summary["val_error"] < 0.95 * baseline, (summary, baseline)

    out = tmp_path / "eval"
    assert (
        main(
            [
                "evaluate",
                "--checkpoint",
                str(run / "best.ckpt"),
                "--data",
                str(dataset),
                "--split",
                "test",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    for name in ("scatter.png", "errors.png", "hfov_accuracy.png", "labels.png", "metrics.md"):
        assert (out / name).stat().st_size > 0, name
    assert "| mn-baseline |" in (out / "metrics.md").read_text()
    for key in ("method", "dataset", "split", "n", "nmae", "nmae_paper", "mae", "median_ae", "hfov_acc", "auc"):
        assert key in metrics, key
    assert metrics["method"] == "mn-baseline" and metrics["split"] == "test"
    assert set(metrics["nmae"]) == set(OUTPUTS) and set(metrics["hfov_acc"]) == {"0", "1", "2", "3", "4", "5"}
    predictions = pd.read_csv(out / "predictions.csv", dtype={"id": str})
    assert len(predictions) == metrics["n"] > 0
    # MAE of pitch is reported in degrees.
    err = (predictions["pred_pitch"] - predictions["true_pitch"]).abs().mean()
    assert metrics["mae"]["pitch"] == pytest.approx(np.degrees(err), rel=1e-6)


def test_resume_continues_from_the_saved_step(dataset, tmp_path):
    run = tmp_path / "run"
    config = quick_config("mn-cpl-a", max_epochs=1, recompute_bn=False)
    first = train(config, dataset, run, progress=False)
    steps = first["global_step"]
    assert steps > 0 and torch.load(run / "last.ckpt", weights_only=False)["global_step"] == steps
    with pytest.raises(StereocalibError, match="--resume"):
        train(config, dataset, run, progress=False)
    second = train(config.replace(max_epochs=2), dataset, run, resume=True, progress=False)
    assert second["global_step"] == 2 * steps
    logs = [pd.read_csv(p) for p in sorted(run.glob("logs/version_*/metrics.csv"))]
    assert len(logs) == 2 and logs[1]["step"].min() >= steps
    # CPL-A weights are logged every epoch and stay away from zero.
    weights = pd.concat(logs).filter(like="cpl_weight/").dropna()
    assert len(weights) == 2 and (weights.to_numpy() > 0.5).all()


def test_a_compact_checkpoint_keeps_what_float16_cannot_hold(tmp_path):
    state = {"big": torch.tensor([7.0e4, 1.0]), "small": torch.tensor([0.1, -2.5]), "count": torch.tensor(3),
             "empty": torch.zeros(0)}  # fmt: skip
    torch.save({"hyper_parameters": {"config": {}}, "state_dict": state, "optimizer_states": []}, tmp_path / "a.ckpt")
    write_compact(tmp_path / "a.ckpt", tmp_path / "a.pt")
    compact = torch.load(tmp_path / "a.pt", weights_only=False)["state_dict"]
    assert compact["big"].dtype == torch.float32 and compact["small"].dtype == torch.float16
    assert compact["count"].dtype == torch.int64 and compact["empty"].dtype == torch.float16
    expand_compact(tmp_path / "a.pt", tmp_path / "b.ckpt")
    back = torch.load(tmp_path / "b.ckpt", weights_only=False)["state_dict"]
    assert {k: v.dtype for k, v in back.items()} == {k: v.dtype for k, v in state.items()}
    torch.testing.assert_close(back["big"], state["big"])
    torch.testing.assert_close(back["small"], state["small"], rtol=1e-3, atol=0)


def test_a_compact_checkpoint_resumes_on_a_fresh_run_folder(dataset, tmp_path):
    run, fresh = tmp_path / "run", tmp_path / "fresh"
    config = quick_config("mn-cpl-a", max_epochs=1, recompute_bn=False)
    steps = train(config, dataset, run, progress=False)["global_step"]
    write_compact(run / "last.ckpt", tmp_path / "resume.pt")
    write_compact(run / "best.ckpt", tmp_path / "best.pt", resumable=False)
    full = torch.load(run / "last.ckpt", weights_only=False)
    compact = torch.load(tmp_path / "resume.pt", weights_only=False)
    # Adam's moments are gone and the weights are float16: well under half of last.ckpt.
    assert (tmp_path / "resume.pt").stat().st_size < 0.45 * (run / "last.ckpt").stat().st_size
    assert compact["optimizer_states"][0]["state"] == {} and compact["lr_schedulers"] == full["lr_schedulers"]
    assert "optimizer_states" not in torch.load(tmp_path / "best.pt", weights_only=False)

    fresh.mkdir()
    (fresh / "config.yaml").write_bytes((run / "config.yaml").read_bytes())
    expand_compact(tmp_path / "resume.pt", fresh / "last.ckpt")
    expanded = torch.load(fresh / "last.ckpt", weights_only=False)["state_dict"]
    for name, weight in full["state_dict"].items():
        assert expanded[name].dtype == weight.dtype
        if weight.is_floating_point():
            torch.testing.assert_close(expanded[name], weight, rtol=1e-3, atol=1e-4)
    expand_compact(tmp_path / "best.pt", fresh / "best.ckpt")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resumed = train(config.replace(max_epochs=2), dataset, fresh, resume=True, progress=False)
    # The callbacks were moved to the fresh folder, so Lightning kept the first epoch's best score.
    assert not [w for w in caught if "dirpath has changed" in str(w.message)]
    assert resumed["global_step"] == 2 * steps
    state = torch.load(fresh / "last.ckpt", weights_only=False)
    assert state["epoch"] == 1
    best, first = (
        next(s for k, s in ckpt["callbacks"].items() if k.startswith("ModelCheckpoint") and s["monitor"])
        for ckpt in (state, full)
    )
    assert Path(best["best_model_path"]).parent == fresh.resolve()
    assert float(best["best_model_score"]) <= float(first["best_model_score"])


def test_training_is_deterministic_on_cpu(dataset, tmp_path):
    config = quick_config("sn-cpl-u", max_epochs=1, recompute_bn=False, batch_size=32)
    states = []
    for name in ("a", "b"):
        train(config, dataset, tmp_path / name, progress=False)
        states.append(load_checkpoint(tmp_path / name / "last.ckpt").model.state_dict())
    for key, value in states[0].items():
        assert torch.equal(value, states[1][key]), key


def test_split_protocol_is_checked(dataset, tmp_path):
    assert check_split_protocol(dataset, None) == "frames"
    with pytest.raises(StereocalibError, match="episodes"):
        check_split_protocol(dataset, "episodes")
    code = main(
        [
            "train",
            "--config",
            str(CONFIGS / "mn-cpl-a.yaml"),
            "--data",
            str(dataset),
            "--out",
            str(tmp_path / "x"),
            "--split",
            "episodes",
            "--quiet",
        ]
    )
    assert code == 2


def test_average_predicts_the_arithmetic_training_mean(dataset, tmp_path):
    """Average-FoV: no optimisation; every prediction is the training-set mean (fx per image width)."""
    from stereocalib.synth.writer import read_labels

    run = tmp_path / "avg"
    summary = train(TrainConfig.load(CONFIGS / "average.yaml"), dataset, run, progress=False)
    assert summary["epochs"] == 0 and (run / "best.ckpt").is_file() and (run / "last.ckpt").is_file()
    labels = read_labels(dataset)
    train_rows = labels[labels["split"] == "train"]
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "--checkpoint", str(run / "best.ckpt"), "--data", str(dataset), "--out", str(out), "--quiet"])
        == 0
    )
    predictions = pd.read_csv(out / "predictions.csv", dtype={"id": str})
    for name in ("fx", "u0", "baseline", "pitch", "tz", "disparity"):
        assert predictions[f"pred_{name}"].to_numpy() == pytest.approx(train_rows[name].mean(), rel=1e-5), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "average"
    # The errors are known (test label - training mean), so metrics.json is checked against hand formulas.
    test_rows = labels[labels["split"] == "test"]
    assert metrics["n"] == len(test_rows) == len(predictions)
    for name in ("fx", "baseline", "tz", "disparity"):
        errors = np.abs(test_rows[name].to_numpy() - train_rows[name].mean())
        assert metrics["mae"][name] == pytest.approx(errors.mean(), rel=1e-4), name
        assert metrics["nmae"][name] == pytest.approx(errors.mean() / np.abs(test_rows[name]).mean(), rel=1e-4), name
    pitch_errors_deg = np.degrees(np.abs(test_rows["pitch"].to_numpy() - train_rows["pitch"].mean()))
    assert metrics["median_ae"]["pitch"] == pytest.approx(np.median(pitch_errors_deg), rel=1e-4)
    width = predictions["width"].to_numpy()

    def hfov(fx):
        return np.degrees(2 * np.arctan(width / (2 * fx)))

    hfov_errors = np.abs(hfov(train_rows["fx"].mean()) - hfov(test_rows["fx"].to_numpy()))
    assert 0 < hfov_errors.min() < 5 < hfov_errors.max()  # the thresholds really separate the pairs
    for t in range(6):
        assert metrics["hfov_acc"][str(t)] == pytest.approx(np.mean(hfov_errors <= t)), t


@pytest.mark.parametrize("method", ["deep-homo", "deep-calib"])
def test_comparison_networks_train_and_use_their_inputs(dataset, tmp_path, method):
    config = quick_config(method, max_epochs=1, recompute_bn=False)
    assert config.method == method
    summary = train(config, dataset, tmp_path / method, progress=False)
    assert summary["global_step"] > 0 and np.isfinite(summary["val_error"])
    model = load_checkpoint(tmp_path / method / "best.ckpt").model
    left, right = torch.rand(2, 3, *SIZE[::-1]), torch.rand(2, 3, *SIZE[::-1])
    changed = model(left, right + 0.3)
    # Deep-Calib sees the left image only; Deep-Homo sees both.
    assert torch.equal(changed, model(left, right)) == (method == "deep-calib")


def test_rig_outputs_train_with_the_baseline_loss_and_evaluate(dataset, tmp_path):
    """The ``rig`` output set leaves out the reference pixel's disparity and 3D point (unpredictable from the
    image); the baseline loss trains on the 11 rig parameters and the one estimator evaluates them."""
    with pytest.raises(StereocalibError, match="has no 3D point"):
        quick_config("sn-cpl-a", outputs="rig")
    config = quick_config("sn-baseline", outputs="rig", max_epochs=3)
    summary = train(config, dataset, tmp_path / "run", split="frames", progress=False)
    loaded = load_checkpoint(tmp_path / "run" / "best.ckpt")
    assert loaded.model.names == RIG_FIELDS
    baseline = mean_predictor_error(loaded.codec, StereoDataModule(dataset, loaded.config).val_dataloader())
    assert summary["val_error"] < 0.95 * baseline, (summary, baseline)
    out = tmp_path / "eval"
    args = ["evaluate", "--checkpoint", str(tmp_path / "run" / "best.ckpt"), "--data", str(dataset)]
    assert main([*args, "--split", "test", "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["nmae"]) == set(RIG_FIELDS) and all(np.isfinite(v) for v in metrics["nmae"].values())


def test_training_with_full_augmentation_runs_and_learns(dataset, tmp_path):
    config = quick_config("sn-cpl-a", augment="full", max_epochs=2)
    summary = train(config, dataset, tmp_path / "run", split="frames", progress=False)
    assert summary["global_step"] > 0 and np.isfinite(summary["val_error"])
    with pytest.raises(StereocalibError, match="augment"):
        quick_config("sn-cpl-a", augment="heavy")
