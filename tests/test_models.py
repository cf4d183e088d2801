"""Networks, backbones (pretrained weights, 6-channel adaptation) and the scale-free target codec."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import OUTPUTS, PAPER_PARAMS, POINT
from stereocalib.datasets.sample import target_vector
from stereocalib.errors import StereocalibError
from stereocalib.models import BACKBONES, CalibrationNet, TargetCodec, build_backbone
from stereocalib.models.backbones import adapt_first_conv

RIG = StereoRig(
    fx=120.0, fy=118.0, u0=61.3, v0=33.2, baseline=0.42, tx=1.6, ty=0.2, tz=1.35, pitch=0.04, yaw=-0.02, roll=0.01
)


@pytest.mark.parametrize("name", list(BACKBONES))
def test_every_backbone_builds_mn_and_sn(name):
    torch.manual_seed(0)
    left, right = torch.rand(2, 3, 112, 224), torch.rand(2, 3, 112, 224)
    for arch in ("mn", "sn"):
        model = CalibrationNet(arch, name).eval()
        with torch.no_grad():
            z = model(left, right)
        assert z.shape == (2, len(OUTPUTS)) and torch.isfinite(z).all()
        assert len(model.heads) == len(OUTPUTS)
        assert model.backbones[0].net is not None and len(model.backbones) == (2 if arch == "mn" else 1)


def test_head_is_dense_120_84_1_and_mn_sharing():
    model = CalibrationNet("mn", "small", shared=True, outputs=PAPER_PARAMS + POINT)
    assert len(model.backbones) == 1 and model.names == PAPER_PARAMS + POINT
    linear = [m for m in model.heads[0].modules() if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linear] == [120, 84, 1]
    assert linear[0].in_features == 2 * model.backbones[0].features
    # Siamese: swapping the images swaps the two feature halves.
    model.eval()
    a, b = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    fa, fb = model.features(a, b), model.features(b, a)
    half = fa.shape[1] // 2
    assert torch.allclose(fa[:, :half], fb[:, half:], atol=1e-6)


def test_first_conv_adaptation_for_stacked_images():
    conv = torch.nn.Conv2d(3, 8, 3, padding=1)
    six = adapt_first_conv(conv, 6)
    x = torch.rand(2, 3, 10, 12)
    assert six.in_channels == 6
    assert torch.allclose(six(torch.cat([x, x], 1)), conv(x), atol=1e-6)
    with pytest.raises(ValueError):
        adapt_first_conv(conv, 4)


def _imagenet_top1(backbone, image: np.ndarray) -> int:
    x = torch.from_numpy(image).permute(2, 0, 1).float()[None] / 255.0
    x = F.interpolate(x, size=(224, 224), mode="bilinear", antialias=True)
    with torch.no_grad():
        return int(backbone(x).argmax())


def test_efficientnet_lite0_has_real_imagenet_weights():
    """The packaged weights classify scikit-image's cat (ImageNet 285 'Egyptian cat') and coffee (967)."""
    skdata = pytest.importorskip("skimage.data")
    from stereocalib.models.backbones import efficientnet_lite0_state

    backbone = build_backbone("efficientnet_lite0", 3, pretrained=True).eval()
    six = build_backbone("efficientnet_lite0", 6, pretrained=True).eval()
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.allclose(six(torch.cat([x, x], 1)), backbone(x), atol=1e-4)
    state = efficientnet_lite0_state()
    classifier = nn.Linear(1280, 1000)
    classifier.load_state_dict({"weight": state["classifier.weight"], "bias": state["classifier.bias"]})
    backbone = nn.Sequential(backbone, classifier)
    assert _imagenet_top1(backbone, skdata.chelsea()) == 285
    assert _imagenet_top1(backbone, skdata.coffee()) == 967


