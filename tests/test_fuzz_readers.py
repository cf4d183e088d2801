"""Hypothesis fuzz of the calibration-file readers: whatever a file holds, reading it gives a StereoRig or a
one-line StereocalibError, never another exception."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError
from stereocalib.io import FORMATS, read_calibration

NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(-(10**6), 10**6),
    st.sampled_from(["nan", "inf", "-1e400", "1e-400", "", "x", "0x10", "1,5"]),
)
KEYS = ["P0", "P1", "P2", "P3", "P_rect_02", "P_rect_03", "S_rect_02", "R0_rect", "Tr", "K", "D", "R", "T",
        "camera_matrix", "fx", "baseline", "image_width", "image_height", "extrinsic", "intrinsic",
        "1 PINHOLE 640 480"]  # fmt: skip


@st.composite
def kitti_text(draw) -> str:
    lines = draw(st.lists(st.tuples(st.sampled_from(KEYS), st.lists(NUMBER, max_size=14)), max_size=6))
    return "\n".join(f"{k}: {' '.join(str(v) for v in values)}" for k, values in lines)


@st.composite
def cityscapes_json(draw) -> str:
    leaf = st.one_of(NUMBER, st.none(), st.text(max_size=5), st.lists(NUMBER, max_size=3))
    inner = st.dictionaries(st.sampled_from(["fx", "fy", "u0", "v0", "baseline", "x", "y", "z", "pitch", "yaw",
                                             "roll", "sample"]), leaf, max_size=8)  # fmt: skip
    outer = draw(st.dictionaries(st.sampled_from(["extrinsic", "intrinsic", "other"]), st.one_of(inner, leaf),
                                 max_size=3))  # fmt: skip
    return json.dumps(outer, default=str)


@st.composite
def opencv_yaml(draw) -> str:
    rows, cols = draw(st.integers(0, 4)), draw(st.integers(0, 4))
    data = draw(st.lists(NUMBER, max_size=12))
    key = draw(st.sampled_from(["K1", "camera_matrix", "D1", "R", "T", "P1", "image_width", "baseline"]))
    values = ", ".join(map(str, data))
    body = f"{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {values} ]\n"
    return "%YAML:1.0\n---\n" + body * draw(st.integers(1, 3))


TEXTS = st.one_of(kitti_text(), cityscapes_json(), opencv_yaml(), st.text(max_size=200),
                  st.binary(max_size=200).map(lambda b: b.decode("latin-1")))  # fmt: skip


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=TEXTS, suffix=st.sampled_from([".txt", ".json", ".yaml", ".yml", ".xml", ""]),
       format=st.sampled_from([None, *FORMATS]))  # fmt: skip
def test_any_file_reads_as_a_rig_or_a_one_line_error(tmp_path_factory, text, suffix, format):
    path = tmp_path_factory.mktemp("fuzz") / f"calib{suffix}"
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    try:
        rig = read_calibration(path, format)
    except StereocalibError as e:
        assert "\n" not in str(e).strip() and str(e)
        return
    assert isinstance(rig, StereoRig)
