"""Rendering speed of the synthetic engine: stereo pairs per second, anti-aliasing on.

Run: ``python bench/render_speed.py [--pairs N] [--size 224x112 112x112] [--threads T] [--workers K]``.
Each size renders N pairs of the ``driving`` preset (112x112 also ``cvgl``) after one warm-up pair; with
``--workers K`` that many processes render disjoint samples (torch threads per process = ``--threads``).
Prints wall-clock pairs/s of the timed part (warm-up and process start excluded), the wall time per pair in
one worker and the CPU milliseconds per pair (the latter is robust on a shared machine).
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor


def _parse_size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def _render(args: tuple[str, int, list[int], tuple[int, int], int, int]) -> tuple[float, float]:
    """Render indices[1:] after a warm-up on indices[0]; returns (wall seconds, CPU seconds) of the rest."""
    import torch

    from stereocalib.synth.render import render_samples

    preset, seed, indices, size, antialias, threads = args
    torch.set_num_threads(threads)
    render_samples(preset, seed, indices[:1], size, antialias)  # warm-up (imports, first episode)
    t0, c0 = time.perf_counter(), time.process_time()
    render_samples(preset, seed, indices[1:], size, antialias)
    return time.perf_counter() - t0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description="pairs/s of the synthetic renderer")
    ap.add_argument("--pairs", type=int, default=40, help="pairs per size and preset")
    ap.add_argument("--size", nargs="+", default=["224x112", "112x112"], type=str)
    ap.add_argument("--threads", type=int, default=1, help="torch threads per worker")
    ap.add_argument("--workers", type=int, default=1, help="processes rendering in parallel")
    ap.add_argument("--antialias", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for text in args.size:
        size = _parse_size(text)
        for preset in ("driving", "cvgl") if size == (112, 112) else ("driving",):
            per = -(-args.pairs // args.workers)
            jobs = [
                (preset, args.seed, list(range(k * per, (k + 1) * per + 1)), size, args.antialias, args.threads)
                for k in range(args.workers)
            ]
            with ProcessPoolExecutor(args.workers) as pool:
                times = list(pool.map(_render, jobs))
            n = per * args.workers
            wall = max(t[0] for t in times)
            cpu = sum(t[1] for t in times)
            print(
                f"{preset:8s} {size[0]}x{size[1]} antialias {args.antialias}: {n / wall:6.1f} pairs/s, "
                f"{1000 * wall / per:6.1f} ms/pair per worker, {1000 * cpu / n:6.1f} CPU ms/pair "
                f"(workers {args.workers} x threads {args.threads})"
            )


if __name__ == "__main__":
    main()
