"""`stereocalib serve`: the gradio page and its /calibrate endpoint (the [demo] extra; skipped without it).

A real server runs in a subprocess on 127.0.0.1 at a free port for the module, and gradio_client calls it.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("gradio")
gradio_client = pytest.importorskip("gradio_client")

from stereocalib.assets import example_files  # noqa: E402

HOST = "127.0.0.1"
#: The screenshot script owns the one "start stereocalib serve and wait for it" routine; the tests reuse it.
SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "make_serve_screenshot.py"


def _script():
    spec = importlib.util.spec_from_file_location("make_serve_screenshot", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def server():
    """`stereocalib serve` on a free port of 127.0.0.1; its URL. Shut down at the end of the module."""
    with _script().serve(timeout=120) as url:
        yield url


@pytest.fixture(scope="module")
def client(server):
    return gradio_client.Client(server, verbose=False)


def test_calibrate_endpoint_returns_the_calibration_json(client):
    files = example_files()
    handle = gradio_client.handle_file
    result = client.predict(handle(files["left"]), handle(files["right"]), "", api_name="/calibrate")
    assert isinstance(result, dict)
    assert result["intrinsic"]["fx"] > 0 and result["extrinsic"]["baseline"] > 0
    assert isinstance(result["warnings"], list)
    assert result["image_size"] == {"width": 448, "height": 224}
    assert set(result["uncertainty"]) >= {"fx", "baseline", "pitch"}
    assert "refine" in result["diagnostics"]  # the endpoint refines with the ground plane
    json.dumps(result, allow_nan=False)  # JSON-safe: no NaN anywhere


def test_known_values_come_back_exactly(client):
    files = example_files()
    handle = gradio_client.handle_file
    result = client.predict(handle(files["left"]), handle(files["right"]), "fx=400,pitch=1", api_name="/calibrate")
    assert result["intrinsic"]["fx"] == 400.0
    assert result["extrinsic"]["pitch"] == pytest.approx(math.radians(1.0))
    assert result["uncertainty"]["fx"] == 0.0


def test_bad_inputs_are_one_line_errors_and_the_server_keeps_serving(client, tmp_path):
    from gradio_client.exceptions import AppError
    from PIL import Image

    files = example_files()
    handle = gradio_client.handle_file
    text = tmp_path / "notes.txt"
    text.write_text("not an image\n")
    wide = tmp_path / "wide.png"
    Image.new("L", (16400, 40)).save(wide)  # over MAX_SIDE
    small = tmp_path / "small.png"
    Image.new("RGB", (200, 100)).save(small)
    cases = [
        ((text, files["right"], ""), "not an image"),
        ((wide, files["right"], ""), "too large"),
        ((small, files["right"], ""), "differ in size"),
        ((files["left"], files["right"], "fx=abc"), "not a number"),
    ]
    for (left, right, known), expected in cases:
        with pytest.raises(AppError) as info:
            client.predict(handle(str(left)), handle(str(right)), known, api_name="/calibrate")
        message = str(info.value)
        assert expected in message and "\n" not in message.strip(), message
        assert "Traceback" not in message
    result = client.predict(handle(files["left"]), handle(files["right"]), "", api_name="/calibrate")
    assert result["intrinsic"]["fx"] > 0


def test_the_text_file_error_names_the_upload(client, tmp_path):
    from gradio_client.exceptions import AppError

    text = tmp_path / "notes.txt"
    text.write_text("not an image\n")
    handle = gradio_client.handle_file
    with pytest.raises(AppError, match=r"left image 'notes\.txt': cannot read"):
        client.predict(handle(str(text)), handle(example_files()["right"]), "", api_name="/calibrate")


def test_only_the_calibrate_endpoint_is_public(client):
    assert list(client.view_api(print_info=False, return_format="dict")["named_endpoints"]) == ["/calibrate"]


def test_page_serves_html(server):
    with urllib.request.urlopen(server, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read(4096).lower()


def test_page_outputs_table_warnings_picture_and_files_in_every_format():
    from stereocalib import web
    from stereocalib.inference.calibrator import Calibrator
    from stereocalib.io import FORMATS, read_calibration

    files = example_files()
    calibrator = Calibrator.load()
    table, warnings, picture, calibration, path, state = web.calibrate_page(
        files["left"], files["right"], "", True, "cityscapes", calibrator=calibrator
    )
    assert [row[0] for row in table][:3] == ["fx", "fy", "u0"] and table[-1][0] == "hfov"
    assert all(len(row) == len(web.TABLE_HEADERS) for row in table)
    pitch = next(row for row in table if row[0] == "pitch")
    assert pitch[3] == "deg"
    assert float(pitch[1]) == pytest.approx(math.degrees(calibration["extrinsic"]["pitch"]), abs=1e-3)
    assert "ground plane" in next(row for row in table if row[0] == "tz")[4]
    assert isinstance(warnings, str) and warnings
    assert picture.shape == (224, 448, 3)
    assert state == calibration
    assert json.loads(open(path).read())["intrinsic"]["fx"] == calibration["intrinsic"]["fx"]
    for format in FORMATS:
        rig = read_calibration(web.calibration_file(calibration, format), format)
        assert rig.fx == pytest.approx(calibration["intrinsic"]["fx"], rel=1e-6)


def test_serve_help_loads_no_heavy_module():
    code = (
        "import sys\n"
        "from stereocalib.cli import main\n"
        "try:\n    main(['serve', '--help'])\nexcept SystemExit as e:\n    assert e.code == 0, e.code\n"
        "print('HEAVY', sorted(m for m in ('gradio', 'torch', 'numpy') if m in sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "--host" in r.stdout and "--port" in r.stdout
    assert "HEAVY []" in r.stdout


def test_serve_rejects_a_bad_port():
    r = subprocess.run(
        [sys.executable, "-m", "stereocalib", "serve", "--port", "70000"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2 and "not a port number" in r.stderr and "Traceback" not in r.stderr
