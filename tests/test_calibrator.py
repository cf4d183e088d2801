"""Calibrator: inputs, the mapping to the caller's resolution, mirror averaging, uncertainty, sequence fusion."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import stereocalib.inference.calibrator as calibrator_module
from stereocalib.core.camera import StereoRig
from stereocalib.core.images import as_rgb, resize
from stereocalib.core.params import RIG_FIELDS
from stereocalib.datasets.sample import target_vector
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibrator import NO_SHIPPED_MODEL, Calibrator
from stereocalib.inference.uncertainty import GAUSSIAN_SIGMA_PER_MAE, fuse_frames, measure, real_sigma
from stereocalib.training.config import TrainConfig
from stereocalib.training.module import CalibrationModule

INPUT_SIZE = (64, 32)


def make_checkpoint(path: Path, input_size: tuple[int, int] = INPUT_SIZE, seed: int = 0) -> Path:
    """A tiny random-init model (``small`` backbone) saved in the training checkpoint format (Lightning's keys).

    Its target statistics are fitted on plausible driving rigs at 640x360, so its outputs decode to sane values.
    """
    torch.manual_seed(seed)
    module = CalibrationModule(TrainConfig(backbone="small", input_size=list(input_size)).to_dict())
    rng = np.random.default_rng(seed)
    rigs = [
        StereoRig(
            fx=rng.uniform(500, 1000),
            fy=rng.uniform(500, 1000),
            u0=rng.uniform(300, 340),
            v0=rng.uniform(160, 200),
            baseline=rng.uniform(0.2, 0.6),
            tx=rng.uniform(1.0, 2.0),
            ty=rng.uniform(-0.3, 0.3),
            tz=rng.uniform(1.2, 1.8),
            pitch=rng.normal(0, 0.03),
            yaw=rng.normal(0, 0.01),
            roll=rng.normal(0, 0.01),
        )
        for _ in range(64)
    ]
    targets = torch.stack([target_vector(r, 320.0, 300.0, rng.uniform(5, 40)) for r in rigs])
    module.model.codec.fit(targets, torch.tensor([[640.0, 360.0]]).expand(len(rigs), 2))
    torch.save(
        {"hyper_parameters": dict(module.hparams), "state_dict": module.state_dict(), "epoch": 0, "global_step": 0},
        path,
    )
    return path


def street_pair(width: int, height: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A textured image and a copy shifted 3 px left (a rectified pair with constant disparity)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (height, width + 3, 3), dtype=np.uint8)
    return np.ascontiguousarray(base[:, 3:]), np.ascontiguousarray(base[:, :-3])


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    return make_checkpoint(tmp_path_factory.mktemp("model") / "tiny.ckpt")


@pytest.fixture(scope="module")
def cal(tiny_checkpoint) -> Calibrator:
    return Calibrator.load(tiny_checkpoint)


def test_load_without_shipped_model_is_a_one_line_error(monkeypatch, tmp_path):
    monkeypatch.setattr(calibrator_module, "SHIPPED_DIR", tmp_path)
    with pytest.raises(StereocalibError) as e:
        Calibrator.load()
    assert str(e.value) == NO_SHIPPED_MODEL


def test_load_rejects_a_file_that_is_not_a_checkpoint(tmp_path):
    bad = tmp_path / "model.ckpt"
    bad.write_text("not a checkpoint")
    with pytest.raises(StereocalibError, match="model.ckpt"):
        Calibrator.load(bad)
    with pytest.raises(StereocalibError, match="not a shipped model"):
        Calibrator.load(tmp_path)


def test_paths_arrays_and_pil_images_give_the_same_rig(cal, tmp_path):
    left, right = street_pair(90, 60)
    Image.fromarray(left).save(tmp_path / "l.png")
    Image.fromarray(right).save(tmp_path / "r.png")
    a = cal.predict(tmp_path / "l.png", str(tmp_path / "r.png"))
    b = cal.predict(left, right)
    c = cal.predict(Image.fromarray(left), Image.fromarray(right))
    d = cal.predict(left.astype(np.float32) / 255.0, right.astype(np.float64) / 255.0)
    for other in (b, c, d):
        assert other.rig.to_dict() == pytest.approx(a.rig.to_dict(), rel=1e-6)
        assert other.sigma == pytest.approx(a.sigma, rel=1e-6)


def test_grayscale_and_rgba_are_converted(cal):
    left, right = street_pair(80, 48)
    grey_l, grey_r = left[..., 0], right[..., 0]
    as_rgb_rig = cal.predict(np.repeat(grey_l[..., None], 3, 2), np.repeat(grey_r[..., None], 3, 2))
    assert cal.predict(grey_l, grey_r).rig.to_dict() == pytest.approx(as_rgb_rig.rig.to_dict(), rel=1e-9)
    assert cal.predict(Image.fromarray(grey_l), Image.fromarray(grey_r)).rig.to_dict() == pytest.approx(
        as_rgb_rig.rig.to_dict(), rel=1e-9
    )
    alpha = np.full(left.shape[:2] + (1,), 7, np.uint8)
    rgba = cal.predict(np.concatenate([left, alpha], 2), np.concatenate([right, alpha], 2))
    assert rgba.rig.to_dict() == pytest.approx(cal.predict(left, right).rig.to_dict(), rel=1e-9)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((40, 50, 2), np.uint8), "not an image"),
        (np.full((40, 50, 3), 300.0), "uint8 or float in"),
        ([[1, 2]], "expected a file path"),
    ],
)
def test_unusable_arrays_are_errors(bad, message):
    with pytest.raises(StereocalibError, match=message):
        as_rgb(bad, "left image")


def test_size_mismatch_and_tiny_images_are_errors(cal):
    left, right = street_pair(80, 48)
    with pytest.raises(StereocalibError, match="differ in size"):
        cal.predict(left, right[:, :-1])
    with pytest.raises(StereocalibError, match="too small"):
        cal.predict(left[:20], right[:20])


def test_outputs_are_in_the_callers_pixels(tiny_checkpoint):
    """fx = exp(q) w and u0 = q w - 0.5 (targets.py) for the centred crop of the network's aspect ratio (w x h),
    shifted back to the whole image, whatever the network input size."""
    plain = Calibrator.load(tiny_checkpoint, tta=False)
    left, right = street_pair(150, 100)  # not the network's 2:1 aspect ratio: cropped to 150x75, not squashed
    x0, y0, w, h = plain.crop_box((150, 100))
    assert (x0, y0, w, h) == (0, 12, 150, 75)
    result = plain.predict(left, right)
    rig = result.rig
    net = [
        resize(torch.tensor(x[y0 : y0 + h]).permute(2, 0, 1).float() / 255.0, INPUT_SIZE)[None] for x in (left, right)
    ]
    with torch.no_grad():
        z = plain.model(*net)[0]
    codec = plain.model.codec
    q = {n: float(z[i] * codec.std[i] + codec.mean[i]) for i, n in enumerate(codec.names)}
    assert rig.fx == pytest.approx(math.exp(q["fx"]) * w, rel=1e-5)
    assert rig.fy == pytest.approx(math.exp(q["fy"]) * h, rel=1e-5)
    assert rig.u0 == pytest.approx(q["u0"] * w - 0.5 + x0, rel=1e-5)
    assert rig.v0 == pytest.approx(q["v0"] * h - 0.5 + y0, rel=1e-5)
    assert result.disparity == pytest.approx(math.exp(q["disparity"]) * w, rel=1e-5)
    assert rig.baseline == pytest.approx(q["baseline"], rel=1e-5)
    assert result.image_size == (150, 100)
    assert result.hfov_deg == pytest.approx(math.degrees(2 * math.atan(150 / (2 * rig.fx))))
    assert all(v == 0.0 for v in result.diagnostics["uncertainty_parts"]["mirror"].values())
    assert plain.crop_box((1241, 376)) == (244, 0, 752, 376)  # KITTI: a centred 2:1 window


def test_mirror_averaging_is_mirror_equivariant(cal):
    """The estimate averages a pair and its mirror, so the mirrored pair's estimate is the mirrored rig."""
    left, right = street_pair(96, 64, seed=3)
    rig = cal.predict(left, right)
    mirrored = cal.predict(right[:, ::-1].copy(), left[:, ::-1].copy())
    back = mirrored.rig.mirrored(96)
    assert back.to_dict() == pytest.approx(rig.rig.to_dict(), rel=1e-5, abs=1e-6)
    assert mirrored.diagnostics["uncertainty_parts"]["mirror"]["fx"] == pytest.approx(
        rig.diagnostics["uncertainty_parts"]["mirror"]["fx"], rel=1e-4, abs=1e-6
    )
    assert rig.diagnostics["uncertainty_parts"]["mirror"]["u0"] > 0  # a random network is not mirror-symmetric


def test_uncertainty_combines_validation_scale_and_mirror_disagreement(cal):
    rig = cal.predict(*street_pair(120, 60, seed=5))
    parts, sigma = rig.diagnostics["uncertainty_parts"], rig.sigma
    codec = cal.model.codec
    # Without validation statistics the scale is the training labels' spread (scale-free std).
    assert parts["validation"]["fx"] == pytest.approx(rig.rig.fx * math.sinh(float(codec.std[codec.index("fx")])))
    assert parts["validation"]["u0"] == pytest.approx(float(codec.std[codec.index("u0")]) * 120, rel=1e-6)
    assert parts["validation"]["pitch"] == pytest.approx(float(codec.std[codec.index("pitch")]))
    for name in RIG_FIELDS:  # no domain term measured; a noise pair is no road view: its baseline, tz widened 2x
        v, d, m = parts["validation"][name], parts["domain"][name], parts["mirror"][name]
        assert sigma[name] == pytest.approx(math.sqrt(v * v + d * d + m * m))
        assert d == 0.0 or name in rig.diagnostics.get("uncertainty_widened", {})
    assert "training-label spread" in rig.diagnostics["uncertainty_source"]


def test_real_sigma_conversions():
    assert real_sigma("fx", 0.1, 800.0, (1000, 500)) == pytest.approx(800.0 * math.sinh(0.1))
    assert real_sigma("v0", 0.02, 250.0, (1000, 500)) == pytest.approx(10.0)
    assert real_sigma("baseline", 0.03, 0.5, (1000, 500)) == pytest.approx(0.03)


def test_measure_gives_gaussian_sigma_and_within_drive_correlation():
    rng = np.random.default_rng(0)
    episodes = np.repeat(np.arange(400), 5)
    shared, noise = rng.normal(0, 1, 400)[episodes], rng.normal(0, 1, 2000)
    errors = np.stack([shared + noise, rng.normal(0, 2, 2000)], 1)
    sigma, rho = measure(errors, episodes, ("fx", "pitch"))
    assert sigma["fx"] == pytest.approx(math.sqrt(2.0), rel=0.05)  # Gaussian of std sqrt(2): MAE * sqrt(pi/2)
    assert sigma["pitch"] == pytest.approx(2.0, rel=0.05)
    assert rho["fx"] == pytest.approx(0.5, abs=0.07)
    assert rho["pitch"] == pytest.approx(0.0, abs=0.05)
    assert GAUSSIAN_SIGMA_PER_MAE == pytest.approx(1.2533, abs=1e-4)


def test_fuse_frames_formula():
    # Independent errors (rho 0), consistent frames: the inverse-variance sigma.
    values, sigma = fuse_frames(
        [{"fx": 10.0}, {"fx": 10.0}], [{"fx": 0.5}, {"fx": 0.5}], [{"fx": 0.5}] * 2, {"fx": 0.0}
    )
    assert values["fx"] == 10.0 and sigma["fx"] == pytest.approx(0.5 / math.sqrt(2))
    # Frames disagreeing more than their sigmas say: widened to the scatter of the mean (Birge ratio).
    values, sigma = fuse_frames([{"fx": 0.0}, {"fx": 2.0}], [{"fx": 0.5}, {"fx": 0.5}], [{"fx": 0.5}] * 2, {"fx": 0.0})
    assert values["fx"] == pytest.approx(1.0) and sigma["fx"] == pytest.approx(1.0)
    # Fully correlated validation errors (0.4) do not average away; the independent rest (0.3) does.
    _, sigma = fuse_frames([{"fx": 10.0}] * 4, [{"fx": 0.5}] * 4, [{"fx": 0.4}] * 4, {})
    assert sigma["fx"] == pytest.approx(math.hypot(0.4, 0.3 / 2))
    # Partly correlated (rho 0.5), equal frames: rho v^2 + ((1 - rho) v^2 + m^2) / N.
    _, sigma = fuse_frames([{"fx": 10.0}] * 4, [{"fx": 0.5}] * 4, [{"fx": 0.4}] * 4, {"fx": 0.5})
    assert sigma["fx"] == pytest.approx(math.sqrt(0.5 * 0.16 + (0.5 * 0.16 + 0.09) / 4))


def test_predict_sequence_fuses_and_skips_bad_frames(cal, tmp_path):
    left, right = street_pair(100, 50, seed=1)
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG not really")
    other_l, other_r = street_pair(120, 50, seed=2)
    errors = []
    pairs = [("a", left, right), ("b", broken, broken), ("c", left, right), ("d", other_l, other_r), ("e", left, right)]
    fused, frames = cal.predict_sequence(pairs, progress=False, on_error=lambda n, m: errors.append(n))
    assert [f.name for f in frames] == ["a", "b", "c", "d", "e"]
    assert errors == ["b", "d"] and frames[1].calibration is None and "broken.png" in frames[1].error
    assert "first usable frame is 100x50" in frames[3].error
    single = frames[0].calibration
    assert fused.diagnostics["frames"] == 3 and fused.image_size == (100, 50)
    assert fused.rig.to_dict() == pytest.approx(single.rig.to_dict(), rel=1e-9)
    # No measured correlation -> the validation part does not shrink; the mirror part does (by sqrt(3)).
    parts = single.diagnostics["uncertainty_parts"]
    expected = math.hypot(parts["validation"]["u0"], parts["mirror"]["u0"] / math.sqrt(3))
    assert fused.sigma["u0"] == pytest.approx(expected, rel=1e-6)
    assert fused.sigma["u0"] < single.sigma["u0"]


def test_predict_sequence_with_no_usable_frame_is_an_error(cal, tmp_path):
    missing = tmp_path / "gone.png"
    with pytest.raises(StereocalibError, match="none of the 2 frames"):
        cal.predict_sequence([(missing, missing), (missing, missing)], progress=False)
    with pytest.raises(StereocalibError, match="no frames"):
        cal.predict_sequence([], progress=False)


def test_domain_term_adds_in_quadrature_and_does_not_average_away(tiny_checkpoint):
    """A real-image (domain) sigma joins the validation and mirror parts in quadrature; fusing frames of one rig
    shrinks the other parts but keeps the domain part whole (it is the same bias in every frame)."""
    cal = Calibrator.load(tiny_checkpoint)
    cal.stats.domain = {"fx": 0.3, "baseline": 0.2}
    left, right = street_pair(120, 60, seed=5)
    result = cal.predict(left, right)
    parts = result.diagnostics["uncertainty_parts"]
    assert parts["domain"]["fx"] == pytest.approx(result.rig.fx * math.sinh(0.3), rel=1e-6)
    assert parts["domain"]["u0"] == 0.0
    for name in ("fx", "u0", "baseline"):
        expected = math.sqrt(parts["validation"][name] ** 2 + parts["domain"][name] ** 2 + parts["mirror"][name] ** 2)
        assert result.sigma[name] == pytest.approx(expected, rel=1e-9)
    fused = cal.fuse([result] * 4)
    assert fused.sigma["fx"] >= parts["domain"]["fx"] and fused.sigma["fx"] < result.sigma["fx"] + 1e-9


def test_api_conveniences_torch_tensors_bgr_device_and_hub(tmp_path):
    from stereocalib.assets import example_files
    from stereocalib.core.images import read_rgb

    files = example_files()
    left, right = read_rgb(files["left"]), read_rgb(files["right"])
    cal = Calibrator.load(tta=False)
    reference = cal.predict(left, right).rig.to_dict()
    tensors = [torch.from_numpy(x.copy()).permute(2, 0, 1).float() / 255.0 for x in (left, right)]
    assert cal.predict(*tensors).rig.to_dict() == pytest.approx(reference, rel=1e-9)
    bgr = cal.predict(left[..., ::-1].copy(), right[..., ::-1].copy(), bgr=True)
    assert bgr.rig.to_dict() == pytest.approx(reference, rel=1e-9)
    batch = cal.predict_batch([(left, right), (files["left"], files["right"])])
    assert [b.rig.to_dict() for b in batch] == [pytest.approx(reference, rel=1e-5)] * 2
    if not torch.cuda.is_available():
        with pytest.raises(StereocalibError, match="no CUDA GPU"):
            Calibrator.load(device="cuda")
    hub = torch.hub.load(str(Path(__file__).resolve().parents[1]), "calibrator", source="local", tta=False)
    assert hub.predict(left, right).rig.to_dict() == pytest.approx(reference, rel=1e-9)


def test_focal_length_interval_is_log_normal_and_positive():
    from stereocalib.inference.calibration import Calibration

    rig = StereoRig(fx=389.0, fy=400.0, u0=224.0, v0=112.0, baseline=0.4)
    wide = Calibration(rig, sigma={"fx": 389.0 * math.sinh(1.1), "u0": 5.0, "baseline": 0.1}, image_size=(448, 224))
    lo, hi = wide.interval("fx")
    assert lo == pytest.approx(389.0 * math.exp(-1.1)) and hi == pytest.approx(389.0 * math.exp(1.1)) and lo > 0
    assert wide.interval("u0") == (219.0, 229.0) and wide.interval("baseline") == pytest.approx((0.3, 0.5))
    assert wide.to_json()["uncertainty_interval"]["fx"] == pytest.approx([lo, hi])
