"""Issue 17's scale run: one network on tens of thousands of pairs for >= 40 epochs, resumable across sessions.

Run: ``python bench/scale.py [--cell NAME] [--config C] [--preset driving|varied] [--pairs 30000] [--epochs 40]``.
``--protocol cvgl-frames`` instead trains on that benchmark protocol's own dataset (the paper's protocol, issue 33:
``bench/work/data/cvgl-frames-full``, its frames split), evaluates on its test split into
``bench/results/scale/<cell>/cvgl-frames/`` and skips the real sets and the driving comparison.
Every step resumes where a stop left it, also on a fresh machine:

1. The training data: ``stereocalib generate`` of ``--pairs`` pairs (224x112, seed 0, episodes split) into
   ``bench/work/data/<preset>-episodes-<pairs>``. The renderer is deterministic, so a fresh machine re-renders the
   same files. With seed 0 its first 6,000 pairs are the benchmark's ``driving-episodes`` dataset and a rig's split
   depends only on its own index, so the benchmark's 50 test rigs are test rigs here too and never trained on.
2. Training into ``bench/work/scale/<cell>``. Whenever the trainer writes a new ``last.ckpt``, this script keeps
   the run in ``bench/results/scale/<cell>/run/`` (tracked): its config, CSV logs, ``resume.pt`` (``last.ckpt``
   made compact: float16 weights, no Adam moments; 12 MB instead of 70 MB for EfficientNet-Lite0) and, while the
   best epoch is not the last one, ``best.pt`` (``best.ckpt``, compact). A run folder without checkpoints (a fresh
   machine) is rebuilt from those before ``--resume``, which then restarts Adam's moments: close to, not bit for
   bit like, an uninterrupted run (``stereocalib.training.checkpoint.write_compact``). On the same machine the run
   folder's own ``last.ckpt`` resumes exactly. A finished run keeps only ``best.pt``.
3. Evaluation of ``best.ckpt`` on the shipped row's protocols (``driving-episodes``, ``cross-town``, ``synth-right``:
   the test split of the benchmark's ``driving-episodes`` data; the ablation table's columns) and on the real sets,
   into ``bench/results/scale/<cell>/<protocol>/``, with ``vs-shipped.md``: the run's network beside the shipped
   one. The real sets are also measured after every ``--real-every``-th epoch and the last (``run/real_by_epoch.json``
   and ``.png``, beside the training curves ``run/curves.png``; never trained on, and not used to pick the
   checkpoint). On a 2-core CPU the check runs beside the training and competes with it for the cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
from ablation import DATA, REAL, REAL_COLUMNS, ROOT, WORK, ensure_data, real_errors, stereocalib_cli, summary
from fov_sweep import sweep_sets

from stereocalib.atomic import atomic_write_text
from stereocalib.benchmark.protocols import PROTOCOLS, SIZES
from stereocalib.benchmark.runner import SHIPPED_PROTOCOLS, BenchmarkRunner
from stereocalib.inference.calibrator import Calibrator
from stereocalib.models.config import read_checkpoint
from stereocalib.training.checkpoint import expand_compact, write_compact
from stereocalib.training.curves import plot_curves

RESULTS = ROOT / "bench" / "results" / "scale"
#: The kept, compact copies of the run's checkpoints (tracked; see the module docstring).
RESUME, BEST = "resume.pt", "best.pt"


def _keep(run: Path, kept: Path, done: bool = False) -> None:
    """Copy the run's config and CSV logs to ``kept`` (each file atomically) and write its compact checkpoints."""
    for src in [run / "config.yaml", *sorted(run.glob("logs/version_*/metrics.csv"))]:
        if src.is_file():
            dst = kept / src.relative_to(run)
            dst.parent.mkdir(parents=True, exist_ok=True)
            tmp = dst.with_name(dst.name + ".tmp")
            shutil.copyfile(src, tmp)
            tmp.replace(dst)
    last, best = run / "last.ckpt", run / "best.ckpt"
    if done:
        write_compact(best, kept / BEST, resumable=False)
        (kept / RESUME).unlink(missing_ok=True)  # nothing resumes a finished run
        return
    if last.is_file():
        write_compact(last, kept / RESUME)
    if best.is_file() and last.is_file() and _epoch(best) != _epoch(last):
        write_compact(best, kept / BEST, resumable=False)
    else:
        (kept / BEST).unlink(missing_ok=True)  # best.ckpt is last.ckpt's network


def _epoch(checkpoint: Path) -> int:
    """The epoch index a checkpoint was written at."""
    return int(read_checkpoint(checkpoint)["epoch"])


def _restore(run: Path, kept: Path) -> None:
    """Rebuild the checkpoints of a run folder that lost them (a fresh machine) from the kept compact copies."""
    if (run / "best.ckpt").exists() or not ((kept / RESUME).exists() or (kept / BEST).exists()):
        return
    run.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(kept / "config.yaml", run / "config.yaml")
    if (kept / RESUME).exists():
        expand_compact(kept / RESUME, run / "last.ckpt")
    expand_compact(kept / BEST if (kept / BEST).exists() else kept / RESUME, run / "best.ckpt")
    print(f"restored {run.relative_to(ROOT)} from {kept.relative_to(ROOT)}", flush=True)


