"""`stereocalib generate`: option checking, summary line, resume and refusal through the command line."""

import pytest

import stereocalib.synth.writer as ds
from stereocalib.cli import main
from stereocalib.cli.generate import parse_size
from stereocalib.datasets.synthetic import SyntheticDataset
from test_synth_dataset import fake_render


@pytest.fixture
def fake(monkeypatch):
    monkeypatch.setattr(ds, "_default_render", lambda: fake_render)


def generate(*extra: str) -> int:
    return main(["generate", "--quiet", *extra])


def test_parse_size():
    assert parse_size("224x112") == (224, 112)
    assert parse_size(" 32 X 16 ") == (32, 16)


@pytest.mark.parametrize(
    "options, word",
    [
        (["--size", "224by112"], "--size"),
        (["--size", "0x10"], "--size"),
        (["--pairs", "zero"], "--pairs"),
        (["--pairs", "0"], "--pairs"),
        (["--workers", "0"], "--workers"),
        (["--seed", "-1"], "--seed"),
        (["--split", "scenes"], "split protocol"),
        (["--preset", "moon"], "unknown preset"),
    ],
)
def test_bad_options_are_one_line_errors(tmp_path, capsys, fake, options, word):
    args = {"--pairs": "2", "--out": str(tmp_path / "d"), "--size": "12x8"}
    for key, value in zip(options[::2], options[1::2]):
        args[key] = value
    rc = generate(*[x for kv in args.items() for x in kv])
    err = capsys.readouterr().err
    assert rc == 2 and word in err and err.count("\n") == 1 and err.startswith("stereocalib generate: error:")
    assert not (tmp_path / "d").exists()


def test_generate_resume_and_refuse(tmp_path, capsys, fake):
    out = str(tmp_path / "d")
    assert generate("--pairs", "6", "--size", "12x8", "--seed", "5", "--workers", "2", "--out", out) == 0
    line = capsys.readouterr().out
    assert line.count("\n") == 1 and "6 pairs (6 rendered, 0 already there)" in line and "train" in line
    assert len(SyntheticDataset(out)) == 6
    assert generate("--pairs", "6", "--size", "12x8", "--seed", "5", "--out", out) == 0
    assert "(0 rendered, 6 already there)" in capsys.readouterr().out
    assert generate("--pairs", "6", "--size", "12x8", "--seed", "6", "--out", out) == 2
    err = capsys.readouterr().err
    assert out in err and "seed 5 (asked 6)" in err and err.count("\n") == 1


def test_generate_from_reuses_images_under_another_split(tmp_path, capsys, fake):
    src, out = str(tmp_path / "episodes"), str(tmp_path / "frames")
    assert generate("--pairs", "20", "--size", "12x8", "--split", "episodes", "--out", src) == 0
    capsys.readouterr()
    assert generate("--from", src, "--split", "frames", "--out", out) == 0
    assert "20 pairs (0 rendered" in capsys.readouterr().out
    assert ds.read_meta(out)["split"]["protocol"] == "frames" and len(SyntheticDataset(out)) == 20
    assert generate("--split", "frames", "--out", str(tmp_path / "x")) == 2
    assert "--pairs is required" in capsys.readouterr().err
    assert generate("--from", str(tmp_path / "nowhere"), "--out", str(tmp_path / "y")) == 2
    assert "no such dataset folder" in capsys.readouterr().err


def test_progress_bar_on_stderr(tmp_path, capsys, fake):
    assert main(["generate", "--pairs", "3", "--size", "12x8", "--out", str(tmp_path / "d")]) == 0
    assert "3/3" in capsys.readouterr().err


def test_generate_with_the_real_renderer(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        generate("--pairs", "2", "--size", "32x16", "--antialias", "1", "--split", "episodes", "--out", str(out)) == 0
    )
    assert "2 pairs (2 rendered" in capsys.readouterr().out
    meta = ds.read_meta(out)
    assert (meta["preset"], meta["size"], meta["antialias"], meta["split"]["protocol"]) == (
        "driving",
        [32, 16],
        1,
        "episodes",
    )
    assert len(ds.read_labels(out)) == 2
