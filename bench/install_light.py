"""The light core install, measured (issue 32): size, install time, start-up and the network's latency.

1. A fresh venv gets the core install from the package registry (``pip install --no-cache-dir <checkout>``, no
   extras: no PyTorch); its wall time, venv creation included, and the size of its site-packages (MB = 10^6 bytes;
   also without pip, which every venv has, and the largest packages).
2. In that venv, alternately and ``--repeats`` times each (default 5) as fresh processes: ``stereocalib predict``
   of the bundled example pair (ONNX Runtime) and ``stereocalib --help``; and, for comparison, the same predict
   with ``--backend torch`` in the interpreter running this script (the full dev install).
3. The network alone, per pair (the pair and its mirror: a batch of 2 at the input size), in this process: ONNX
   Runtime as shipped (:data:`stereocalib.inference.network.ONNX_THREADS` threads) and with 2 threads, PyTorch with
   its default threads and with 1; ``--pairs`` timed runs each after 5 warm-up runs, interleaved; medians. Also the
   ONNX Runtime sessions' start times (:data:`STARTS` each, interleaved; medians).

Writes ``bench/results/install_light/results.json`` and ``results.md`` (atomically) unless ``--no-write``. Run with
the dev venv's python and this checkout on PYTHONPATH (it needs torch for the comparison); the load average says
how busy the machine was.

Usage: python bench/install_light.py [--repeats 5] [--pairs 50] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from startup import wall

from stereocalib.assets import example_files
from stereocalib.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "install_light"
#: Session starts timed per ONNX Runtime variant (interleaved; the median is reported).
STARTS = 9
#: The issue's goals.
GOALS = {"core_site_packages_mb": 400.0, "predict_s": 0.6, "help_s": 0.1}


def folder_mb(path: Path) -> float:
    """Bytes of the files under ``path`` (links not followed), in MB."""
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink()) / 1e6


def core_install(venv: Path) -> dict:
    """Create ``venv`` and install the checkout's core into it; seconds and site-packages sizes."""
    t0 = time.perf_counter()
    subprocess.run(["python3", "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "pip"), "install", "-q", "--no-cache-dir", str(ROOT)]
    subprocess.run(pip, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - t0
    (site,) = (venv / "lib").glob("python*/site-packages")
    sizes = {p.name: folder_mb(p) for p in site.iterdir() if p.is_dir()}
    total = folder_mb(site)
    own = sum(mb for name, mb in sizes.items() if name.split("-")[0] in ("pip", "setuptools", "_distutils_hack"))
    has_torch = subprocess.run([str(venv / "bin" / "python"), "-c", "import torch"], capture_output=True).returncode
    return {
        "seconds": seconds,
        "site_packages_mb": total,
        "site_packages_without_pip_mb": total - own,
        "largest_mb": dict(sorted(sizes.items(), key=lambda kv: -kv[1])[:8]),
        "torch_importable": has_torch == 0,
    }


def timed(cmd: list[str], env: dict[str, str] | None) -> tuple[float, float]:
    """(wall, CPU) seconds of one run of ``cmd``: :func:`startup.wall` and the child's user + system time, which
    other jobs on the machine do not inflate."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    seconds = wall(cmd, env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return seconds, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def start_up(venv: Path, repeats: int) -> dict:
    """Wall and CPU times of predict (core venv, ONNX Runtime), --help (core venv) and predict --backend torch
    (this interpreter)."""
    files = example_files()
    pair = [files["left"], files["right"]]
    here = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    commands = {
        "predict": ([str(venv / "bin" / "stereocalib"), "predict", *pair], None),
        "help": ([str(venv / "bin" / "stereocalib"), "--help"], None),
        "predict_torch_dev_venv": ([sys.executable, "-m", "stereocalib", "predict", *pair, "--backend", "torch"], here),
    }
    times: dict[str, list[float]] = {name: [] for name in commands}
    cpu: dict[str, list[float]] = {name: [] for name in commands}
    for cmd, env in commands.values():  # warm the file cache once
        wall(cmd, env)
    for _ in range(repeats):
        for name, (cmd, env) in commands.items():
            seconds, cpu_seconds = timed(cmd, env)
            times[name].append(seconds)
            cpu[name].append(cpu_seconds)
    return {
        "seconds": times,
        "cpu_seconds": cpu,
        "median_s": {n: statistics.median(t) for n, t in times.items()},
        "median_cpu_s": {n: statistics.median(t) for n, t in cpu.items()},
    }


def network_latency(pairs: int) -> dict:
    """Milliseconds per pair (batch of 2) of each way to run the shipped network, on the bundled pair's input."""
    import numpy as np
    import onnxruntime as ort
    import torch

    from stereocalib.core.images import read_rgb
    from stereocalib.inference.calibrator import SHIPPED_DIR, Calibrator
    from stereocalib.inference.network import ONNX_FILE, ONNX_THREADS, onnx_session

    onnx_cal, torch_cal = Calibrator.load(backend="onnx"), Calibrator.load(backend="torch")
    files = example_files()
    left, right = read_rgb(files["left"]), read_rgb(files["right"])
    x0, y0, w, h = onnx_cal.crop_box((left.shape[1], left.shape[0]))
    a, b = (onnx_cal.network_input(x[y0 : y0 + h, x0 : x0 + w]) for x in (left, right))
    batch = (np.stack([a, b[..., ::-1]]), np.stack([b, a[..., ::-1]]))  # the pair and its mirror, as predict runs

    sessions = {}
    variants = {f"onnxruntime_{ONNX_THREADS}_thread": (ONNX_THREADS, False), "onnxruntime_2_thread": (2, False),
                f"onnxruntime_{ONNX_THREADS}_thread_prepacked": (ONNX_THREADS, True)}  # fmt: skip
    starts: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(STARTS):
        for name, (threads, prepack) in variants.items():
            t0 = time.perf_counter()
            sessions[name] = onnx_session(SHIPPED_DIR / ONNX_FILE, threads, prepack)
            starts[name].append(1e3 * (time.perf_counter() - t0))
    start_ms = {name: statistics.median(t) for name, t in starts.items()}
    default_threads = torch.get_num_threads()
    feed = {"left": batch[0], "right": batch[1]}

    def torch_run(threads: int):
        def run():
            torch.set_num_threads(threads)
            torch_cal.network(*batch)

        return run

    runs = {
        **{name: (lambda s=s: s.run(["z"], feed)) for name, s in sessions.items()},
        f"torch_{default_threads}_thread_default": torch_run(default_threads),
        "torch_1_thread": torch_run(1),
    }
    times: dict[str, list[float]] = {name: [] for name in runs}
    for run in runs.values():
        for _ in range(5):
            run()
    for _ in range(pairs):
        for name, run in runs.items():
            t0 = time.perf_counter()
            run()
            times[name].append(1e3 * (time.perf_counter() - t0))
    torch.set_num_threads(default_threads)
    z = np.abs(onnx_cal.network(*batch) - torch_cal.network(*batch)).max()
    return {
        "median_ms_per_pair": {n: statistics.median(t) for n, t in times.items()},
        "session_start_ms": start_ms,
        "max_abs_z_difference": float(z),
        "versions": {"onnxruntime": ort.__version__, "torch": torch.__version__},
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    load = {"before": os.getloadavg()}
    folder = Path(tempfile.mkdtemp(prefix="stereocalib-core-"))
    try:
        install = core_install(folder / "venv")
        load["after_install"] = os.getloadavg()
        startup = start_up(folder / "venv", args.repeats)
        load["after_start_up"] = os.getloadavg()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    latency = network_latency(args.pairs)
    load["after_latency"] = os.getloadavg()
    result = {
        "command": f"python bench/install_light.py --repeats {args.repeats} --pairs {args.pairs}",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
        "load_average_1_5_15_min": load,
        "core_install": install,
        "start_up": startup,
        "network": latency,
        "goals": GOALS,
    }
    median, cpu, ms = startup["median_s"], startup["median_cpu_s"], latency["median_ms_per_pair"]
    mb, goal_mb = install["site_packages_mb"], GOALS["core_site_packages_mb"]
    lines = [
        f"Machine: {result['machine']}; load average (1 min) {load['before'][0]:.1f} before, "
        f"{load['after_latency'][0]:.1f} after (other jobs shared the cores).",
        "",
        "| what | measured (wall) | CPU (user + sys) | goal |",
        "|---|---|---|---|",
        f"| core install, site-packages | {mb:.0f} MB, {install['site_packages_without_pip_mb']:.0f} MB without the "
        f"venv's own pip and setuptools | | <= {goal_mb:.0f} MB |",
        f"| core install time (fresh venv, local registry) | {install['seconds']:.1f} s | | |",
        f"| torch importable in the core venv | {install['torch_importable']} | | False |",
        f"| `stereocalib predict` bundled pair, median of {args.repeats} | {median['predict']:.3f} s "
        f"({', '.join(f'{t:.2f}' for t in startup['seconds']['predict'])}) | {cpu['predict']:.3f} s "
        f"| <= {GOALS['predict_s']} s |",
        f"| `stereocalib --help`, median of {args.repeats} | {median['help']:.3f} s | {cpu['help']:.3f} s "
        f"| <= {GOALS['help_s']} s |",
        f"| `predict --backend torch` (dev venv), median of {args.repeats} | {median['predict_torch_dev_venv']:.3f} s "
        f"| {cpu['predict_torch_dev_venv']:.3f} s | |",
        *(f"| network per pair (median of {args.pairs}), {name} | {v:.1f} ms | | |" for name, v in ms.items()),
        *(
            f"| session start (median of {STARTS}), {name} | {v:.0f} ms | | |"
            for name, v in latency["session_start_ms"].items()
        ),
        f"| max \\|z_onnx - z_torch\\| | {latency['max_abs_z_difference']:.1e} | | <= 1e-4 |",
        "",
        "Largest packages of the core install (MB): "
        + ", ".join(f"{k} {v:.0f}" for k, v in install["largest_mb"].items()),
    ]
    print("\n".join(lines))
    if not args.no_write:
        atomic_write_text(OUT / "results.json", json.dumps(result, indent=2) + "\n")
        atomic_write_text(OUT / "results.md", "\n".join(lines) + "\n")
    return result


if __name__ == "__main__":
    main()
