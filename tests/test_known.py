"""Known values: parsing (units, aliases, errors), exact return with sigma 0, and the geometry they unlock —
checked on the bundled example against its true calibration and on real KITTI frames (skipped when absent)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from stereocalib.assets import example_files
from stereocalib.cli import main
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibrator import Calibrator
from stereocalib.inference.known import check_known, merge_known, parse_known
from stereocalib.io import cityscapes

KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "kitti_odometry_00"


def test_parse_known_units_and_aliases():
    known = parse_known("fx=721.5, fy=721.5,u0=609.6,v0=172.9,baseline=0.5327,height=1.65,pitch=1.5")
    assert known == pytest.approx(
        {"fx": 721.5, "fy": 721.5, "u0": 609.6, "v0": 172.9, "baseline": 0.5327, "tz": 1.65, "pitch": math.radians(1.5)}
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("focal=700", "unknown parameter 'focal'"),
        ("fx=abc", "not a number"),
        ("fx=-700", "must be > 0"),
        ("baseline=0", "must be > 0"),
        ("fx=nan", "finite"),
        ("fx", "NAME=VALUE"),
        ("", "no NAME=VALUE"),
        ("fx=700,fx=710", "given twice"),
        ("tz=1.5,height=1.6", "given twice with different values"),
        ("fx=700,fy=70", "pixel aspect"),
    ],
)
def test_parse_known_errors(text, message):
    with pytest.raises(StereocalibError, match=message):
        parse_known(text)


@given(st.text(max_size=60))
@example("0\n0=")  # a line break inside a name (found by hypothesis in CI-like runs)
@example("fx\n=1,fx\n=2")
def test_parse_known_never_crashes(text):
    try:
        known = parse_known(text)
    except StereocalibError as e:
        assert "\n" not in str(e)
        return
    assert all(math.isfinite(v) for v in known.values())


def test_merge_known_refuses_contradictions():
    assert merge_known(("a", {"fx": 700.0}), ("b", {"fx": 700.0, "tz": 1.5})) == {"fx": 700.0, "tz": 1.5}
    with pytest.raises(StereocalibError, match="fx"):
        merge_known(("--calib x", {"fx": 700.0}), ("--known", {"fx": 720.0}))
    with pytest.raises(StereocalibError, match="unknown parameter"):
        check_known({"zoom": 2.0})


@pytest.fixture(scope="module")
def example():
    files = example_files()
    return files, cityscapes.read(files["camera"]), Calibrator.load()


def test_known_values_come_back_exactly_with_sigma_zero(example):
    files, truth, cal = example
    known = {"fx": truth.fx, "baseline": truth.baseline, "yaw": truth.yaw}
    result = cal.predict(files["left"], files["right"], known=known)
    for name, value in known.items():
        assert getattr(result.rig, name) == value and result.sigma[name] == 0.0
        assert result.diagnostics["source"][name] == "known"
    assert result.diagnostics["source"]["v0"] == "network" and result.sigma["v0"] > 0


def test_known_intrinsics_and_baseline_give_the_height_from_the_ground(example):
    files, truth, cal = example
    plain = cal.predict(files["left"], files["right"], refine=True)
    known = {k: getattr(truth, k) for k in ("fx", "fy", "u0", "v0", "baseline")}
    informed = cal.predict(files["left"], files["right"], refine=True, known=known)
    assert informed.diagnostics["refine"]["used"]
    assert informed.diagnostics["source"]["tz"] == "ground plane + network"
    assert abs(informed.rig.tz - truth.tz) < 0.05  # measured: 1.1 cm
    # What the known values buy is certainty: the height's sigma shrinks (measured: 2.0 cm against 24 cm).
    assert informed.sigma["tz"] < 0.25 * plain.sigma["tz"]
    assert abs(informed.rig.pitch - truth.pitch) < math.radians(0.3)


def test_a_known_height_gives_the_baseline(example):
    files, truth, cal = example
    known = {k: getattr(truth, k) for k in ("fx", "fy", "u0", "v0", "tz")}
    result = cal.predict(files["left"], files["right"], refine=True, known=known)
    assert result.rig.tz == truth.tz and result.diagnostics["source"]["baseline"] == "ground plane + known height"
    assert result.rig.baseline == pytest.approx(truth.baseline, rel=0.05)


def test_cli_known_and_calib_agree_and_strict(example, tmp_path, capsys):
    files, truth, _ = example
    calib = tmp_path / "known.json"
    cityscapes.write(truth.replace(tx=float("nan"), ty=float("nan"), tz=float("nan"), pitch=float("nan"),
                                   yaw=float("nan"), roll=float("nan")), calib)  # fmt: skip
    text = ",".join(f"{k}={getattr(truth, k)!r}" for k in ("fx", "fy", "u0", "v0", "baseline"))
    outs = []
    for option in (["--known", text], ["--calib", str(calib)]):
        assert main(["predict", files["left"], files["right"], "--json", *option]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0]["extrinsic"] == outs[1]["extrinsic"] and outs[0]["intrinsic"]["fx"] == truth.fx
    assert outs[0]["diagnostics"]["source"]["fx"] == "known" and outs[0]["uncertainty"]["fx"] == 0.0
    assert main(["predict", files["left"], files["right"], "--calib", str(calib), "--known", "fx=1.0"]) == 2
    assert "give it once" in capsys.readouterr().err


@pytest.mark.skipif(not KITTI.is_dir(), reason="real KITTI frames not beside the checkout")
@pytest.mark.parametrize("frame", ["000000", "000002", "000004"])
def test_kitti_height_from_the_published_intrinsics_and_baseline(frame, capsys):
    """KITTI's camera is mounted about 1.65 m above the road (the set-up's published height)."""
    left, right = KITTI / "image_2" / f"{frame}.png", KITTI / "image_3" / f"{frame}.png"
    assert main(["predict", str(left), str(right), "--calib", str(KITTI / "calib.txt"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["intrinsic"]["fx"] == pytest.approx(718.856) and out["extrinsic"]["baseline"] == pytest.approx(
        0.5323, abs=1e-4
    )
    assert out["extrinsic"]["z"] == pytest.approx(1.65, abs=0.05) and out["diagnostics"]["refine"]["used"]


def test_square_pixels_fuses_fx_and_fy_and_centred_fixes_the_principal_point(example):
    files, truth, cal = example
    plain = cal.predict(files["left"], files["right"])
    square = cal.predict(files["left"], files["right"], square_pixels=True, centred=True)
    rig, s = plain.rig, plain.sigma
    w_fx, w_fy = s["fx"] ** -2, s["fy"] ** -2
    assert square.rig.fx == square.rig.fy == pytest.approx((w_fx * rig.fx + w_fy * rig.fy) / (w_fx + w_fy))
    assert square.sigma["fx"] == pytest.approx((w_fx + w_fy) ** -0.5)
    assert square.sigma["fx"] < min(s["fx"], s["fy"])
    assert (square.rig.u0, square.rig.v0) == (447 / 2, 223 / 2) and square.sigma["u0"] == 0.0
    assert square.diagnostics["source"]["u0"] == "centred"
    # A known fx wins over the fused one.
    known = cal.predict(files["left"], files["right"], square_pixels=True, known={"fx": 350.0, "fy": 350.0})
    assert known.rig.fx == known.rig.fy == 350.0
