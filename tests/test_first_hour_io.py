"""Issue 29, items 5-7: what a user's first hour hits at the edges of the package.

5. The README's web-API snippet, run as written against a served app (known values optional).
6. Middlebury ``calib.txt`` through ``--calib`` (``read_calibration``), and its ``doffs``: the right image's principal
   point offset, applied before the network and every geometry step, so depths are f b / (d + doffs).
7. ``predict --format colmap --out DIR`` writes DIR/cameras.txt and DIR/rig_config.json (the baseline), which
   ``--calib DIR`` reads back; bad paths are one line and exit 2.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.errors import StereocalibError
from stereocalib.io import guess_format, read_calibration
from test_calibrator import make_checkpoint, street_pair

ROOT = Path(__file__).resolve().parents[1]
ARTROOM = ROOT.parent / "shared" / "data" / "real" / "middlebury2021_artroom2"
#: skimage.data.stereo_motorcycle docstring (Middlebury 2014 Motorcycle at quarter size, 741x500).
MOTORCYCLE = {"fx": 994.978, "u0": 311.193, "v0": 254.877, "doffs": 31.086, "baseline_mm": 193.001}
#: The same calibration in the Middlebury 2014 calib.txt layout (cam1's cx = cx0 + doffs).
MOTORCYCLE_CALIB = """cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]
cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]
doffs=31.086
baseline=193.001
width=741
height=500
ndisp=70
isint=0
vmin=7
vmax=60
"""


def run(argv: list[str]) -> int:
    """main(argv), with argparse's own exits as return codes."""
    try:
        return main([str(a) for a in argv])
    except SystemExit as e:
        return int(e.code)