def _record_real(run: Path, kept: Path, every: int, total: int) -> None:
    """Add the real-set errors of ``last.ckpt``'s network (a row after every ``every``-th of ``total`` epochs and
    after the last) to kept/real_by_epoch.json: how the real-image error moves while the synthetic error falls, with
    the zoom sweep's slopes (``bench/fov_sweep.py``: does the network read the field of view of real images)."""
    path = kept / "real_by_epoch.json"
    rows = json.loads(path.read_text()) if path.exists() else []
    epochs = int(read_checkpoint(run / "last.ckpt")["epoch"]) + 1
    if (epochs % every and epochs != total) or any(row["epochs"] == epochs for row in rows):
        return
    errors = real_errors(run / "last.ckpt")
    if errors:
        sweep = sweep_sets(Calibrator.load(run / "last.ckpt"), REAL)
        slopes = {name: {k: s[k] for k in ("slope", "hfov_error_median_deg")} for name, s in sweep.items()}
        row = {"epochs": epochs, **errors, "fov_sweep": slopes}
        atomic_write_text(path, json.dumps([*rows, row], indent=1) + "\n")
        _plot_real([*rows, row], kept / "real_by_epoch.png")
        plot_curves(kept, kept / "curves.png")


def _plot_real(rows: list[dict], out: Path) -> None:
    """real_by_epoch.png: each real set's median |fx error| and every set's zoom-sweep slope against the epoch."""
    import matplotlib.pyplot as plt

    from stereocalib.evaluation.plots import save_figure

    epochs = [row["epochs"] for row in rows]
    colour = {key: f"C{i}" for i, key in enumerate(REAL_COLUMNS)}  # one colour a real set in both panels
    fig, (ax_fx, ax_slope) = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, label in REAL_COLUMNS.items():
        fx = [row.get(key, {}).get("fx", np.nan) for row in rows]
        ax_fx.plot(epochs, fx, marker="o", ms=3, label=label, color=colour[key])
    for name in rows[-1]["fov_sweep"]:
        slopes = [row["fov_sweep"].get(name, {}).get("slope", np.nan) for row in rows]
        real = next((colour[key] for key in REAL_COLUMNS if name.startswith(key)), "black")
        ax_slope.plot(epochs, slopes, marker="o", ms=3, label=name.split(" (")[0], color=real,
                      lw=2.5 if name == "synthetic" else 1)  # fmt: skip
    ax_fx.axhline(15, color="grey", ls=":", lw=1, label="goal 15 %")
    ax_fx.set(xlabel="epochs trained", ylabel="median |fx error| [%]", title="real sets (never trained on)")
    ax_slope.axhline(1, color="grey", ls=":", lw=1)
    ax_slope.set(xlabel="epochs trained", ylabel="slope", title="zoom sweep: predicted vs true HFoV (1 = follows)")
    for ax in (ax_fx, ax_slope):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, out, dpi=100)


def _train(args: list[str], run: Path, kept: Path, log: Path, real_every: int, epochs: int, real: bool = True) -> None:
    """Run ``stereocalib train`` while a watcher keeps every new last.ckpt (and, with ``real``, records the real
    sets, see ``_record_real``)."""
    stop = threading.Event()

    def watch() -> None:
        seen = None
        while not stop.wait(20):
            last = run / "last.ckpt"
            stamp = last.stat().st_mtime_ns if last.exists() else None
            if stamp != seen:
                time.sleep(2)  # the trainer writes best.ckpt beside it
                _keep(run, kept)
                if stamp is not None and real:
                    _record_real(run, kept, real_every, epochs)
                seen = stamp

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        stereocalib_cli(args, log)
    finally:
        stop.set()
        watcher.join()
        _keep(run, kept)
    if real:
        _record_real(run, kept, real_every, epochs)  # the last epoch, if the trainer ended before the watcher saw it


