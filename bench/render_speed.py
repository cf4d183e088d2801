"""Rendering speed of the synthetic engine: stereo pairs per second, anti-aliasing on.

Run: ``python bench/render_speed.py [--pairs N] [--size 224x112 ...] [--workers 1 2] [--repeats R] [--label L]``.
Each (size, workers) renders N pairs of the ``driving`` preset (112x112 also ``cvgl``) after one warm-up pair per
worker (imports, numba's compiled-code cache, the first episode); with K workers, K processes render disjoint
samples, one torch thread each. Reported: wall-clock pairs/s of the timed part (warm-up and process start
excluded) and CPU milliseconds per pair, median over R repeats (the machine is a shared VM: single runs spread
by +-20 %).

With ``--label L --out DIR`` the medians are stored under L in ``DIR/results.json`` (other labels kept) and
``DIR/results.md`` and ``DIR/render_speed.png`` are redrawn from every label: run it once per engine version
(e.g. with ``PYTHONPATH=<old checkout>/src``) to compare them side by side.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def _parse_size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def _render(args: tuple[str, int, list[int], tuple[int, int], int]) -> tuple[float, float]:
    """Render indices[1:] after a warm-up on indices[0]; returns (wall seconds, CPU seconds) of the rest."""
    import torch

    from stereocalib.synth.render import render_samples

    preset, seed, indices, size, antialias = args
    torch.set_num_threads(1)
    render_samples(preset, seed, indices[:1], size, antialias)
    t0, c0 = time.perf_counter(), time.process_time()
    render_samples(preset, seed, indices[1:], size, antialias)
    return time.perf_counter() - t0, time.process_time() - c0


def measure(preset: str, size: tuple[int, int], pairs: int, workers: int, antialias: int, seed: int) -> dict:
    """One timed run: pairs/s over all workers and CPU ms per pair."""
    per = -(-pairs // workers)
    jobs = [(preset, seed, list(range(k * per, (k + 1) * per + 1)), size, antialias) for k in range(workers)]
    with ProcessPoolExecutor(workers) as pool:
        times = list(pool.map(_render, jobs))
    n = per * workers
    return {"pairs_per_s": n / max(t[0] for t in times), "cpu_ms_per_pair": 1000 * sum(t[1] for t in times) / n}


def _write(out: Path, results: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(out / "results.json")
    lines = [
        "# Renderer speed (anti-aliasing 2x2, one torch thread per worker; median of the repeats)\n",
        "| engine | preset | size | workers | pairs/s | CPU ms/pair | repeats | machine |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, rows in results.items():
        for r in rows:
            lines.append(
                f"| {label} | {r['preset']} | {r['size']} | {r['workers']} | {r['pairs_per_s']:.1f} | "
                f"{r['cpu_ms_per_pair']:.0f} | {r['repeats']} | {r['machine']} |"
            )
    (out / "results.md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = sorted({(r["preset"], r["size"], r["workers"]) for rows in results.values() for r in rows})
    fig, ax = plt.subplots(figsize=(1.4 + 1.1 * len(cases), 3.4))
    width = 0.8 / max(len(results), 1)
    for i, (label, rows) in enumerate(results.items()):
        by = {(r["preset"], r["size"], r["workers"]): r["pairs_per_s"] for r in rows}
        xs = [k + i * width for k, c in enumerate(cases) if c in by]
        ys = [by[c] for c in cases if c in by]
        ax.bar(xs, ys, width, label=label)
    ax.axhline(30, color="k", lw=0.8, ls="--", label="target 30 pairs/s (224x112, 2 workers)")
    ax.set_xticks([k + 0.4 - width / 2 for k in range(len(cases))])
    ax.set_xticklabels([f"{p}\n{s}\n{w} worker{'s' if w > 1 else ''}" for p, s, w in cases], fontsize=8)
    ax.set_ylabel("stereo pairs / s")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "render_speed.png", dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description="pairs/s of the synthetic renderer")
    ap.add_argument("--pairs", type=int, default=40, help="pairs per timed run")
    ap.add_argument("--size", nargs="+", default=["224x112", "112x112"], type=str)
    ap.add_argument("--workers", nargs="+", type=int, default=[1, 2], help="processes rendering in parallel")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per case (the median is reported)")
    ap.add_argument("--antialias", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--label", help="engine label to store the medians under (with --out)")
    ap.add_argument("--out", type=Path, help="folder of results.json / results.md / render_speed.png")
    args = ap.parse_args()
    rows = []
    for text in args.size:
        size = _parse_size(text)
        for preset in ("driving", "cvgl") if size == (112, 112) else ("driving",):
            for workers in args.workers:
                runs = [
                    measure(preset, size, args.pairs, workers, args.antialias, args.seed) for _ in range(args.repeats)
                ]
                row = {
                    "preset": preset,
                    "size": text,
                    "workers": workers,
                    "pairs_per_s": statistics.median(r["pairs_per_s"] for r in runs),
                    "cpu_ms_per_pair": statistics.median(r["cpu_ms_per_pair"] for r in runs),
                    "runs_pairs_per_s": [round(r["pairs_per_s"], 2) for r in runs],
                    "repeats": args.repeats,
                    "pairs": args.pairs,
                    "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPUs",
                }
                rows.append(row)
                print(
                    f"{preset:8s} {text} workers {workers}: {row['pairs_per_s']:6.1f} pairs/s (runs "
                    f"{', '.join(f'{x:.1f}' for x in row['runs_pairs_per_s'])}), {row['cpu_ms_per_pair']:6.1f} CPU "
                    "ms/pair",
                    flush=True,
                )
    if args.out and args.label:
        path = args.out / "results.json"
        results = json.loads(path.read_text()) if path.exists() else {}
        results[args.label] = rows
        _write(args.out, results)


if __name__ == "__main__":
    main()
