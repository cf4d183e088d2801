"""The command line: the demo runs, user errors are one line with exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stereocalib", *args], capture_output=True, text=True, timeout=300)


def test_demo_calibrates_the_bundled_pair_with_the_shipped_model():
    r = run_cli("demo")
    assert r.returncode == 0, r.stderr
    assert "the bundled 448x224 pair" in r.stdout and "model shipped" in r.stdout
    rows = {line.split()[0]: line.split() for line in r.stdout.splitlines()[2:14]}
    assert set(rows) >= {"fx", "baseline", "pitch", "tz", "hfov"}
    # estimate, 1-sigma, truth, error: the printed error is estimate - truth
    fx = rows["fx"]
    assert float(fx[4]) == pytest.approx(float(fx[1]) - float(fx[3]), abs=2e-3)


def test_no_command_prints_help_and_fails():
    r = run_cli()
    assert r.returncode == 2 and "usage" in r.stderr
