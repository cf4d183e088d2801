"""Test-suite settings.

Hypothesis draws the same examples on every run (``derandomize``), so a CI run is reproducible and a red one is
not a dice roll; ``HYPOTHESIS_PROFILE=explore make test`` draws new random examples (and 10x as many) to hunt for
cases the fixed ones miss — when it finds one, add it to the test as an ``@example``.

``STEREOCALIB_CORE_TESTS=1`` (`make test-core`: a venv with the core install alone, no PyTorch) collects only the
files in :data:`CORE_TESTS`, the inference tests that must pass without torch; a torch import creeping into
inference fails them there.
"""

from __future__ import annotations

import os
from pathlib import Path

from hypothesis import settings

#: Test files whose tests run in the core install (no torch, no training stack; hypothesis and pytest added).
CORE_TESTS = {
    "test_core_install.py",
    "test_checks.py",
    "test_counted_warnings.py",
    "test_inputs.py",
    "test_io_formats.py",
    "test_io_writers.py",
    "test_known.py",
    "test_lens.py",
    "test_rawrig.py",
    "test_rectify_cli.py",
    "test_raw_cli.py",
    "test_viz.py",
}


def pytest_ignore_collect(collection_path: Path, config) -> bool | None:
    """In a core-only run, skip the test files outside :data:`CORE_TESTS`."""
    if os.environ.get("STEREOCALIB_CORE_TESTS") != "1" or collection_path.suffix != ".py":
        return None
    return True if collection_path.name.startswith("test_") and collection_path.name not in CORE_TESTS else None


settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