def test_efficientnet_lite0_is_timms_network():
    """Our EfficientNet-Lite0 has timm's parameter names and shapes and, with the same weights, its features
    (so models trained on either load in both, and the shipped model needs no timm)."""
    timm = pytest.importorskip("timm")
    from stereocalib.models.efficientnet import EfficientNetLite0

    reference = timm.create_model("efficientnet_lite0", pretrained=False, num_classes=0)
    ours = EfficientNetLite0(3)
    reference_state = reference.state_dict()
    assert {k: v.shape for k, v in ours.state_dict().items()} == {k: v.shape for k, v in reference_state.items()}
    generator = torch.Generator().manual_seed(0)
    for key, value in reference_state.items():  # random weights and BN statistics, not the init's symmetries
        if value.is_floating_point():
            value.copy_(torch.rand(value.shape, generator=generator) * 0.5 + 0.5 if "var" in key else
                        torch.randn(value.shape, generator=generator) * 0.2)  # fmt: skip
    ours.load_state_dict(reference_state)
    x = torch.randn(2, 3, 64, 128, generator=generator)
    for mode in ("eval", "train"):
        getattr(ours, mode)(), getattr(reference, mode)()
        with torch.no_grad():
            torch.testing.assert_close(ours(x), reference(x), rtol=1e-4, atol=1e-5)


def test_missing_torchvision_weights_are_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(StereocalibError, match="pretrained: false"):
        build_backbone("inception_v3", 3, pretrained=True)
    with pytest.raises(StereocalibError, match="unknown backbone"):
        build_backbone("vgg99")


