"""A new user's first hour with known values (issue 29): valid input in every mode must finish, and what was given
must be what comes back — a sequence with every intrinsic known, a known fx alone, units, repeated options."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from PIL import Image

from stereocalib.inference.known import implied_known, parse_known, unit_warnings

#: --known subsets a user gives (command-line units: px, m, degrees), from nothing to everything.
SUBSETS = (
    (),
    ("fx",),
    ("fy",),
    ("fx", "fy"),
    ("u0", "v0"),
    ("fx", "u0", "v0"),
    ("fx", "fy", "u0", "v0"),
    ("baseline",),
    ("height",),
    ("fx", "baseline"),
    ("fx", "fy", "u0", "v0", "baseline"),
    ("fx", "fy", "u0", "v0", "height"),
    ("pitch", "roll"),
    ("fx", "fy", "u0", "v0", "baseline", "height", "pitch", "yaw", "roll", "tx", "ty"),
)


def _rendered_drive(frames=range(9, 13), size=(256, 128)):
    """Frames across the turn of the engine's drive 3: [(left, right)] uint8 and the rig's truth."""
    from stereocalib.synth.render import render_sample

    samples = [render_sample("drive", 3, k, size=size) for k in frames]
    return [(s.left, s.right) for s in samples], samples[0].rig


@pytest.fixture(scope="module")
def drive():
    return _rendered_drive()


@pytest.fixture(scope="module")
def calibrator():
    from stereocalib.inference.calibrator import Calibrator

    return Calibrator.load()


def _known_text(names, rig) -> str:
    values = {n: getattr(rig, "tz" if n == "height" else n) for n in names}
    return ",".join(f"{n}={math.degrees(v) if n in ('pitch', 'yaw', 'roll') else v!r}" for n, v in values.items())


def _cli(*args, cwd=None):
    cmd = [sys.executable, "-m", "stereocalib", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def drive_folders(tmp_path_factory, drive):
    root = tmp_path_factory.mktemp("drive")
    for side in ("L", "R"):
        (root / side).mkdir()
    for k, (left, right) in enumerate(drive[0]):
        Image.fromarray(left).save(root / "L" / f"{k:06d}.png")
        Image.fromarray(right).save(root / "R" / f"{k:06d}.png")
    return root


def test_a_sequence_with_every_intrinsic_known_finishes(drive_folders, drive, tmp_path):
    """The user's command that crashed (`zero-size array to reduction operation maximum`): a sequence with its
    intrinsics known, from --known and from a KITTI calib file; nothing is left to self-calibrate."""
    rig = drive[1]
    text = _known_text(("fx", "fy", "u0", "v0", "baseline"), rig)
    calib = tmp_path / "calib.txt"
    r = _cli("predict", "--left-dir", drive_folders / "L", "--right-dir", drive_folders / "R", "--known", text,
             "--json")  # fmt: skip
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    result = json.loads(r.stdout)
    assert result["intrinsic"]["fx"] == rig.fx and result["extrinsic"]["baseline"] == rig.baseline
    assert result["diagnostics"]["self_calibration"]["skipped"] == "all intrinsics known"
    from stereocalib.io import write_calibration

    write_calibration(rig, calib, "kitti", width=256, height=128)
    r = _cli("predict", "--left-dir", drive_folders / "L", "--right-dir", drive_folders / "R", "--calib", calib,
             "--json")  # fmt: skip
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert math.isclose(json.loads(r.stdout)["intrinsic"]["fy"], rig.fy, rel_tol=1e-6)


def test_a_known_fx_alone_means_square_pixels(calibrator, drive):
    """fx given, fy not: fy = fx (not the network's fy), said in the source; --square-pixels carries it too."""
    (left, right), rig = drive[0][0], drive[1]
    for square in (False, True):
        result = calibrator.predict(left, right, known={"fx": rig.fx}, square_pixels=square)
        assert result.rig.fy == rig.fx and result.sigma["fy"] == 0.0
        assert result.diagnostics["source"]["fy"] == "known fx (square pixels)"
    result = calibrator.predict(left, right, known={"fy": rig.fy})
    assert result.rig.fx == rig.fy and result.diagnostics["source"]["fx"] == "known fy (square pixels)"
    both = calibrator.predict(left, right, known={"fx": rig.fx, "fy": 1.1 * rig.fx})  # non-square: given both
    assert both.rig.fy == 1.1 * rig.fx


def test_a_known_fx_alone_gives_the_height_with_the_baseline(calibrator, drive):
    """The user's case: fx and the baseline known, the pair refined: the height and roll are the rig's, not the
    3.9 m / 6.6 deg that the network's fy gave."""
    (left, right), rig = drive[0][0], drive[1]
    result = calibrator.predict(left, right, refine=True, known={"fx": rig.fx, "baseline": rig.baseline})
    assert abs(result.rig.tz - rig.tz) < 0.15 * rig.tz, (result.rig.tz, rig.tz)
    assert abs(math.degrees(result.rig.roll - rig.roll)) < 1.5


def test_a_network_far_from_a_known_value_is_a_contradiction_said_aloud(calibrator, drive):
    (left, right), rig = drive[0][0], drive[1]
    result = calibrator.predict(left, right, known={"fx": 4.0 * rig.fx})
    assert any("contradicts the known" in w and "fx" in w for w in result.warnings), result.warnings
    plain = calibrator.predict(left, right, known={"fx": rig.fx})
    assert not any("contradicts" in w for w in plain.warnings)


def test_values_in_the_wrong_unit_are_warned_and_refused_under_strict(tmp_path):
    assert unit_warnings({"baseline": 532.7}, 1241) and "millimetres" in unit_warnings({"baseline": 532.7}, 1241)[0]
    assert unit_warnings({"tz": 1650.0}, 1241)
    assert unit_warnings({"fx": 4.0}, 1241) and unit_warnings({"fx": 40000.0}, 1241)
    assert not unit_warnings({"baseline": 0.5327, "tz": 1.65, "fx": 721.5, "fy": 721.5}, 1241)
    from stereocalib.assets import example_files

    left, right = example_files()["left"], example_files()["right"]
    out = tmp_path / "calib.json"
    r = _cli("predict", left, right, "--known", "baseline=532.7", "--no-refine", "--json")
    assert r.returncode == 0 and "millimetres" in r.stderr, r.stderr
    r = _cli("predict", left, right, "--known", "baseline=532.7", "--strict", "--out", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "millimetres" in r.stderr, r.stderr
    assert not out.exists()


def test_repeated_known_options_merge_and_other_repeats_are_refused(tmp_path):
    from stereocalib.assets import example_files

    left, right = example_files()["left"], example_files()["right"]
    r = _cli("predict", left, right, "--known", "fx=300", "--known", "baseline=0.5", "--no-refine", "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert result["intrinsic"]["fx"] == 300 and result["extrinsic"]["baseline"] == 0.5
    r = _cli("predict", left, right, "--known", "fx=300", "--known", "fx=310")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "give it once" in r.stderr
    out = tmp_path / "a.json"
    r = _cli("predict", left, right, "--out", out, "--out", tmp_path / "b.json")
    assert r.returncode == 2 and "given twice" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def _check_given(result, known, implied):
    """What was given comes back exactly, the rest is finite, the JSON is valid."""
    for name, value in {**known, **implied}.items():
        assert getattr(result.rig, name) == value, name
        assert result.sigma[name] == 0.0, name
    values = result.rig.to_dict()
    assert all(math.isfinite(values[n]) for n in ("fx", "fy", "u0", "v0", "baseline", "tz", "pitch", "roll")), values
    json.dumps(result.to_json(), allow_nan=False)


@pytest.mark.parametrize("refine", [False, True], ids=["network", "refine"])
def test_every_known_subset_finishes_on_a_pair_and_a_sequence(calibrator, drive, refine):
    """The reliability matrix of valid input: every --known subset x {pair, sequence} x {refine, not} finishes,
    returns what was given exactly, and with intrinsics and baseline known gives the rig's height."""
    frames, rig = drive
    for names in SUBSETS:
        known = parse_known(_known_text(names, rig)) if names else {}
        values, implied = implied_known(known)
        implied = {n: values[n] for n in implied}
        pair = calibrator.predict(*frames[0], refine=refine, known=known)
        sequence, _ = calibrator.predict_sequence(frames, progress=False, refine=refine, known=known)
        for result in (pair, sequence):
            _check_given(result, known, implied)
            if refine and {"fx", "baseline"} <= set(known) and "tz" not in known:
                assert abs(result.rig.tz - rig.tz) < 0.15 * rig.tz, (names, result.rig.tz, rig.tz)


@pytest.mark.parametrize("fmt", ["cityscapes", "kitti", "kitti-raw", "opencv", "colmap", "ros", "kalibr"])
def test_a_calibration_file_of_every_format_calibrates_a_pair_and_a_sequence(calibrator, drive, tmp_path, fmt):
    """--calib with the rig written in every format the package writes: the intrinsics (and where the format holds
    it, the baseline) come back exactly in both modes, with and without the geometry, and the height is the rig's
    when intrinsics and baseline are known."""
    from stereocalib.inference.known import known_from_file
    from stereocalib.io import write_calibration

    frames, rig = drive
    target = tmp_path / ("out" if fmt in ("ros", "colmap") else f"calib.{'json' if fmt == 'cityscapes' else 'yml'}")
    if fmt in ("kitti", "kitti-raw", "kalibr"):
        target = tmp_path / ("calib.txt" if fmt != "kalibr" else "camchain.yaml")
    write_calibration(rig, target, fmt, width=256, height=128)
    known = known_from_file(target)
    assert {"fx", "fy", "u0", "v0"} <= set(known), (fmt, known)
    for refine in (False, True):
        pair = calibrator.predict(*frames[0], refine=refine, known=known)
        sequence, _ = calibrator.predict_sequence(frames, progress=False, refine=refine, known=known)
        for result in (pair, sequence):
            _check_given(result, known, {})
            if refine and "baseline" in known and "tz" not in known:
                assert abs(result.rig.tz - rig.tz) < 0.15 * rig.tz, (fmt, result.rig.tz, rig.tz)


def test_a_contradiction_is_said_only_while_the_network_still_decides_something():
    """With fx, fy, u0, v0 and the baseline all known the network decides nothing that matters: no warning (a
    real KITTI pair with its calibration stays quiet); with the baseline still the network's, the warning names it."""
    from stereocalib.inference.known import contradiction_warnings

    network, sigma = {"fx": 245.0, "fy": 245.0, "u0": 600.0, "v0": 180.0}, {"fx": 50.0, "fy": 50.0}
    everything = {"fx": 718.9, "fy": 718.9, "u0": 607.2, "v0": 185.2, "baseline": 0.537}
    assert contradiction_warnings(network, sigma, everything) == []
    found = contradiction_warnings(network, sigma, {"fx": 718.9, "fy": 718.9, "u0": 607.2, "v0": 185.2})
    assert len(found) == 2 and all("baseline from the network are suspect" in w for w in found)
