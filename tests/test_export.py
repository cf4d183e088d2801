"""Export: ONNX Runtime reproduces PyTorch within 1e-4 and its documented decoding; the shipped form round-trips."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stereocalib.cli import main
from stereocalib.cli.export import TOLERANCE, check_onnx
from stereocalib.core.images import resize
from stereocalib.core.params import RIG_FIELDS
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibrator import META, SHIPPED_FORMAT, WEIGHTS, Calibrator
from stereocalib.training.shipping import measure_on, ship
from test_calibrator import make_checkpoint, street_pair


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return make_checkpoint(tmp_path_factory.mktemp("export") / "tiny.ckpt")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A small synthetic driving dataset (the real renderer) with a validation split of whole episodes."""
    from stereocalib.synth.writer import write_dataset

    root = tmp_path_factory.mktemp("data") / "driving"
    write_dataset(root, "driving", pairs=40, size=(64, 32), split="episodes", progress=False)
    return root


def test_onnx_matches_pytorch_and_its_documented_decoding(tiny, tmp_path):
    import onnx
    import onnxruntime as ort

    cal = Calibrator.load(tiny, tta=False)
    path = tmp_path / "model.onnx"
    info = cal.export_onnx(path)
    assert check_onnx(cal, path, batch=3) <= TOLERANCE
    meta = json.loads({p.key: p.value for p in onnx.load(path).metadata_props}["stereocalib"])
    assert meta == json.loads(json.dumps(info)) and meta["input_size"] == [64, 32]
    # Decode ONNX's raw output by the metadata alone and compare with the Calibrator at the image's own size.
    left, right = street_pair(200, 90, seed=4)
    x0, y0, w, h = cal.crop_box((200, 90))  # the centred 2:1 window the network sees: 180x90 at x0 = 10
    net = [
        resize(torch.tensor(x[y0 : y0 + h, x0 : x0 + w]).permute(2, 0, 1).float() / 255.0, (64, 32))[None].numpy()
        for x in (left, right)
    ]
    z = ort.InferenceSession(str(path)).run(["z"], {"left": net[0], "right": net[1]})[0][0]
    q = {n: z[i] * meta["std"][i] + meta["mean"][i] for i, n in enumerate(meta["outputs"])}
    rig = cal.predict(left, right).rig
    assert rig.fx == pytest.approx(math.exp(q["fx"]) * w, rel=1e-4)
    assert rig.v0 == pytest.approx(q["v0"] * h - 0.5 + y0, rel=1e-4)
    assert rig.pitch == pytest.approx(q["pitch"], rel=1e-3, abs=1e-6)


def test_cli_export_onnx(tiny, tmp_path):
    out = tmp_path / "m.onnx"
    r = subprocess.run(
        [sys.executable, "-m", "stereocalib", "export", "--checkpoint", str(tiny), "--onnx", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert r.returncode == 0, r.stderr
    assert out.is_file() and "ONNX Runtime matches PyTorch" in r.stderr


def test_export_errors_are_one_line(tmp_path, capsys):
    assert main(["export"]) == 2
    assert main(["export", "--checkpoint", str(tmp_path / "none.ckpt"), "--onnx", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].endswith("nothing to do: give --onnx FILE and/or --ship DIR") and "none.ckpt" in err[1]
    with pytest.raises(StereocalibError, match="needs --data"):
        ship(tmp_path / "none.ckpt", tmp_path / "out")


def test_ship_writes_a_small_shipped_model_that_loads_like_the_checkpoint(tiny, dataset, tmp_path):
    out = tmp_path / "weights"
    result = ship(tiny, out, dataset)
    meta = json.loads((out / META).read_text())
    assert meta["format"] == SHIPPED_FORMAT and meta["weights"]["parameters"] == "float16"
    assert (out / WEIGHTS).stat().st_size == result["bytes"] <= 25e6
    assert (
        meta["model"]["input_size"] == [64, 32]
        and "lr" not in meta["model"]
        and len(meta["target_statistics"]["mean"]) == 15
    )
    stats = meta["uncertainty"]
    assert stats["pairs"] == result["validation"]["pairs"] > 0 and stats["image_size"] == [64, 32]
    assert all(stats["sigma_scale_free"][n] > 0 for n in ("fx", "u0", "baseline", "pitch"))
    assert all(0.0 <= r <= 1.0 for r in stats["correlation"].values())
    assert result["max_abs_z_change"] < 0.05  # fp16 rounding of the parameters

    shipped, original = Calibrator.load(out), Calibrator.load(tiny)
    left, right = street_pair(128, 64, seed=7)
    a, b = shipped.predict(left, right), original.predict(left, right)
    assert a.rig.fx == pytest.approx(b.rig.fx, rel=1e-2) and a.rig.u0 == pytest.approx(b.rig.u0, rel=1e-2)
    assert a.diagnostics["uncertainty_source"] == f"validation split ({stats['pairs']} pairs)"
    # The stored scale is what the validation split measures with the checkpoint itself (sqrt(pi/2) MAE).
    measured = measure_on(Calibrator.load(tiny), dataset)
    assert measured.sigma == pytest.approx(stats["sigma_scale_free"], rel=1e-6)
    fx_sigma = a.diagnostics["uncertainty_parts"]["validation"]["fx"]
    assert fx_sigma == pytest.approx(a.rig.fx * math.sinh(stats["sigma_scale_free"]["fx"]), rel=1e-6)
    assert set(a.sigma) >= set(RIG_FIELDS)
    # A shipped folder is also what Calibrator.load() reads by default.
    assert np.isfinite(Calibrator.load(out / META).predict(left, right).rig.fx)
