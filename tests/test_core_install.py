"""The core install calibrates without PyTorch: every user-facing calibration path runs with torch (and the
training stack) unimportable, the shipped network on ONNX Runtime, and a missing piece is one line naming what to
install. This file runs in the CI's core-only venv too (`make test-core`, tests/conftest.py's CORE_TESTS)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import tomllib
from PIL import Image

from blocking import NO_TORCH, TORCH_STACK, exit_codes, run_blocked
from stereocalib.assets import example_files
from stereocalib.inference.calibrator import SHIPPED_DIR, Calibrator
from stereocalib.inference.network import MIN_ONNXRUNTIME, ONNX_FILE

ROOT = Path(__file__).resolve().parents[1]
INSTALL_TORCH = "pip install 'stereocalib[torch]'"


def test_core_dependencies_are_the_light_install():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip().lower() for d in meta["dependencies"]}
    assert names == {"numpy", "pillow", "opencv-python-headless", "tqdm", "pyyaml", "onnxruntime"}
    assert f"onnxruntime>={'.'.join(map(str, MIN_ONNXRUNTIME))}" in meta["dependencies"]  # the runtime check's bound
    extras = meta["optional-dependencies"]
    assert any(d.startswith("torch") for d in extras["torch"]) and "stereocalib[torch" in extras["train"][0]
    assert {"train", "bench", "onnx", "pretrained", "torch"} <= set(extras)
    assert not any("kornia" in d for group in extras.values() for d in group)


def test_the_shipped_model_runs_on_onnx_runtime_by_default():
    files = example_files()
    calibrator = Calibrator.load()
    assert calibrator.backend == "onnx" and (SHIPPED_DIR / ONNX_FILE).is_file()
    from_path = calibrator.predict(files["left"], files["right"])
    from_array = calibrator.predict(np.asarray(Image.open(files["left"])), Image.open(files["right"]))
    assert from_array.rig.fx == pytest.approx(from_path.rig.fx, rel=1e-6)
    truth = json.loads(Path(files["camera"]).read_text())
    # The shipped network's 1-sigma is wide (the README's demo table); the example's fx is within it.
    assert abs(from_path.rig.fx - truth["intrinsic"]["fx"]) < from_path.sigma["fx"]


def _example_sequence(folder: Path, frames: int = 4) -> tuple[Path, Path]:
    """``frames`` pairs cut from the bundled pair (400x200 windows, 12 px apart): left/ and right/ folders."""
    files = example_files()
    left, right = (np.asarray(Image.open(files[k]).convert("RGB")) for k in ("left", "right"))
    for side, image in (("left", left), ("right", right)):
        (folder / side).mkdir(parents=True)
        for i in range(frames):
            Image.fromarray(image[12:212, 12 * i : 12 * i + 400]).save(folder / side / f"{i:06d}.png")
    return folder / "left", folder / "right"


def test_every_calibration_command_runs_without_torch(tmp_path):
    """predict (pair, --refine, known values, a calibration file, every format, --viz, --cloud, a sequence with
    self-calibration and ground planes) and demo, in one interpreter where torch cannot be imported."""
    from stereocalib.io import FORMATS

    files = example_files()
    pair = [files["left"], files["right"]]
    left_dir, right_dir = _example_sequence(tmp_path / "seq")
    commands = [
        ["predict", *pair, "--refine", "--json"],
        ["predict", *pair, "--known", "fx=350,baseline=0.3", "--refine"],
        ["predict", *pair, "--calib", files["camera"], "--strict"],
        ["predict", *pair, "--viz", str(tmp_path / "o.png"), "--cloud", str(tmp_path / "c.ply"), "--backend", "onnx"],
        *[["predict", *pair, "--format", f, "--out", str(tmp_path / "out" / f"calib-{f}")] for f in FORMATS],
        ["predict", "--left-dir", str(left_dir), "--right-dir", str(right_dir), "--per-frame",
         str(tmp_path / "frames.csv"), "--refine", "--json"],
        ["demo"],
    ]  # fmt: skip
    (tmp_path / "out").mkdir()
    r = run_blocked(NO_TORCH, commands)
    assert exit_codes(r) == [0] * len(commands), r.stderr
    assert "Traceback" not in r.stderr
    first = json.loads(r.stdout[: r.stdout.index("\n}\n") + 2])
    assert first["intrinsic"]["fx"] > 0 and first["diagnostics"]["refine"]["used"] in (True, False)
    assert (tmp_path / "o.png").stat().st_size > 0 and (tmp_path / "c.ply").read_bytes().startswith(b"ply")
    assert len(list((tmp_path / "out").iterdir())) == len(FORMATS)
    assert len((tmp_path / "frames.csv").read_text().splitlines()) == 1 + 4
    assert "self_calibration" in r.stdout or "self-calibration" in r.stderr + r.stdout


def _one_line_error(r, *needles: str) -> None:
    lines = [x for x in r.stderr.strip().splitlines() if not x.startswith("EXIT CODES ")]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def _shipped_copy(folder: Path, onnx_bytes: bytes | None) -> Path:
    """The shipped folder's model.json (and model.onnx as ``onnx_bytes``, None: none) in ``folder``."""
    folder.mkdir()
    shutil.copy(SHIPPED_DIR / "model.json", folder / "model.json")
    if onnx_bytes is not None:
        (folder / ONNX_FILE).write_bytes(onnx_bytes)
    return folder


