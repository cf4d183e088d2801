"""The command line: the demo runs, user errors are one line with exit code 2."""

from __future__ import annotations

import subprocess
import sys


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "stereocalib", *args], capture_output=True, text=True, timeout=300)


def test_demo_runs():
    r = run_cli("demo")
    assert r.returncode == 0, r.stderr
    assert "back-projects to (20.000000, 0.000000, 0.000000) m" in r.stdout


def test_no_command_prints_help_and_fails():
    r = run_cli()
    assert r.returncode == 2 and "usage" in r.stderr