def main() -> None:
    ap = argparse.ArgumentParser(description="issue 17's scale run (resumable across sessions)")
    ap.add_argument("--cell", default="sn-baseline-30k", help="name of the run and of its results folder")
    ap.add_argument("--config", default="sn-baseline", help="built-in config or YAML (as for stereocalib train)")
    ap.add_argument("--preset", default="driving", help="training data preset (driving or varied)")
    ap.add_argument("--pairs", type=int, default=30000, help="training dataset size (all splits together)")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--patience", type=int, help="early-stopping patience in epochs (default: --epochs, run them all)")
    ap.add_argument("--backbone", default="small")
    ap.add_argument("--input-size", default="128x64")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2, help="rendering processes")
    ap.add_argument("--real-every", type=int, default=1, help="measure the real sets after every K-th epoch")
    ap.add_argument("--train-args", default="", help="more `stereocalib train` options, e.g. '--accelerator gpu'")
    ap.add_argument("--protocol", help="train and test on this benchmark protocol's dataset (e.g. cvgl-frames)")
    a = ap.parse_args()

    full = SIZES["full"]
    logs = WORK / "logs"
    if a.protocol:
        protocol = PROTOCOLS[a.protocol]
        runner = BenchmarkRunner(
            full, ROOT / "bench" / "results", WORK, ROOT / "bench" / "ablation", workers=a.workers, log=print
        )
        data = runner.dataset(protocol)
        gen = ["benchmark's own generate step for", a.protocol]
        split, test, protocols = protocol.split, data, (a.protocol,)
    else:
        data = WORK / "data" / f"{a.preset}-episodes-{a.pairs}"
        gen = ["generate", "--preset", a.preset, "--pairs", str(a.pairs), "--size", full.size["driving"], "--seed",
               "0", "--split", "episodes", "--workers", str(a.workers), "--out", str(data.relative_to(ROOT)),
               "--quiet"]  # fmt: skip
        print(f"[{a.cell}] data {data.relative_to(ROOT)}", flush=True)
        stereocalib_cli(gen, logs / f"generate-{data.name}.log")
        ensure_data("driving")
        split, test, protocols = "episodes", DATA, SHIPPED_PROTOCOLS

    run, out = WORK / "scale" / a.cell, RESULTS / a.cell
    kept = out / "run"
    train = ["train", "--config", a.config, "--data", str(data.relative_to(ROOT)), "--out", str(run.relative_to(ROOT)),
             "--max-epochs", str(a.epochs), "--patience", str(a.patience or a.epochs),
             "--batch-size", str(a.batch_size), "--split", split, "--seed", "0",
             "--backbone", a.backbone, "--input-size", a.input_size, "--quiet", *a.train_args.split()]  # fmt: skip
    checkpoint, test = str((run / "best.ckpt").relative_to(ROOT)), str(test.relative_to(ROOT))
    evaluate = {p: ["evaluate", "--checkpoint", checkpoint, "--data", test, "--split", "test",
                    "--out", str((out / p).relative_to(ROOT)), *PROTOCOLS[p].eval_args]
                for p in protocols}  # fmt: skip
    if not (kept / "done").exists():
        run.parent.mkdir(parents=True, exist_ok=True)
        _restore(run, kept)
        t0 = time.time()
        print(f"[{a.cell}] training, log {(logs / a.cell).relative_to(ROOT)}.log", flush=True)
        resume = ["--resume"] if (run / "last.ckpt").exists() else []
        _train(train + resume, run, kept, logs / f"{a.cell}.log", max(1, a.real_every), a.epochs, a.protocol is None)
        atomic_write_text(
            kept / "done", f"{time.strftime('%Y-%m-%d %H:%M:%S')} (this session {time.time() - t0:.0f} s)\n"
        )
        _keep(run, kept, done=True)
    _restore(run, kept)
    for protocol, command in evaluate.items():
        if not (out / protocol / "metrics.json").exists():
            stereocalib_cli(command, logs / f"{a.cell}.log")
    record = {
        "cell": a.cell,
        "commands": [" ".join(["stereocalib", *c]) for c in (gen, train, *evaluate.values())],
        "summary": {protocol: summary(out / protocol) for protocol in evaluate},
        "real": real_errors(run / "best.ckpt") if a.protocol is None else {},
    }
    atomic_write_text(out / "cell.json", json.dumps(record, indent=1) + "\n")
    if a.protocol:
        return
    atomic_write_text(out / "vs-shipped.md", _versus_shipped(a.cell, record))
    print((out / "vs-shipped.md").read_text())


def _versus_shipped(cell: str, record: dict) -> str:
    """A markdown table of the run's network beside the shipped one, on the shipped row's protocols (the shipped
    row's committed evaluations, ``bench/results/<protocol>/shipped``) and on the real sets (measured now)."""
    shipped = {p: summary(ROOT / "bench" / "results" / p / "shipped") for p in record["summary"]}
    rows = {cell: (record["summary"], record["real"]), "shipped": (shipped, real_errors(None))}
    head = ["network", "protocol", "fx NMAE", "HFoV median err [deg]", "HFoV within 5 deg", "baseline median [cm]",
            "height median [cm]", *(f"{name} fx err [%]" for name in REAL_COLUMNS.values())]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, (protocols, real) in rows.items():
        for i, (protocol, s) in enumerate(protocols.items()):
            cells = [name, protocol, f"{s['fx_nmae']:.3f}", f"{s['hfov_median_deg']:.2f}", f"{s['hfov_within_5']:.2f}",
                     f"{s['baseline_median_cm']:.1f}", f"{s['height_median_cm']:.1f}"]  # fmt: skip
            cells += [f"{real[k]['fx']:.0f}" if i == 0 and k in real else "" for k in REAL_COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        sys.exit("scale: stopped; rerun the same command to resume")
