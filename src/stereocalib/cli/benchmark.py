"""`stereocalib benchmark`: every method on every protocol, resumable, with the paper's tables."""

from __future__ import annotations

import sys
from pathlib import Path

from stereocalib.benchmark.protocols import PAPER_METHODS, PROTOCOLS, SIZES
from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser(
        "benchmark",
        help="train and evaluate every method on the benchmark protocols",
        description="Generate (or reuse) the datasets, train every method, evaluate every cell and "
        "write the tables. Resumable: rerun the same command to continue.",
    )
    p.add_argument("--quick", action="store_true", help="small run (~15 min on 2 cores) into bench/quick/")
    p.add_argument(
        "--protocols",
        default="cvgl-frames,driving-episodes",
        help=f"comma-separated, from {', '.join(PROTOCOLS)} (default cvgl-frames,driving-episodes)",
    )
    p.add_argument(
        "--methods",
        default=",".join(PAPER_METHODS),
        help="comma-separated methods (default: the paper's nine; also geometric, hybrid, and shipped: the packaged "
        "model as it ships, no training)",
    )
    p.add_argument("--pairs", type=int, help="override the pairs per dataset of the run size")
    p.add_argument("--max-epochs", type=int, help="override the epochs of the run size")
    p.add_argument("--backbone", help="override the backbone of the run size")
    p.add_argument("--batch-size", type=int, help="override the batch size of the run size")
    p.add_argument("--results", type=Path, help="results folder (default bench/results, quick: bench/quick/results)")
    p.add_argument("--work", type=Path, help="datasets and runs (default bench/work, quick: bench/quick/work)")
    p.add_argument(
        "--configs", type=Path, help="folder of method configs (default: the configs shipped in the package)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the rendered datasets (default 0)")
    p.add_argument(
        "--train-seed",
        type=int,
        help="seed of the training runs (default: --seed); another value trains into its own run folders "
        "(use another --results too), to measure the run-to-run spread on the same data",
    )
    p.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    p.set_defaults(func=run)


def run(args) -> int:
    from stereocalib.benchmark.runner import GEOMETRY_METHODS, SHIPPED, BenchmarkRunner  # not at --help
    from stereocalib.benchmark.tables import write_tables

    size = SIZES["quick" if args.quick else "full"]
    overrides = {
        k: v
        for k, v in (
            ("pairs", args.pairs),
            ("max_epochs", args.max_epochs),
            ("backbone", args.backbone),
            ("batch_size", args.batch_size),
        )
        if v is not None
    }
    if overrides:
        from dataclasses import replace

        size = replace(size, **overrides)
    protocols = [p.strip() for p in args.protocols.split(",") if p.strip()]
    unknown = [p for p in protocols if p not in PROTOCOLS]
    if unknown:
        raise StereocalibError(f"unknown protocol(s) {', '.join(unknown)}; choose from {', '.join(PROTOCOLS)}")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.configs is None:
        from stereocalib.training.config import builtin_configs

        args.configs = builtin_configs()
    trained = [m for m in methods if m not in GEOMETRY_METHODS and m != SHIPPED]
    missing = [m for m in trained if not (args.configs / f"{m}.yaml").is_file()]
    if missing:
        raise StereocalibError(f"no config for {', '.join(missing)} in {args.configs}/ ")
    base = Path("bench/quick") if args.quick else Path("bench")
    results = args.results or base / "results"
    runner = BenchmarkRunner(
        size,
        results,
        args.work or base / "work",
        args.configs,
        args.seed,
        args.workers,
        log=lambda s: print(s, file=sys.stderr, flush=True),
        train_seed=args.train_seed,
    )
    failures = runner.run([PROTOCOLS[p] for p in protocols], methods)
    print(f"tables: {write_tables(results)}", file=sys.stderr)
    if failures:
        raise StereocalibError(f"{len(failures)} cell(s) failed: {'; '.join(failures)}")
    return 0
