"""`stereocalib evaluate`: a model or a geometric method on a dataset split -> OUT/metrics.json, predictions.csv.

Examples: ``stereocalib evaluate --checkpoint runs/mn-cpl-a/best.ckpt --data data/driving --split test
--out results/mn-cpl-a`` (a training checkpoint, or a shipped-model folder; without --checkpoint the shipped
model); a real dataset in its published layout: ``--dataset kitti-odometry --root sequences/00``; geometry
instead of a network: ``--method geometric`` (true intrinsics and baseline given) or ``--method hybrid`` (the
network's estimate refined by the pair's geometry). Networks run through the estimator `predict` uses (crop to
the model's aspect ratio, mirror pass), so predictions equal `predict`'s, pair by pair, at the dataset's own
resolution. metrics.json holds NMAE, the paper's NMAE, MAE, medians, HFoV accuracy and AUC (docs/design.md
section 7); predictions.csv one row per pair with ``true_P`` and ``pred_P`` for every output P.
"""

from __future__ import annotations

from pathlib import Path

from stereocalib.errors import StereocalibError

#: The geometric rows (stereocalib.evaluation.refined.METHODS; repeated here so --help imports nothing heavy).
GEOMETRIC_METHODS = ("geometric", "hybrid")


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate a model or a geometric method on a dataset split",
        description=__doc__.split("\n\n")[0],
    )  # fmt: skip
    p.add_argument("--checkpoint", help="RUN/best.ckpt or a shipped-model folder (default: the shipped model)")
    p.add_argument("--data", help="a synthetic dataset folder (stereocalib generate)")
    p.add_argument("--dataset", help="a real dataset kind (stereocalib.datasets.KINDS), read from --root")
    p.add_argument("--root", help="the real dataset's root folder (with --dataset)")
    p.add_argument(
        "--split",
        help="split to evaluate (synthetic: train, val, test or all, default test; real datasets: their own split "
        "names, default all)",
    )
    p.add_argument("--out", required=True, help="folder for metrics.json and predictions.csv")
    p.add_argument(
        "--method",
        help="geometric or hybrid (geometry, see above), else the method name written in metrics.json "
        "(default: the model's)",
    )
    p.add_argument("--towns", help="synthetic data: evaluate only these town styles, comma-separated")
    p.add_argument(
        "--synth-right",
        action="store_true",
        help="replace each right view by one synthesised from the left image and its ground-truth disparity",
    )
    p.add_argument("--limit", type=int, help="evaluate only the first N pairs of the split")
    p.add_argument("--no-mirror", action="store_true", help="skip the mirrored-pair pass (as predict --no-mirror)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from stereocalib.cli.train import parse_towns
    from stereocalib.evaluation.report import summary_line, write_results

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise StereocalibError(f"{out}: exists and is not a folder; choose another --out")
    if args.limit is not None and args.limit < 0:
        raise StereocalibError(f"--limit {args.limit}: must be >= 0")
    if args.dataset and args.dataset != "synthetic":
        from stereocalib.datasets import KINDS

        if args.dataset not in KINDS:
            raise StereocalibError(f"--dataset {args.dataset}: unknown kind; choose one of {', '.join(KINDS)}")
        if not args.root or args.data:
            raise StereocalibError("--dataset KIND needs --root DIR (the dataset's root), and no --data")
        if args.method in GEOMETRIC_METHODS:
            raise StereocalibError(f"--method {args.method} runs on synthetic data only (--data DIR), not --dataset")
        data, split = args.root, None if args.split in (None, "all") else args.split
    else:
        data = args.data or args.root
        if not data:
            raise StereocalibError("give --data DIR (a synthetic dataset) or --dataset KIND --root DIR")
        split = None if args.split == "all" else (args.split or "test")
    options = {"split": split, "synth_right": args.synth_right, "limit": args.limit, "progress": not args.quiet}
    if args.method == "geometric":
        from stereocalib.evaluation.refined import evaluate_geometric

        metrics, predictions = evaluate_geometric(data, **options)
    elif args.method == "hybrid":
        from stereocalib.evaluation.refined import evaluate_hybrid

        metrics, predictions = evaluate_hybrid(data, args.checkpoint, **options)
    else:
        from stereocalib.evaluation.network import evaluate_network

        metrics, predictions = evaluate_network(
            args.checkpoint, data, method=args.method, kind=args.dataset, towns=parse_towns(args.towns),
            tta=not args.no_mirror, **options,
        )  # fmt: skip
    path = write_results(out, metrics, predictions)
    if args.method in GEOMETRIC_METHODS:
        print(summary_line(metrics) + f" -> {path}")
        return 0
    hfov = metrics["hfov_acc"].get("2")
    hfov_text = f", HFoV within 2 deg {hfov:.1%}" if hfov is not None else ""
    print(f"{path}: {metrics['method']} on {metrics['n']} {metrics['split']} pairs{hfov_text}")
    return 0