def test_codec_is_resize_invariant_and_round_trips():
    codec = TargetCodec(OUTPUTS)
    target = target_vector(RIG, 40.0, 50.0, 6.0)[None].double()
    size = torch.tensor([[128.0, 64.0]], dtype=torch.float64)
    small = RIG.scaled(0.5)
    u, v = (40.0 + 0.5) * 0.5 - 0.5, (50.0 + 0.5) * 0.5 - 0.5
    target_small = target_vector(small, u, v, 3.0)[None].double()
    np.testing.assert_allclose(codec.encode(target, size), codec.encode(target_small, size / 2), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(codec.decode(codec.encode(target, size), size), target, rtol=1e-6)
    q = codec.scale_free(target, size)[0]
    assert float(q[codec.index("fx")]) == pytest.approx(np.log(120.0 / 128.0), rel=1e-6)
    assert float(q[codec.index("u0")]) == pytest.approx((61.3 + 0.5) / 128.0, rel=1e-6)
    assert float(q[codec.index("disparity")]) == pytest.approx(np.log(6.0 / 128.0), rel=1e-6)


def test_codec_fit_standardises_and_ignores_nan():
    g = torch.Generator().manual_seed(0)
    targets = torch.randn(200, len(OUTPUTS), generator=g) * 0.1 + 2.0
    targets[:50, OUTPUTS.index("tx")] = float("nan")
    sizes = torch.tensor([[100.0, 50.0]]).expand(200, 2)
    codec = TargetCodec(OUTPUTS).fit(targets, sizes)
    z = codec.encode(targets, sizes)
    finite = torch.isfinite(z)
    assert finite[:, OUTPUTS.index("tx")].sum() == 150 and finite.sum() == 200 * 15 - 50
    z0 = torch.where(finite, z, 0.0)
    np.testing.assert_allclose(z0.sum(0) / finite.sum(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(((z0**2).sum(0) / finite.sum(0)).sqrt(), 1.0, atol=1e-3)
    assert torch.isnan(codec.encode(torch.full((1, 15), -1.0), sizes[:1])[0, OUTPUTS.index("disparity")])


def test_predictions_come_out_at_the_callers_resolution():
    model = CalibrationNet("sn", "small").eval()
    left, right = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    with torch.no_grad():
        lo = model.predict(left, right, torch.tensor([[64.0, 32.0]]))
        hi = model.predict(left, right, torch.tensor([[640.0, 320.0]]))
    for name in ("fx", "fy", "disparity"):
        i = model.codec.index(name)
        assert float(hi[0, i]) == pytest.approx(10 * float(lo[0, i]), rel=1e-5)
    i = model.codec.index("u0")
    assert float(hi[0, i]) == pytest.approx((float(lo[0, i]) + 0.5) * 10 - 0.5, rel=1e-5)
    i = model.codec.index("baseline")
    assert float(hi[0, i]) == pytest.approx(float(lo[0, i]))


def test_constant_label_is_standardised_with_unit_std():
    """A label constant over the training set (cvgl's yaw = roll = 0) must not get a ~0 std that inflates errors."""
    targets = torch.randn(50, len(OUTPUTS), dtype=torch.float64).abs() + 1.0
    targets[:, OUTPUTS.index("roll")] = 0.0
    sizes = torch.tensor([[112.0, 112.0]]).expand(50, 2)
    codec = TargetCodec(OUTPUTS).fit(targets, sizes)
    assert codec.std[codec.index("roll")].item() == 1.0
    assert codec.std[codec.index("baseline")].item() == pytest.approx(
        targets[:, OUTPUTS.index("baseline")].std(unbiased=False).item(), rel=1e-5
    )


@pytest.mark.parametrize("head", ["mlp", "linear"])
def test_probe_outputs_train_their_heads_but_not_the_backbone(head):
    """A probe's error reaches its own head and nothing else; any other output's error reaches the backbone. The
    probes change no prediction (the stop-gradient is the identity forward) and round-trip through the config."""
    from stereocalib.models.config import ModelConfig, build

    torch.manual_seed(0)
    config = ModelConfig(arch="sn", loss="baseline", head=head, probes=("u0", "ty"), input_size=(32, 16))
    net = build(config).eval()
    plain = build(ModelConfig.from_dict({**config.to_dict(), "probes": []})).eval()
    plain.load_state_dict(net.state_dict())
    assert ModelConfig.from_dict(config.to_dict()) == config
    left, right = torch.rand(2, 3, 16, 32), torch.rand(2, 3, 16, 32)
    z = net(left, right)
    assert torch.equal(z, plain(left, right))
    backbone = list(net.backbones.parameters())
    for name, reaches_backbone in (("u0", False), ("ty", False), ("fx", True)):
        net.zero_grad()
        z = net(left, right)
        z[:, net.names.index(name)].sum().backward()
        grads = [p.grad for p in backbone if p.grad is not None]
        assert bool(grads) and any(g.abs().sum() > 0 for g in grads) == reaches_backbone, name
    with pytest.raises(StereocalibError, match="probes"):
        ModelConfig(arch="sn", loss="baseline", outputs="rig", probes=("X",))
    from stereocalib.training.config import TrainConfig

    assert TrainConfig.from_dict({"arch": "sn", "loss": "baseline", "probes": ["u0", "ty"]}).model.probes == (
        "u0",
        "ty",
    )
    with pytest.raises(StereocalibError, match="probes: expected list"):
        TrainConfig.from_dict({"arch": "sn", "loss": "baseline", "probes": "u0"})


@pytest.mark.parametrize(
    "backbone, head", [("small", "mlp"), ("efficientnet_lite0", "mlp"), ("homographynet", "mlp"), ("small", "linear")]
)
def test_inference_copy_keeps_the_outputs_and_the_trained_state(backbone, head):
    """The inference copy (what the Calibrator runs: BatchNorm folded into the convolutions, heads stacked)
    changes no output beyond float rounding, leaves no BatchNorm behind, and leaves the original network (whose
    state ships) as it was."""
    from stereocalib.models.networks import StackedHeads, inference_copy

    torch.manual_seed(0)
    model = CalibrationNet("sn", backbone, head=head)
    with torch.no_grad():  # non-trivial BatchNorm statistics and affine parameters
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5), m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5), m.bias.uniform_(-0.2, 0.2)
    model.eval()
    state = {k: v.clone() for k, v in model.state_dict().items()}
    fast = inference_copy(model)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fast.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in model.modules())
    assert isinstance(fast.heads, StackedHeads) == (head == "mlp")
    for batch in (1, 3):
        left, right = torch.rand(batch, 3, 64, 128), torch.rand(batch, 3, 64, 128)
        with torch.no_grad():
            torch.testing.assert_close(fast(left, right), model(left, right), rtol=1e-4, atol=1e-4)
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in state.items())


def test_the_config_vocabulary_is_what_the_models_build():
    """models.config names the backbones without PyTorch (for model.json in the core install): the ones built."""
    from stereocalib.models.config import BACKBONE_NAMES

    assert tuple(BACKBONES) == BACKBONE_NAMES
