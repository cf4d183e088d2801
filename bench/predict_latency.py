"""Inference latency of `stereocalib predict` per pair, batch 1, on a fixed number of CPU threads (default 2).

Times separately: reading the two PNGs (``read_pair``), resizing them to the network input, the network alone
on one pair (batch 1), the network on the pair and its mirror (batch 2, what ``predict`` runs), and
``Calibrator.predict`` end to end from decoded arrays (resize, network, decoding, uncertainty), with and without
the mirror pass. Prints median, 10th and 90th percentile in milliseconds. Images: the Middlebury motorcycle
pair from scikit-image (741x500) unless --left/--right are given.

Usage: python bench/predict_latency.py [--model CKPT_OR_DIR] [--threads 2] [--repeats 50] [--left L --right R]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from stereocalib.core.images import read_pair
from stereocalib.inference.calibrator import Calibrator


def timed(fn: Callable[[], object], repeats: int, warmup: int = 3) -> np.ndarray:
    """Milliseconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
    return np.array(out)


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", help="checkpoint or shipped-model folder (default: the shipped model)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--repeats", type=int, default=50, help="timed calls per row (default 50)")
    parser.add_argument("--left", type=Path, help="left image (default: skimage's motorcycle pair)")
    parser.add_argument("--right", type=Path, help="right image")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    calibrator = Calibrator.load(args.model, backend="torch")  # PyTorch's latency (bench/install_light.py: vs ONNX)
    with tempfile.TemporaryDirectory() as tmp:
        if args.left is None or args.right is None:
            from skimage.data import stereo_motorcycle

            args.left, args.right = Path(tmp) / "left.png", Path(tmp) / "right.png"
            for path, image in zip((args.left, args.right), stereo_motorcycle()[:2]):
                Image.fromarray(image).save(path)
        left, right = read_pair(args.left, args.right)
        loading = timed(lambda: read_pair(args.left, args.right), args.repeats)
    l_net, r_net = (torch.from_numpy(calibrator.network_input(x)[None]) for x in (left, right))
    pair_and_mirror = (torch.cat([l_net, r_net.flip(-1)]), torch.cat([r_net, l_net.flip(-1)]))
    model = calibrator.network.inference_model  # what predict runs (BatchNorm folded, heads stacked)
    with torch.no_grad():
        rows = {
            "read_pair (2 PNG decodes)": loading,
            "resize both to the input size": timed(
                lambda: (calibrator.network_input(left), calibrator.network_input(right)), args.repeats
            ),
            "network, batch 1 (one pair)": timed(lambda: model(l_net, r_net), args.repeats),
            "network, batch 2 (pair + mirror)": timed(lambda: model(*pair_and_mirror), args.repeats),
            "predict() from arrays, end to end": timed(lambda: calibrator.predict(left, right), args.repeats),
        }
        calibrator.tta = False
        rows["predict() without the mirror pass"] = timed(lambda: calibrator.predict(left, right), args.repeats)
    w, h = calibrator.input_size
    config = calibrator.config
    print(
        f"model {args.model or 'shipped'}: {config.arch} {config.backbone}, input {w}x{h}; images "
        f"{left.shape[1]}x{left.shape[0]}; {args.threads} threads, {args.repeats} calls per row"
    )
    print(f"{'step':<36}{'median ms':>10}{'p10':>8}{'p90':>8}")
    summary = {}
    for name, ms in rows.items():
        summary[name] = {
            "median": float(np.median(ms)),
            "p10": float(np.percentile(ms, 10)),
            "p90": float(np.percentile(ms, 90)),
        }
        s = summary[name]
        print(f"{name:<36}{s['median']:>10.2f}{s['p10']:>8.2f}{s['p90']:>8.2f}")
    return summary


if __name__ == "__main__":
    main()
