"""`stereocalib train`: train a calibration network (MN/SN, Baseline/CPL-U/CPL-A) on a dataset folder.

Example: ``stereocalib train --config mn-cpl-a --data data/driving --out runs/mn-cpl-a``.
Writes RUN/best.ckpt (lowest validation error; BatchNorm statistics re-estimated on the training set when that
helps validation), RUN/last.ckpt (every epoch; ``--resume`` continues from it after a kill), RUN/config.yaml,
CSV logs (RUN/logs), TensorBoard logs (RUN/tensorboard) and RUN/curves.png. Early stopping watches the
validation split only; the test split is never read.

Several GPUs or nodes: ``--accelerator gpu --devices 4 --strategy ddp [--num-nodes 2]`` (Lightning DDP: one
process per device, each with ``--batch-size`` pairs per step; on a cluster launch one copy per node with
Lightning's usual MASTER_ADDR/NODE_RANK environment or through SLURM).
"""

from __future__ import annotations

from pathlib import Path

from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser("train", help="train a calibration network", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--config",
        help="a built-in method config (sn-cpl-a, mn-cpl-a, ...) or a YAML file; optional with --resume "
        "(RUN/config.yaml)",
    )
    p.add_argument("--data", required=True, help="dataset folder (stereocalib generate)")
    p.add_argument("--out", required=True, help="run folder to create (or resume with --resume)")
    p.add_argument("--backbone", help="override the config's backbone")
    p.add_argument("--max-epochs", type=int, help="override max_epochs")
    p.add_argument(
        "--patience", type=int, help="override patience: epochs without a better validation error before stopping"
    )
    p.add_argument("--batch-size", type=int, help="override batch_size (per device)")
    p.add_argument("--lr", type=float, help="override lr")
    p.add_argument("--input-size", help="override input_size: network input WxH in px, e.g. 224x112")
    p.add_argument(
        "--split",
        choices=("frames", "episodes"),
        help="the split protocol you expect; checked against the dataset's meta.json",
    )
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--towns", help="train and validate on these town styles only, comma-separated (e.g. 1)")
    p.add_argument("--num-workers", type=int, help="DataLoader worker processes (override num_workers)")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.ckpt")
    p.add_argument("--accelerator", default="auto", help="Lightning accelerator: auto, cpu, gpu (default auto)")
    p.add_argument("--devices", default="auto", help="Lightning devices: auto, N, or a list like 0,1")
    p.add_argument("--strategy", default="auto", help="Lightning strategy: auto, ddp, ddp_spawn, ...")
    p.add_argument("--num-nodes", type=int, default=1, help="nodes for multi-node DDP (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def parse_towns(text: str | None) -> list[int] | None:
    """``--towns 1,2`` -> [1, 2]; None stays None."""
    if text is None:
        return None
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise StereocalibError(f"--towns {text!r}: expected town numbers like 1 or 1,2") from None


def _devices(text: str):
    text = str(text)
    if text == "auto" or text == "-1":
        return text if text == "auto" else -1
    if "," in text:
        return [int(t) for t in text.split(",") if t.strip()]
    try:
        return int(text)
    except ValueError:
        raise StereocalibError(f"--devices {text!r}: expected auto, a count or a list like 0,1") from None


def run(args) -> int:
    from stereocalib.cli.generate import parse_size
    from stereocalib.training.config import TrainConfig
    from stereocalib.training.trainer import train

    out = Path(args.out)
    if args.config is None:
        if not args.resume:
            raise StereocalibError("--config is required (e.g. --config sn-cpl-a) unless --resume is given")
        config = TrainConfig.load(out / "config.yaml")
    else:
        config = TrainConfig.load(args.config)
    input_size = list(parse_size(args.input_size)) if args.input_size else None
    towns = parse_towns(args.towns)
    config = config.replace(
        input_size=input_size,
        backbone=args.backbone,
        max_epochs=args.max_epochs,
        patience=args.patience,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        num_workers=args.num_workers,
        towns=towns,
    )
    config.validate()
    summary = train(
        config,
        args.data,
        out,
        resume=args.resume,
        split=args.split,
        accelerator=args.accelerator,
        devices=_devices(args.devices),
        strategy=args.strategy,
        num_nodes=args.num_nodes,
        progress=not args.quiet,
    )
    if "val_error" in summary:
        bn = " (BatchNorm statistics re-estimated)" if summary["bn_recomputed"] else ""
        print(
            f"{summary['best']}: validation error {summary['val_error']:.4f}{bn} (training-mean predictor "
            f"{summary['val_error_mean_predictor']:.4f}) after {summary['epochs']} epochs "
            f"({summary['global_step']} steps); curves in {out / 'curves.png'}"
        )
    return 0
