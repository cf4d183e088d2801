"""Start-up cost of the command line, measured side by side (issue: one inference path, a light install).

Runs, alternately and ``--repeats`` times each (default 5), as fresh processes:
  - ``stereocalib --help``;
  - ``python -c "import torch"`` (the floor any PyTorch tool pays);
  - ``stereocalib predict`` of the bundled example pair (the shipped model, mirror pass, JSON to stdout);
and reports the median wall time of each and the predict overhead over importing torch. Writes
``bench/results/startup/results.json`` and ``results.md`` (atomically) unless ``--no-write``.

Usage: python bench/startup.py [--repeats 5] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from stereocalib.assets import example_files
from stereocalib.atomic import atomic_write_text

OUT = Path(__file__).resolve().parent / "results" / "startup"


def wall(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """Seconds one run of ``cmd`` takes (it must succeed); ``env``: its environment (default this one's)."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    files = example_files()
    commands = {
        "help": [sys.executable, "-m", "stereocalib", "--help"],
        "import_torch": [sys.executable, "-c", "import torch"],
        "predict": [sys.executable, "-m", "stereocalib", "predict", files["left"], files["right"], "--json"],
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    for cmd in commands.values():  # warm the file cache once
        wall(cmd)
    for _ in range(args.repeats):
        for name, cmd in commands.items():
            times[name].append(wall(cmd))
    median = {name: statistics.median(t) for name, t in times.items()}
    result = {
        "command": "python bench/startup.py --repeats " + str(args.repeats),
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}",
        "seconds": times,
        "median_s": median,
        "predict_minus_import_torch_s": median["predict"] - median["import_torch"],
    }
    lines = [
        "| what | median [s] | runs [s] |",
        "|---|---|---|",
        *(f"| `{name}` | {median[name]:.3f} | {', '.join(f'{t:.3f}' for t in times[name])} |" for name in commands),
        "",
        f"predict - import torch: {result['predict_minus_import_torch_s']:.3f} s (median of {args.repeats}).",
    ]
    print("\n".join(lines))
    if not args.no_write:
        atomic_write_text(OUT / "results.json", json.dumps(result, indent=2) + "\n")
        atomic_write_text(OUT / "results.md", "\n".join(lines) + "\n")
    return result


if __name__ == "__main__":
    main()
