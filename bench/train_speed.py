"""Training and inference speed of every backbone, MN and SN, on the CPU.

Usage: ``python bench/train_speed.py [--size 224x112] [--batch-size 16] [--steps 3] [--threads 2]
[--backbones small,resnet18] [--json OUT.json]``. Prints a Markdown table: training pairs/s (forward, CPL-A loss,
backward and Adam step on random pairs with plausible labels) and inference ms/pair (one pair per forward pass, the
``predict`` case). Numbers depend on the machine's load; report them with it.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from stereocalib.cli.generate import parse_size
from stereocalib.core.camera import StereoRig
from stereocalib.datasets.sample import collate, make_sample
from stereocalib.models import BACKBONES, CalibrationNet


def random_batch(n: int, size: tuple[int, int]) -> dict:
    W, H = size
    g = torch.Generator().manual_seed(0)
    samples = []
    for i in range(n):
        fx = W * (0.6 + 0.4 * torch.rand((), generator=g).item())
        rig = StereoRig(
            fx=fx,
            fy=fx,
            u0=W / 2,
            v0=H / 2,
            baseline=0.3 + 0.01 * i,
            tx=1.5,
            ty=0.1,
            tz=1.4,
            pitch=0.03,
            yaw=0.01,
            roll=0.0,
        )
        samples.append(
            make_sample(
                torch.rand(3, H, W, generator=g),
                torch.rand(3, H, W, generator=g),
                rig,
                u_ref=W * 0.4,
                v_ref=H * 0.8,
                d_ref=4.0 + i % 5,
            )
        )
    batch = collate(samples)
    batch["size"] = torch.tensor([[float(W), float(H)]] * n)
    return batch


def measure(arch: str, backbone: str, batch: dict, steps: int) -> tuple[float, float]:
    """(training pairs/s, inference ms/pair) for one network."""
    model = CalibrationNet(arch, backbone, loss="cpl-a")
    model.codec.fit(batch["target"], batch["size"])
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()

    def step() -> None:
        optimizer.zero_grad()
        total, _ = model.loss(model(batch["left"], batch["right"]), batch)
        total.backward()
        optimizer.step()

    step()  # warm-up (allocations, lazy init)
    start = time.perf_counter()
    for _ in range(steps):
        step()
    train_rate = steps * len(batch["left"]) / (time.perf_counter() - start)

    model.eval()
    left, right = batch["left"][:1], batch["right"][:1]
    with torch.no_grad():
        model(left, right)
        start = time.perf_counter()
        for _ in range(steps * 3):
            model(left, right)
    infer_ms = 1000 * (time.perf_counter() - start) / (steps * 3)
    return train_rate, infer_ms


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", default="224x112", help="input WxH (default 224x112)")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--steps", type=int, default=3, help="timed training steps per network (default 3)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--backbones", default=",".join(BACKBONES), help="comma-separated (default: all)")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    size = parse_size(args.size)
    batch = random_batch(args.batch_size, size)
    rows = []
    print(f"CPU threads {args.threads}, input {size[0]}x{size[1]}, batch {args.batch_size}, CPL-A loss")
    print("| backbone | arch | params (M) | train pairs/s | inference ms/pair |")
    print("|---|---|---|---|---|")
    for backbone in args.backbones.split(","):
        for arch in ("mn", "sn"):
            params = sum(p.numel() for p in CalibrationNet(arch, backbone).parameters()) / 1e6
            rate, ms = measure(arch, backbone, batch, args.steps)
            rows.append(
                {
                    "backbone": backbone,
                    "arch": arch,
                    "params_m": params,
                    "train_pairs_per_s": rate,
                    "infer_ms_per_pair": ms,
                }
            )
            print(f"| {backbone} | {arch.upper()} | {params:.1f} | {rate:.1f} | {ms:.1f} |", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(
                {"size": list(size), "batch_size": args.batch_size, "threads": args.threads, "rows": rows}, fh, indent=2
            )


if __name__ == "__main__":
    main()
