"""Running stereocalib in a subprocess where some packages cannot be imported, as if they were not installed.

``run_blocked(blocked, [argv, ...])`` runs each argv through ``stereocalib.cli.main`` in one fresh interpreter whose
import system refuses the top-level packages ``blocked``; ``run_blocked(blocked, code=...)`` runs Python code there.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterable, Sequence

#: What calibrating must not need beyond the core install: the training stack ([train], [bench], [pretrained]).
HEAVY = ("lightning", "pandas", "matplotlib", "skimage", "tensorboard", "kornia", "timm", "torchvision")
#: PyTorch and what builds on it or only its backend reads ([torch], [onnx], the renderer's numba).
TORCH_STACK = ("torch", "torchvision", "lightning", "timm", "kornia", "safetensors", "onnx", "numba")
#: Everything beyond the core install.
NO_TORCH = (*HEAVY, *TORCH_STACK)

_PRELUDE = """
import importlib.abc, json, sys
BLOCKED = set(json.loads(sys.argv[1]))
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError("blocked for this test: " + name, name=name)
sys.meta_path.insert(0, Blocker())
"""
_COMMANDS = """
from stereocalib.cli import main
codes = [main(argv) for argv in json.loads(sys.argv[2])]
print("EXIT CODES " + json.dumps(codes), file=sys.stderr)
sys.exit(max(codes))
"""


def run_blocked(
    blocked: Iterable[str],
    commands: Sequence[Sequence[str]] = (),
    *,
    code: str | None = None,
    env: dict[str, str] | None = None,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """The finished subprocess (text stdout, stderr); with ``commands`` its stderr ends with their exit codes."""
    program = _PRELUDE + (code if code is not None else _COMMANDS)
    argv = [sys.executable, "-c", program, json.dumps(sorted(blocked)), json.dumps([list(c) for c in commands])]
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
    )


def exit_codes(result: subprocess.CompletedProcess) -> list[int]:
    """The exit code of each command of a :func:`run_blocked` run with ``commands``."""
    line = [x for x in result.stderr.splitlines() if x.startswith("EXIT CODES ")]
    assert line, result.stderr
    return json.loads(line[-1].removeprefix("EXIT CODES "))
