"""`stereocalib predict`: bad inputs (one line, exit 2), JSON output, every --format, sequences, real pair scale."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import stereocalib.inference.calibrator as calibrator_module
from stereocalib.cli import main
from stereocalib.core.params import RIG_FIELDS
from stereocalib.io import FORMATS, read_calibration
from test_calibrator import make_checkpoint, street_pair

MOTORCYCLE_FX = 994.978  # px at 741 px width (skimage.data.stereo_motorcycle docstring)


def run_cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stereocalib", "predict", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )


def assert_one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stereocalib predict: error: "), r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    for word in words:
        assert word in lines[0], lines[0]


def save(path: Path, array: np.ndarray) -> Path:
    Image.fromarray(array).save(path)
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cli")
    left, right = street_pair(96, 48)
    f = {
        "ckpt": make_checkpoint(root / "tiny.ckpt"),
        "left": save(root / "left.png", left),
        "right": save(root / "right.png", right),
        "wide": save(root / "wide.png", street_pair(97, 48)[0]),
        "small": save(root / "small.png", left[:20, :20]),
        "text": root / "notes.png",
        "grey": save(root / "grey.png", left[..., 0]),
        "rgba": save(root / "rgba.png", np.concatenate([right, np.full((48, 96, 1), 200, np.uint8)], 2)),
    }
    f["text"].write_text("this is not an image")
    (root / "empty").mkdir()
    for side, image in (("L", left), ("R", right)):
        (root / side).mkdir()
        for name in ("000000", "000001", "000002"):
            save(root / side / f"{name}.png", image)
    (root / "L" / "000003.png").write_bytes(b"\x89PNG broken")  # a bad frame, paired by name
    save(root / "R" / "000003.png", right)
    (root / "L2").mkdir()
    save(root / "L2" / "000000.png", left)
    save(root / "L2" / "000009.png", left)
    f["root"] = root
    return f


@pytest.mark.parametrize(
    "case, words",
    [
        ("missing", ["nothere.png", "no such file"]),
        ("not_image", ["notes.png", "not an image"]),
        ("size_mismatch", ["differ in size"]),
        ("too_small", ["too small"]),
        ("empty_folder", ["no image files"]),
        ("unmatched", ["unmatched names", "000009.png"]),
        ("mixed_modes", ["not both"]),
        ("per_frame_single", ["--per-frame needs sequence mode"]),
    ],
)
def test_bad_input_is_one_line_exit_2(files, case, words):
    root, ckpt = files["root"], files["ckpt"]
    args = {
        "missing": [files["left"], root / "nothere.png"],
        "not_image": [files["text"], files["right"]],
        "size_mismatch": [files["left"], files["wide"]],
        "too_small": [files["small"], files["small"]],
        "empty_folder": ["--left-dir", root / "empty", "--right-dir", root / "R"],
        "unmatched": ["--left-dir", root / "L2", "--right-dir", root / "R"],
        "mixed_modes": [files["left"], files["right"], "--left-dir", root / "L", "--right-dir", root / "R"],
        "per_frame_single": [files["left"], files["right"], "--per-frame", root / "x.csv"],
    }[case]
    assert_one_line_error(run_cli(*args, "--model", ckpt), *words)


def test_unreadable_model_is_one_line_exit_2(files):
    assert_one_line_error(run_cli(files["left"], files["right"], "--model", files["text"]), "notes.png")


def test_no_shipped_model_is_one_line_exit_2(files, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(calibrator_module, "SHIPPED_DIR", tmp_path)
    assert main(["predict", str(files["left"]), str(files["right"])]) == 2
    assert (
        capsys.readouterr().err.strip() == "stereocalib predict: error: no shipped model in this install; "
        "pass --model CKPT"
    )


def test_json_output_structure_with_grey_and_rgba_inputs(files):
    r = run_cli(files["grey"], files["rgba"], "--model", files["ckpt"], "--json")
    assert r.returncode == 0, r.stderr
    # Warnings only: a grey image beside a colour one, and a noise "wall" that is no road view.
    assert all(line.startswith("stereocalib predict: warning: ") for line in r.stderr.splitlines()), r.stderr
    assert "is grey" in r.stderr and "not a forward road view" in r.stderr
    out = json.loads(r.stdout)
    assert set(out["extrinsic"]) == {"baseline", "pitch", "roll", "yaw", "x", "y", "z"}
    assert set(out["intrinsic"]) == {"fx", "fy", "u0", "v0"}
    assert set(out["uncertainty"]) == set(RIG_FIELDS)
    assert all(v > 0 for v in out["uncertainty"].values())
    assert out["image_size"] == {"width": 96, "height": 48}
    fx = out["intrinsic"]["fx"]
    assert out["hfov_deg"] == pytest.approx(math.degrees(2 * math.atan(96 / (2 * fx))))


@pytest.mark.parametrize("format", FORMATS)
def test_each_format_writes_a_file_that_reads_back(files, tmp_path, format, capsys):
    path = tmp_path / f"calib.{format}"
    assert (
        main(
            [
                "predict",
                str(files["left"]),
                str(files["right"]),
                "--model",
                str(files["ckpt"]),
                "--format",
                format,
                "--out",
                str(path),
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    printed = json.loads(captured.out)
    assert f"wrote {path}" in captured.err and "fx" in captured.err and "deg" in captured.err
    back = read_calibration(path, format)
    intrinsic = printed["intrinsic"]
    for name in ("fx", "fy", "u0", "v0"):
        assert getattr(back, name) == pytest.approx(intrinsic[name], rel=1e-6)
    if format in ("cityscapes", "kitti", "opencv"):
        assert back.baseline == pytest.approx(printed["extrinsic"]["baseline"], rel=1e-6)
    if format == "cityscapes":
        assert back.pitch == pytest.approx(printed["extrinsic"]["pitch"], rel=1e-9)
        assert back.extra["uncertainty"] == printed["uncertainty"]


def test_format_without_out_prints_that_format(files, capsys):
    assert (
        main(
            [
                "predict",
                str(files["left"]),
                str(files["right"]),
                "--model",
                str(files["ckpt"]),
                "--format",
                "kitti",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert captured.out.startswith("P0:") or "P2:" in captured.out
    assert "fx" in captured.err  # the readable summary goes to stderr
    # --json: the JSON calibration on stdout whatever --format says, and nothing but warnings on stderr (the noise
    # pair is no road view).
    assert main(["predict", str(files["left"]), str(files["right"]), "--model", str(files["ckpt"]),
                 "--format", "kitti", "--json"]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert json.loads(captured.out)["intrinsic"]["fx"] > 0
    assert all(line.startswith("stereocalib predict: warning: ") for line in captured.err.splitlines()), captured.err


def test_sequence_skips_a_bad_frame_and_writes_per_frame_csv(files):
    root = files["root"]
    csv_path = root / "frames.csv"
    r = run_cli("--left-dir", root / "L", "--right-dir", root / "R", "--model", files["ckpt"], "--per-frame", csv_path)
    assert r.returncode == 0, r.stderr
    assert "skipped frame 000003" in r.stderr and "Traceback" not in r.stderr
    out = json.loads(r.stdout)
    assert out["diagnostics"]["frames"] == 3
    rows = list(csv.DictReader(csv_path.open()))
    assert [row["frame"] for row in rows] == ["000000", "000001", "000002", "000003"]
    assert [row["status"] for row in rows] == ["ok", "ok", "ok", "skipped"]
    assert float(rows[0]["fx"]) == pytest.approx(out["intrinsic"]["fx"], rel=1e-9)  # identical frames
    assert "000003.png" in rows[3]["error"]


def test_sequence_of_only_bad_frames_is_an_error(files, tmp_path, capsys):
    for side in ("a", "b"):
        (tmp_path / side).mkdir()
        (tmp_path / side / "1.png").write_text("no")
    assert (
        main(
            [
                "predict",
                "--left-dir",
                str(tmp_path / "a"),
                "--right-dir",
                str(tmp_path / "b"),
                "--model",
                str(files["ckpt"]),
                "--json",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "none of the 1 frames" in err and len(err.strip().splitlines()) == 2  # skip report + the error


def test_motorcycle_pair_in_its_own_pixels_and_half_resolution_halves_fx(files, tmp_path):
    """Middlebury motorcycle (741x500, true fx 994.978 px): the output is at the images' resolution, and the
    same pair at half resolution gives half the fx (the network sees the same resized input both times)."""
    from skimage.data import stereo_motorcycle

    left, right, _ = stereo_motorcycle()
    full = [save(tmp_path / f"{s}.png", a) for s, a in (("l", left), ("r", right))]
    half = [
        save(tmp_path / f"{s}_half.png", np.asarray(Image.fromarray(a).resize((370, 250), Image.LANCZOS)))
        for s, a in (("l", left), ("r", right))
    ]
    a = run_cli(*full, "--model", files["ckpt"], "--json")
    b = run_cli(*half, "--model", files["ckpt"], "--json")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    a, b = json.loads(a.stdout), json.loads(b.stdout)
    assert a["image_size"] == {"width": 741, "height": 500} and b["image_size"] == {"width": 370, "height": 250}
    ratio = b["intrinsic"]["fx"] / a["intrinsic"]["fx"]
    assert ratio == pytest.approx(370 / 741, rel=0.10)
    assert (b["intrinsic"]["u0"] + 0.5) / (a["intrinsic"]["u0"] + 0.5) == pytest.approx(370 / 741, rel=0.10)
    # In the images' own pixels: the tiny model's statistics (fx / W about 1.2) put fx near the true value; at
    # the network's 64 px input it would be about 75 px. (Its accuracy is the benchmark's business.)
    assert MOTORCYCLE_FX / 2 < a["intrinsic"]["fx"] < 2 * MOTORCYCLE_FX


def test_refine_on_a_textureless_pair_falls_back_with_a_warning(tmp_path, files):
    """--refine on a pair with no ground to see: the network's estimate, a warning, never a crash."""
    flat = np.full((96, 192, 3), 128, np.uint8)
    left, right = save(tmp_path / "l.png", flat), save(tmp_path / "r.png", flat)
    r = run_cli(left, right, "--model", files["ckpt"], "--refine")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["diagnostics"]["refine"]["used"] is False and out["warnings"]
    assert "warning: ground-plane fit not used" in r.stderr