def test_missing_pieces_are_one_line_naming_what_to_install(tmp_path):
    files = example_files()
    pair = [files["left"], files["right"]]
    r = run_blocked(NO_TORCH, [["predict", *pair, "--backend", "torch"]])
    _one_line_error(r, "stereocalib predict: error:", "needs PyTorch", INSTALL_TORCH)
    r = run_blocked(NO_TORCH, [["predict", *pair, "--model", str(tmp_path / "run.ckpt")]])
    _one_line_error(r, "run.ckpt", INSTALL_TORCH)
    r = run_blocked(NO_TORCH, [["predict", *pair, "--backend", "tensorflow"]])
    _one_line_error(r, "backend 'tensorflow'", "onnx, torch")
    missing = _shipped_copy(tmp_path / "missing", None)
    r = run_blocked(NO_TORCH, [["predict", *pair, "--model", str(missing)]])
    _one_line_error(r, f"{missing / ONNX_FILE}: no such ONNX file", "stereocalib export --onnx", INSTALL_TORCH)
    corrupt = _shipped_copy(tmp_path / "corrupt", (SHIPPED_DIR / ONNX_FILE).read_bytes()[:100_000])
    r = run_blocked(NO_TORCH, [["predict", *pair, "--model", str(corrupt)]])
    _one_line_error(r, f"{corrupt / ONNX_FILE}: not a readable ONNX model", "reinstall stereocalib")
    r = run_blocked((*NO_TORCH, "onnxruntime"), [["predict", *pair]])
    _one_line_error(r, "ONNX Runtime is not installed", "pip install 'onnxruntime>=1.16'")


def test_commands_beyond_the_core_name_their_extra(tmp_path):
    r = run_blocked(NO_TORCH, [["export", "--onnx", str(tmp_path / "m.onnx")]])
    _one_line_error(r, "stereocalib export: error: needs onnx", "pip install 'stereocalib[onnx]'")
    r = run_blocked(NO_TORCH, [["generate", "--pairs", "2", "--out", str(tmp_path / "data")]])
    _one_line_error(r, "stereocalib generate: error: needs", "pip install 'stereocalib[synth]'")
    assert not (tmp_path / "m.onnx").exists()


def test_every_extra_named_on_a_missing_package_installs_it():
    from stereocalib.cli import COMMAND_EXTRA, EXTRA_OF, SUBCOMMANDS

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(COMMAND_EXTRA) <= set(SUBCOMMANDS) and set(COMMAND_EXTRA.values()) <= set(extras)
    distribution = {"skimage": "scikit-image"}
    for package, extra in EXTRA_OF.items():
        wanted = distribution.get(package, package)
        assert any(d.split(">")[0].split("=")[0].strip() == wanted for d in extras[extra]), (package, extra)


def test_an_old_onnx_runtime_is_one_line_naming_the_upgrade(tmp_path):
    old = tmp_path / "old" / "onnxruntime"
    old.mkdir(parents=True)
    (old / "__init__.py").write_text('__version__ = "1.12.1"\n')  # what an outdated install reports
    files = example_files()
    path = os.pathsep.join(filter(None, [str(old.parent), os.environ.get("PYTHONPATH")]))
    r = run_blocked(NO_TORCH, [["predict", files["left"], files["right"]]], env={"PYTHONPATH": path})
    _one_line_error(r, "ONNX Runtime 1.12.1 is too old", "pip install 'onnxruntime>=1.16'")


def test_serve_calibrates_without_torch():
    """The web page's calibration (the [demo] extra; skipped without gradio), PyTorch unimportable."""
    pytest.importorskip("gradio")
    files = example_files()
    code = f"""
from stereocalib import web
web.build_app()
result = web.calibrate({files["left"]!r}, {files["right"]!r}, "baseline=0.3")
print(json.dumps(result["extrinsic"]))
"""
    r = run_blocked(TORCH_STACK, code=code)  # gradio itself needs pandas
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1])["baseline"] == pytest.approx(0.3)
