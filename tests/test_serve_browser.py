"""`stereocalib serve` in a real browser: headless Chromium opens /?example and the page shows the calibration.

Skipped without the [demo] extra (gradio, gradio_client) or without chromium on PATH. The server runs in a
subprocess on 127.0.0.1 at a free port; the browser is driven by docs/make_serve_screenshot.py's DevTools client
(loaded from that file). The whole module is bounded by TOTAL_TIMEOUT_S; both processes are stopped at its end.
"""

from __future__ import annotations

import importlib.util
import io
import shutil
import time
from pathlib import Path

import pytest

pytest.importorskip("gradio")
pytest.importorskip("gradio_client")
if shutil.which("chromium") is None:
    pytest.skip("no chromium on PATH", allow_module_level=True)

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "make_serve_screenshot.py"
WIDTH, HEIGHT = 1024, 768
TOTAL_TIMEOUT_S = 170  # server start, page load and calibration together
SERVER_TIMEOUT_S = 90


def load_script():
    spec = importlib.util.spec_from_file_location("make_serve_screenshot", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rendered():
    """(the page's text, a PNG screenshot) of /?example once its parameter table and result picture are shown."""
    shot = load_script()
    deadline = time.monotonic() + TOTAL_TIMEOUT_S
    with (
        shot.serve(timeout=SERVER_TIMEOUT_S) as url,
        shot.HeadlessChromium(binary=shutil.which("chromium"), width=WIDTH, height=HEIGHT) as browser,
    ):
        browser.navigate(url + "?example")
        browser.wait_for(shot.RESULT_READY_JS, timeout=max(10.0, deadline - time.monotonic()))
        text = browser.text()
        png = browser.screenshot()
    return text, png


def test_the_example_page_shows_the_parameter_table(rendered):
    text, _ = rendered
    for word in ("fx", "source", "network"):
        assert word in text, f"{word!r} not on the page:\n{text}"


def test_the_screenshot_is_the_rendered_page(rendered):
    from PIL import Image

    _, png = rendered
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    with Image.open(io.BytesIO(png)) as image:
        image.load()
        assert image.format == "PNG" and image.size == (WIDTH, HEIGHT)
        assert image.convert("RGB").getcolors(maxcolors=256) is None  # over 256 colours: pictures, not a blank page
