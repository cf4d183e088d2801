"""`stereocalib generate`: render a synthetic stereo dataset folder (resumable, deterministic for any --workers).

Example: ``stereocalib generate --preset driving --pairs 6000 --size 224x112 --seed 0 --workers 2 --out data/d``.
Rerunning the same command continues an interrupted run; a folder holding another preset, seed, size, antialias
or split protocol is refused. ``--from SOURCE --split P --out DIR`` reuses a finished dataset's rendered images
(hard links) under another split protocol instead of rendering them again. ``--shard K/N`` renders part K of N
(any scheduler: one task each), and ``--merge PART ... --out DIR`` joins the parts into the folder one run writes.
"""

from __future__ import annotations

import re

from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser(
        "generate", help="render a synthetic stereo dataset (resumable)", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--preset",
        default="driving",
        help="rig and scene preset: driving (default), cvgl, drive (turning drives for self-calibration), "
        "varied, plain, prototype; raw (raw, unrectified rigs on the drives of drive, 752x480: each camera its own "
        "radial-tangential lens k1 k2 p1 p2, the right camera turned up to 3 deg about each axis; the exact "
        "calibration of every pair in camera/ID.yml, an OpenCV stereo file K1 D1 K2 D2 R T), raw-fisheye (raw "
        "with equidistant fisheye lenses k1..k4, HFoV 100-140 deg)",
    )
    p.add_argument("--pairs", default=None, help="number of stereo pairs (required unless --from)")
    p.add_argument("--size", default=None, help="image size WxH in px, e.g. 224x112 (default: the preset's)")
    p.add_argument("--seed", default="0", help="random seed (default 0)")
    p.add_argument("--workers", default="1", help="rendering processes (default 1)")
    p.add_argument("--split", default="frames", help="split protocol: frames (paper) or episodes (default frames)")
    p.add_argument("--antialias", default="2", help="supersampling factor per axis (default 2)")
    p.add_argument("--out", required=True, help="dataset folder to create or resume")
    p.add_argument(
        "--from",
        dest="source",
        default=None,
        help="a finished dataset folder whose images to reuse under --split (preset, seed, size, pairs come from it)",
    )
    p.add_argument(
        "--shard",
        default=None,
        metavar="K/N",
        help="render only part K (0 .. N-1) of N of the dataset into --out, e.g. one task of a Slurm array; "
        "join the N folders with --merge",
    )
    p.add_argument(
        "--merge",
        nargs="+",
        default=None,
        metavar="PART",
        help="join the finished --shard folders PART ... into --out: the folder one run would write",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def parse_size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H) in px."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or min(int(match[1]), int(match[2])) < 1:
        raise StereocalibError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 224x112")
    return int(match[1]), int(match[2])


def parse_shard(text: str) -> tuple[int, int]:
    """'K/N' -> (K, N): part K (from 0) of N."""
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if not match or not 0 <= int(match[1]) < int(match[2]):
        raise StereocalibError(f"--shard {text!r}: expected K/N with 0 <= K < N, e.g. 0/4 for the first of four parts")
    return int(match[1]), int(match[2])


def _integer(text: str, option: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise StereocalibError(f"{option} {text!r}: expected an integer >= {minimum}")
    return value


def run(args) -> int:
    from stereocalib.synth.splits import check_protocol

    if args.merge is not None:
        from stereocalib.synth.writer import merge_shards

        print(merge_shards(args.merge, args.out, progress=not args.quiet).line())
        return 0
    if args.source is not None:
        from stereocalib.synth.writer import resplit_dataset

        print(resplit_dataset(args.source, args.out, check_protocol(args.split), progress=not args.quiet).line())
        return 0
    if args.pairs is None:
        raise StereocalibError("--pairs is required (or --from a finished dataset to reuse its images)")
    options = {
        "pairs": _integer(args.pairs, "--pairs", 1),
        "seed": _integer(args.seed, "--seed", 0),
        "size": parse_size(args.size) if args.size is not None else None,
        "split": check_protocol(args.split),
        "workers": _integer(args.workers, "--workers", 1),
        "antialias": _integer(args.antialias, "--antialias", 1),
        "shard": parse_shard(args.shard) if args.shard is not None else None,
    }
    from stereocalib.synth.writer import write_dataset

    summary = write_dataset(args.out, preset=args.preset, progress=not args.quiet, **options)
    print(summary.line())
    return 0
