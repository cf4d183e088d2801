"""The shipped ONNX file: what `stereocalib export --onnx` writes from the shipped weights, and ONNX Runtime gives
PyTorch's outputs within 1e-4 on rendered and real pairs (real ones from ../shared/data/real, skipped when absent).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from stereocalib.assets import example_files
from stereocalib.core.images import read_rgb, resize, resize_rgb
from stereocalib.core.params import RIG_FIELDS
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibrator import META, SHIPPED_DIR, WEIGHTS, Calibrator
from stereocalib.inference.network import ONNX_FILE

#: The issue's bound on |ONNX Runtime - PyTorch| (the raw standardised outputs z, and the decoded rig, relative).
TOLERANCE = 1e-4
REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
#: One pair of each real set (left, right), at its own size: KITTI 00 colour, Karlsruhe grey, Middlebury indoor.
REAL_PAIRS = [
    ("kitti_odometry_00/image_2/000000.png", "kitti_odometry_00/image_3/000000.png"),
    ("karlsruhe_2010_03_09_drive_0023/image_0/000000.png", "karlsruhe_2010_03_09_drive_0023/image_1/000000.png"),
    ("middlebury2021_artroom2/im0.png", "middlebury2021_artroom2/im1.png"),
]


@pytest.fixture(scope="module")
def backends() -> tuple[Calibrator, Calibrator]:
    return Calibrator.load(backend="onnx"), Calibrator.load(backend="torch")


def test_the_committed_onnx_file_is_what_export_writes_from_the_shipped_weights(tmp_path):
    """Regenerate with `stereocalib export --onnx src/stereocalib/weights/model.onnx` when the weights change."""
    import onnx

    fresh = tmp_path / ONNX_FILE
    Calibrator.load(backend="torch").export_onnx(fresh)
    committed = (SHIPPED_DIR / ONNX_FILE).read_bytes()
    assert fresh.read_bytes() == committed, "model.onnx is stale: rerun `stereocalib export --onnx ...`"
    info = json.loads({p.key: p.value for p in onnx.load_from_string(committed).metadata_props}["stereocalib"])
    meta = json.loads((SHIPPED_DIR / META).read_text())
    assert info["weights_sha256"] == meta["weights"]["sha256"]
    assert info["weights_sha256"] == hashlib.sha256((SHIPPED_DIR / WEIGHTS).read_bytes()).hexdigest()
    targets = meta["target_statistics"]
    assert (info["outputs"], info["mean"], info["std"]) == (targets["outputs"], targets["mean"], targets["std"])
    # The fp16 parameters are stored as fp16 (about the safetensors' size), cast to float32 at load.
    assert len(committed) < 1.1 * (SHIPPED_DIR / WEIGHTS).stat().st_size


def _rendered_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    from stereocalib.synth.render import render_samples

    return [(s.left, s.right) for s in render_samples("driving", 7, [0, 1, 2], size=(224, 112), antialias=1)]


def _real_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = [(REAL / a, REAL / b) for a, b in REAL_PAIRS if (REAL / a).is_file() and (REAL / b).is_file()]
    if not pairs:
        pytest.skip("needs ../shared/data/real")
    return [(read_rgb(a), read_rgb(b)) for a, b in pairs]


def _compare(backends, pairs) -> None:
    onnx_cal, torch_cal = backends
    for left, right in pairs:
        x0, y0, w, h = onnx_cal.crop_box((left.shape[1], left.shape[0]))
        net = [onnx_cal.network_input(x[y0 : y0 + h, x0 : x0 + w])[None] for x in (left, right)]
        z_onnx, z_torch = onnx_cal.network(*net), torch_cal.network(*net)
        assert np.abs(z_onnx - z_torch).max() <= TOLERANCE
        got, want = onnx_cal.predict(left, right), torch_cal.predict(left, right)
        for name in RIG_FIELDS:  # radians near 0: an absolute bound
            assert getattr(got.rig, name) == pytest.approx(getattr(want.rig, name), rel=TOLERANCE, abs=1e-6), name
            assert got.sigma[name] == pytest.approx(want.sigma[name], rel=TOLERANCE, abs=1e-6), name
        assert got.warnings == want.warnings


def test_onnx_runtime_matches_pytorch_on_rendered_pairs(backends):
    _compare(backends, _rendered_pairs())


def test_onnx_runtime_matches_pytorch_on_real_pairs(backends):
    _compare(backends, _real_pairs())


def test_the_torch_backend_takes_tensors_and_matches(backends):
    onnx_cal, torch_cal = backends
    files = example_files()
    left, right = (np.asarray(Image.open(files[k]).convert("RGB")) for k in ("left", "right"))
    tensors = [torch.from_numpy(x.copy()).permute(2, 0, 1).float() / 255.0 for x in (left, right)]
    assert torch_cal.backend == "torch" and torch_cal.model.training is False
    from_tensors = onnx_cal.predict(*tensors).rig.to_dict()
    assert torch_cal.predict(*tensors).rig.to_dict() == pytest.approx(from_tensors, rel=TOLERANCE, abs=1e-6)
    with pytest.raises(StereocalibError, match="backend='torch'"):
        onnx_cal.model  # noqa: B018 - the ONNX backend holds no PyTorch network
    with pytest.raises(StereocalibError, match="runs on the CPU"):
        Calibrator.load(backend="onnx", device="cuda")


def test_the_default_backend_is_onnx_for_shipped_models_and_torch_for_checkpoints(tmp_path):
    from test_calibrator import make_checkpoint

    tiny_checkpoint = make_checkpoint(tmp_path / "tiny.ckpt")
    assert Calibrator.load().backend == "onnx"
    assert Calibrator.load(tiny_checkpoint).backend == "torch"
    with pytest.raises(StereocalibError, match="runs on PyTorch"):
        Calibrator.load(tiny_checkpoint, backend="onnx")


def test_the_network_input_resize_is_the_trained_resize_on_8_bit_images():
    """Pillow's antialiased bilinear (:func:`resize_rgb`, no torch) against torch's (:func:`resize`) on uint8."""
    rng = np.random.default_rng(0)
    for (W, H), size in [
        ((448, 224), (128, 64)),
        ((1241, 376), (752, 376)),
        ((200, 90), (64, 32)),
        ((50, 40), (64, 32)),
    ]:
        image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        want = resize(torch.from_numpy(image).permute(2, 0, 1), size).permute(1, 2, 0).numpy().astype(int)
        got = resize_rgb(image, size).astype(int)
        assert got.shape == want.shape and np.abs(got - want).max() <= 1  # rounding: one grey level at most
    example = read_rgb(example_files()["left"])  # 448x224 -> 128x64, as the shipped model sees it: equal
    want = resize(torch.from_numpy(example.copy()).permute(2, 0, 1), (128, 64)).permute(1, 2, 0).numpy()
    assert np.array_equal(resize_rgb(example, (128, 64)), want)
