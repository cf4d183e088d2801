"""User image input: formats converted, bad files rejected with one-line errors; sequence pairing by name."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from stereocalib.core.images import read_pair, read_rgb
from stereocalib.errors import StereocalibError
from stereocalib.inference.sequence import match_pairs


def save(path, arr, mode=None):
    Image.fromarray(arr, mode=mode).save(path)
    return path


def test_formats_are_converted_to_rgb(tmp_path):
    rng = np.random.default_rng(0)
    gray = rng.integers(0, 255, (40, 50), dtype=np.uint8)
    rgba = rng.integers(0, 255, (40, 50, 4), dtype=np.uint8)
    g = read_rgb(save(tmp_path / "g.png", gray))
    assert g.shape == (40, 50, 3) and (g[..., 0] == gray).all() and (g[..., 2] == gray).all()
    a = read_rgb(save(tmp_path / "a.png", rgba))
    assert a.shape == (40, 50, 3) and (a == rgba[..., :3]).all()
    deep = (rng.integers(0, 65535, (40, 50))).astype(np.uint16)
    d = read_rgb(save(tmp_path / "d.png", deep))
    assert d.shape == (40, 50, 3) and d.dtype == np.uint8
    j = read_rgb(save(tmp_path / "c.jpg", rgba[..., :3]))
    assert j.shape == (40, 50, 3)


@pytest.mark.parametrize("case", ["missing", "folder", "not_image", "truncated"])
def test_bad_files(tmp_path, case):
    path = tmp_path / "x.png"
    if case == "folder":
        path.mkdir()
    elif case == "not_image":
        path.write_text("hello")
    elif case == "truncated":
        save(path, np.zeros((64, 64, 3), np.uint8))
        path.write_bytes(path.read_bytes()[:60])
    with pytest.raises(StereocalibError) as e:
        read_rgb(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_pair_checks(tmp_path):
    a = save(tmp_path / "a.png", np.zeros((40, 50, 3), np.uint8))
    b = save(tmp_path / "b.png", np.zeros((40, 52, 3), np.uint8))
    tiny = save(tmp_path / "t.png", np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(StereocalibError, match="differ in size"):
        read_pair(a, b)
    with pytest.raises(StereocalibError, match="too small"):
        read_pair(tiny, tiny)
    left, right = read_pair(a, a)
    assert left.shape == right.shape == (40, 50, 3)


def test_match_pairs_by_name(tmp_path):
    img = np.zeros((40, 50, 3), np.uint8)
    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    for i in range(3):
        save(tmp_path / "L" / f"aachen_000000_00001{i}_leftImg8bit.png", img)
        save(tmp_path / "R" / f"aachen_000000_00001{i}_rightImg8bit.png", img)
    (tmp_path / "L" / "notes.txt").write_text("ignored")
    pairs = match_pairs(tmp_path / "L", tmp_path / "R")
    assert [p[1].name[:20] for p in pairs] == [p[2].name[:20] for p in pairs]
    assert len(pairs) == 3
    assert len(match_pairs(str(tmp_path / "L" / "*_00001[01]_*.png"), str(tmp_path / "R" / "*_00001[01]_*.png"))) == 2
    save(tmp_path / "R" / "aachen_000000_000099_rightImg8bit.png", img)
    with pytest.raises(StereocalibError, match="1 right frame"):
        match_pairs(tmp_path / "L", tmp_path / "R")
    (tmp_path / "E").mkdir()
    with pytest.raises(StereocalibError, match="no image files"):
        match_pairs(tmp_path / "E", tmp_path / "R")
    with pytest.raises(StereocalibError, match="no such folder"):
        match_pairs(tmp_path / "nope", tmp_path / "R")