def one_line_error(code: int, err: str, *words: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def files_below(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict[str, Path]:
    """A tiny checkpoint and a 96x48 street pair (fast predictions)."""
    root = tmp_path_factory.mktemp("tiny")
    left, right = street_pair(96, 48)
    Image.fromarray(left).save(root / "left.png")
    Image.fromarray(right).save(root / "right.png")
    return {"ckpt": make_checkpoint(root / "tiny.ckpt"), "left": root / "left.png", "right": root / "right.png"}


@pytest.fixture(scope="module")
def motorcycle(tmp_path_factory) -> dict:
    """skimage's Middlebury Motorcycle as a Middlebury scene folder: im0.png, im1.png, calib.txt; and its truth."""
    stereo_motorcycle = pytest.importorskip("skimage.data").stereo_motorcycle
    left, right, disparity = stereo_motorcycle()
    scene = tmp_path_factory.mktemp("Motorcycle")
    Image.fromarray(left).save(scene / "im0.png")
    Image.fromarray(right).save(scene / "im1.png")
    (scene / "calib.txt").write_text(MOTORCYCLE_CALIB)
    return {"scene": scene, "left": left, "right": right, "disparity": disparity}


# --- 5. the README's web-API snippet ------------------------------------------------------------------------
def readme_web_snippet() -> str:
    """The python block of the README's "The web page" section."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### The web page", 1)[1].split("\n#", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the README's web-page section should hold one python snippet"
    return blocks[0]


@pytest.fixture(scope="module")
def served():
    """`stereocalib serve` on a free port of 127.0.0.1 (tests/test_serve.py's routine); its URL."""
    pytest.importorskip("gradio")
    pytest.importorskip("gradio_client")
    import test_serve

    with test_serve._script().serve(timeout=120) as url:
        yield url


def test_readme_web_api_snippet_runs_as_written(served, tmp_path, monkeypatch, capsys):
    snippet = readme_web_snippet()
    assert "handle_file(" in snippet and 'api_name="/calibrate"' in snippet
    assert "http://127.0.0.1:7860" in snippet
    files = example_files()
    shutil.copy(files["left"], tmp_path / "left.png")
    shutil.copy(files["right"], tmp_path / "right.png")
    monkeypatch.chdir(tmp_path)  # the snippet names left.png and right.png
    namespace: dict = {}
    exec(compile(snippet.replace("http://127.0.0.1:7860", served.rstrip("/")), "README.md", "exec"), namespace)
    calibration = namespace["calibration"]
    assert calibration["image_size"] == {"width": 448, "height": 224}
    assert calibration["intrinsic"]["fx"] > 0 and calibration["extrinsic"]["baseline"] > 0
    assert "fx" in capsys.readouterr().out


def test_the_known_values_argument_of_calibrate_defaults_to_empty():
    pytest.importorskip("gradio")
    from stereocalib import web

    info = web.build_app(calibrator=object()).get_api_info()  # the calibrator is never called here
    parameters = {p["parameter_name"]: p for p in info["named_endpoints"]["/calibrate"]["parameters"]}
    assert parameters["known_text"]["parameter_has_default"] and parameters["known_text"]["parameter_default"] == ""
    assert not parameters["left"]["parameter_has_default"] and not parameters["right"]["parameter_has_default"]


# --- 6. Middlebury calib.txt and doffs ----------------------------------------------------------------------
def test_middlebury_calib_txt_reads_through_read_calibration(tmp_path):
    scene = tmp_path / "Piano"
    scene.mkdir()
    path = scene / "calib.txt"
    path.write_text(MOTORCYCLE_CALIB)
    assert guess_format(path) == "middlebury"
    for source in (path, scene):  # the file, or the scene folder holding it
        rig = read_calibration(source)
        assert (rig.fx, rig.fy, rig.u0, rig.v0) == (994.978, 994.978, 311.193, 254.877)
        assert rig.baseline == pytest.approx(0.193001, rel=1e-12)  # mm -> m
        assert math.isnan(rig.pitch) and math.isnan(rig.tz)
        assert (rig.extra["image_width"], rig.extra["image_height"]) == (741, 500)
        assert rig.extra["doffs_px"] == 31.086


def test_middlebury_doffs_travels_with_the_known_values(tmp_path):
    from stereocalib.inference.known import known_from_file, merge_known, parse_known, split_doffs

    path = tmp_path / "calib.txt"
    path.write_text(MOTORCYCLE_CALIB)
    known, doffs = split_doffs(known_from_file(path))
    assert doffs == 31.086 and "doffs" not in known
    assert known == {"fx": 994.978, "fy": 994.978, "u0": 311.193, "v0": 254.877, "baseline": pytest.approx(0.193001)}
    assert split_doffs(parse_known("doffs=31.086,fx=994.978")) == ({"fx": 994.978}, 31.086)
    assert split_doffs(parse_known("fx=994.978")) == ({"fx": 994.978}, 0.0)
    merged = merge_known(("--calib", known_from_file(path)), ("--known", parse_known("doffs=31.086")))
    assert split_doffs(merged)[1] == 31.086


@pytest.mark.skipif(not (ARTROOM / "calib.txt").is_file(), reason="needs ../shared/data/real/middlebury2021_artroom2")
def test_middlebury_2021_artroom2_calib():
    rig = read_calibration(ARTROOM / "calib.txt")
    assert (rig.fx, rig.fy, rig.u0, rig.v0) == (1734.04, 1734.04, -133.21, 542.27)
    assert rig.baseline == pytest.approx(0.5295, rel=1e-12)
    assert rig.extra["doffs_px"] == 0.0 and (rig.extra["image_width"], rig.extra["image_height"]) == (1920, 1080)


@pytest.mark.parametrize(
    "text, words",
    [
        (MOTORCYCLE_CALIB.replace("cam1=[994.978 0 342.279;", "cam1=[994.978 0;"), ("cam1", "3x3")),
        (MOTORCYCLE_CALIB.replace("doffs=31.086", "doffs=abc"), ("doffs",)),
        (MOTORCYCLE_CALIB.replace("baseline=193.001", "baseline=-1"), ("baseline", "> 0")),
        (MOTORCYCLE_CALIB.replace("width=741\n", ""), ("missing width",)),
        (MOTORCYCLE_CALIB.replace("doffs=31.086", "doffs=inf"), ("doffs", "finite")),
    ],
    ids=["cam1", "doffs-text", "baseline", "no-width", "doffs-inf"],
)
def test_a_broken_middlebury_calib_is_one_line_exit_2(tmp_path, capsys, text, words):
    path = tmp_path / "calib.txt"
    path.write_text(text)
    files = example_files()
    before = files_below(tmp_path)
    code = run(["predict", files["left"], files["right"], "--calib", path])
    one_line_error(code, capsys.readouterr().err, str(path), *words)
    assert files_below(tmp_path) == before


def test_doffs_given_twice_differently_or_not_finite_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "calib.txt"
    path.write_text(MOTORCYCLE_CALIB)
    files = example_files()
    code = run(["predict", files["left"], files["right"], "--calib", path, "--known", "doffs=5"])
    one_line_error(code, capsys.readouterr().err, "doffs", "give it once")
    code = run(["predict", files["left"], files["right"], "--known", "doffs=nan"])
    one_line_error(code, capsys.readouterr().err, "doffs", "finite")


def test_equalised_principal_points_shifts_the_right_image_left_by_doffs():
    from stereocalib.core.images import equalised_principal_points

    rng = np.random.default_rng(0)
    right = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    assert equalised_principal_points(right, 0.0) is right
    shifted = equalised_principal_points(right, 5.0)
    assert shifted.shape == right.shape and shifted.dtype == np.uint8
    np.testing.assert_array_equal(shifted[:, :-5], right[:, 5:])  # column u shows the old column u + doffs
    np.testing.assert_array_equal(shifted[:, -5:], np.repeat(right[:, -1:], 5, axis=1))  # border replicated
    half = equalised_principal_points(right, 0.5).astype(float)
    np.testing.assert_allclose(half[:, :-1], (right[:, :-1].astype(float) + right[:, 1:]) / 2, atol=1.0)
    for bad in (math.nan, math.inf, 64.0, -70.0):
        with pytest.raises(StereocalibError, match="doffs"):
            equalised_principal_points(right, bad)


def test_with_doffs_applied_sgbm_disparity_is_d_plus_doffs_and_depth_is_middleburys(motorcycle):
    """The Motorcycle pair's SGBM disparity after the shift matches the truth d + doffs, so fx b / disparity is
    Middlebury's f b / (d + doffs); without it every depth comes out far too large."""
    from stereocalib.core.images import equalised_principal_points
    from stereocalib.refine.stereo import compute_disparity

    left, right, d = motorcycle["left"], motorcycle["right"], motorcycle["disparity"]
    doffs, fb = MOTORCYCLE["doffs"], MOTORCYCLE["fx"] * MOTORCYCLE["baseline_mm"] / 1000.0
    shifted = compute_disparity(left, equalised_principal_points(right, doffs), max_disparity=185)
    raw = compute_disparity(left, right, max_disparity=185)
    ok = np.isfinite(shifted) & np.isfinite(d)
    assert ok.mean() > 0.3
    assert np.median(np.abs(shifted[ok] - (d[ok] + doffs))) < 0.5
    assert np.median(np.abs(fb / shifted[ok] / (fb / (d[ok] + doffs)) - 1)) < 0.01
    ok_raw = np.isfinite(raw) & np.isfinite(d)
    assert np.median(fb / raw[ok_raw] / (fb / (d[ok_raw] + doffs))) > 1.5  # the bug: depths far too large


def test_predict_with_a_middlebury_calib_uses_doffs_everywhere(motorcycle, tmp_path, capsys):
    """The user's command, `predict im0.png im1.png --calib calib.txt` (+ --cloud): the known values exactly, doffs
    in the diagnostics, and the point cloud's ranges those of the ground truth f b / (d + doffs)."""
    scene = motorcycle["scene"]
    cloud = tmp_path / "cloud.ply"
    code = run(["predict", scene / "im0.png", scene / "im1.png", "--calib", scene / "calib.txt", "--cloud", cloud])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    out = json.loads(captured.out)
    intrinsic, extrinsic = out["intrinsic"], out["extrinsic"]
    assert (intrinsic["fx"], intrinsic["fy"], intrinsic["u0"], intrinsic["v0"]) == (994.978, 994.978, 311.193, 254.877)
    assert extrinsic["baseline"] == pytest.approx(0.193001, rel=1e-12)
    assert out["diagnostics"]["doffs_px"] == 31.086
    assert out["diagnostics"]["source"]["baseline"] == "known"

    from stereocalib.viz import read_ply

    points, _ = read_ply(cloud)
    ranges = np.linalg.norm(points - np.array([extrinsic["x"], extrinsic["y"], extrinsic["z"]]), axis=1)
    d = motorcycle["disparity"]
    v, u = np.nonzero(np.isfinite(d))
    depth = MOTORCYCLE["fx"] * 0.193001 / (d[v, u] + MOTORCYCLE["doffs"])  # x_cam of the truth
    truth = depth * np.sqrt(1 + ((u - MOTORCYCLE["u0"]) ** 2 + (v - MOTORCYCLE["v0"]) ** 2) / MOTORCYCLE["fx"] ** 2)
    assert len(ranges) > 10_000
    assert np.median(ranges) == pytest.approx(np.median(truth), rel=0.10)
    assert np.percentile(ranges, 95) < 1.10 * np.percentile(truth, 99)  # without doffs: up to 2-4x further


def test_predict_and_predict_sequence_report_doffs(tiny):
    from stereocalib.inference.calibrator import Calibrator

    calibrator = Calibrator.load(tiny["ckpt"])
    pair = (str(tiny["left"]), str(tiny["right"]))
    assert "doffs_px" not in calibrator.predict(*pair).diagnostics
    assert calibrator.predict(*pair, doffs=2.5).diagnostics["doffs_px"] == 2.5
    fused, frames = calibrator.predict_sequence([pair, pair], progress=False, doffs=2.5, self_calibrate=False)
    assert fused.diagnostics["doffs_px"] == 2.5 and all(f.calibration.diagnostics["doffs_px"] == 2.5 for f in frames)


# --- 7. COLMAP output folder --------------------------------------------------------------------------------
@pytest.mark.parametrize("existing", [False, True], ids=["new-name", "existing-folder"])
def test_colmap_out_dir_writes_cameras_and_rig_config_and_calib_reads_it_back(tiny, tmp_path, capsys, existing):
    folder = tmp_path / "out" / "colmapdir"
    if existing:
        folder.mkdir(parents=True)
    common = ["predict", tiny["left"], tiny["right"], "--model", tiny["ckpt"]]
    code = run([*common, "--format", "colmap", "--out", folder])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    printed = json.loads(captured.out)
    assert sorted(p.name for p in folder.iterdir()) == ["cameras.txt", "rig_config.json"]
    config = json.loads((folder / "rig_config.json").read_text())
    right = next(c for c in config[0]["cameras"] if not c.get("ref_sensor"))
    assert right["cam_from_rig_translation"] == [-printed["extrinsic"]["baseline"], 0.0, 0.0]
    back = read_calibration(folder)
    assert back.baseline == pytest.approx(printed["extrinsic"]["baseline"], rel=1e-12)
    assert back.fx == pytest.approx(printed["intrinsic"]["fx"], rel=1e-12)

    code = run([*common, "--calib", folder, "--no-refine", "--json"])  # --calib DIR: the baseline comes back
    captured = capsys.readouterr()
    assert code == 0, captured.err
    again = json.loads(captured.out)
    assert again["extrinsic"]["baseline"] == pytest.approx(printed["extrinsic"]["baseline"], rel=1e-12)
    assert again["diagnostics"]["source"]["baseline"] == "known"


def test_colmap_out_file_name_still_writes_cameras_txt_alone(tiny, tmp_path, capsys):
    path = tmp_path / "cameras.txt"
    code = run(["predict", tiny["left"], tiny["right"], "--model", tiny["ckpt"], "--format", "colmap", "--out", path])
    assert code == 0, capsys.readouterr().err
    assert files_below(tmp_path) == ["cameras.txt"] and guess_format(path) == "colmap"


@pytest.mark.parametrize(
    "target, words",
    [
        ("afile/colmapdir", ("afile", "is a file")),  # a parent that is a file
        ("plainfile", ("plainfile", "is a file")),  # a folder name that is an existing file
        ("/dev/full", ("/dev/full",)),
    ],
    ids=["under-a-file", "a-file-named-like-a-folder", "device"],
)
def test_bad_colmap_out_is_one_line_exit_2_and_writes_nothing(tiny, tmp_path, capsys, target, words):
    (tmp_path / "afile").write_text("a regular file")
    (tmp_path / "plainfile").write_text("a regular file")
    out = target if target.startswith("/") else str(tmp_path / target)
    before = files_below(tmp_path)
    code = run(["predict", tiny["left"], tiny["right"], "--model", tiny["ckpt"], "--format", "colmap", "--out", out])
    one_line_error(code, capsys.readouterr().err, *words)
    assert files_below(tmp_path) == before
