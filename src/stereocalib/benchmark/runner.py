"""The resumable benchmark runner: generate (or reuse) each dataset, train each method, evaluate each cell.

Every step is a `stereocalib` subprocess, so a crash in one cell does not end the run, and every step
resumes: `generate` continues a dataset, `train --resume` continues from ``last.ckpt``, and a cell whose
``metrics.json`` exists for this run size and evaluation path (:data:`EVALUATION_PATH`) is skipped. Protocols
whose training data and options agree share one trained model (e.g. `driving-episodes` and `synth-right` differ
only at test time).
Layout: ``<work>/data/<preset>-<split>-<size>/``, ``<work>/runs/<size>/<train-key>/<method>/``,
``<results>/<protocol>/<method>/{metrics.json, cell.json}``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from stereocalib.atomic import atomic_write_text
from stereocalib.benchmark.protocols import Protocol, RunSize
from stereocalib.errors import StereocalibError

#: How a cell's models were evaluated. A cell written by another path is stale and runs again (its trained model
#: is reused when its run folder is there): "estimator" = through Calibrator.predict_batch, as `predict` does.
EVALUATION_PATH = "estimator"

#: Geometry rows (issue: refinement from the pair itself): method -> the network giving its prior (None: the
#: true intrinsics and baseline are given instead).
GEOMETRY_METHODS: dict[str, str | None] = {"geometric": None, "hybrid": "sn-cpl-a"}
#: The model that ships in the package, evaluated as a user gets it (``evaluate`` without ``--checkpoint``); no
#: training. It runs on the protocols of its own label semantics whose test pairs it never trained on
#: (:data:`SHIPPED_PROTOCOLS`): `driving-frames` tests on images of its training split, and `cvgl-frames` labels the
#: extrinsics in CVGL semantics (right camera from left), which it does not predict.
SHIPPED = "shipped"
SHIPPED_PROTOCOLS = ("driving-episodes", "cross-town", "synth-right")


def swaps_backbone(config: Path) -> bool:
    """Whether the run size's backbone replaces the config's: not for methods defined by their network
    (Deep-Homo's HomographyNet) or that have none (Average)."""
    from stereocalib.training.config import TrainConfig

    c = TrainConfig.load(config)
    return c.arch != "average" and c.backbone != "homographynet"


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "stereocalib", *args]


class BenchmarkRunner:
    """Runs (protocol x method) cells for one run size; see the module docstring for the layout."""

    def __init__(
        self,
        size: RunSize,
        results: Path,
        work: Path,
        configs: Path,
        seed: int = 0,
        workers: int = 1,
        log: Callable[[str], None] = print,
        train_seed: int | None = None,
    ) -> None:
        """``seed`` renders the datasets; ``train_seed`` (default: ``seed``) seeds the training runs, so that
        several training seeds on the same data measure the run-to-run spread."""
        self.size, self.results, self.work, self.configs = size, Path(results), Path(work), Path(configs)
        self.seed, self.workers, self.log = seed, workers, log
        self.train_seed = seed if train_seed is None else train_seed

    # --- steps ---------------------------------------------------------------------------------------
    def _run(self, cmd: list[str], logfile: Path) -> None:
        logfile.parent.mkdir(parents=True, exist_ok=True)
        self.log("  $ " + " ".join(cmd[2:] if cmd[:2] == [sys.executable, "-m"] else cmd))
        with open(logfile, "a", encoding="utf-8") as fh:
            fh.write(f"\n$ {' '.join(cmd)}\n")
            fh.flush()
            code = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT)
        if code != 0:
            tail = logfile.read_text(encoding="utf-8").strip().splitlines()[-1:] or [""]
            raise StereocalibError(f"step failed (exit {code}): {tail[0]} (full log: {logfile})")

    def dataset(self, protocol: Protocol) -> Path:
        """Generate (or resume) the protocol's dataset; return its folder."""
        size = self.size.size.get(protocol.preset)
        folder = self.work / "data" / f"{protocol.preset}-{protocol.split}-{self.size.name}"
        cmd = _cli(
            "generate",
            "--preset",
            protocol.preset,
            "--pairs",
            str(self.size.pairs),
            "--seed",
            str(self.seed),
            "--split",
            protocol.split,
            "--workers",
            str(self.workers),
            "--out",
            str(folder),
            "--quiet",
        )
        if size:
            cmd += ["--size", size]
        source = self._sibling(protocol, folder)
        if source is not None:  # the same renders under another split protocol: reuse them instead of rendering
            cmd = _cli("generate", "--from", str(source), "--split", protocol.split, "--out", str(folder), "--quiet")
        self._run(cmd, self.work / "logs" / f"generate-{folder.name}.log")
        return folder

    def _sibling(self, protocol: Protocol, folder: Path) -> Path | None:
        """A finished dataset of the same preset, seed and run size under another split protocol, if ``folder`` is
        not finished itself: its images are reused (a partly reused ``folder`` resumes the same way)."""
        from stereocalib.synth.splits import SPLIT_PROTOCOLS
        from stereocalib.synth.writer import read_meta

        def finished(path: Path) -> bool:
            try:
                meta = read_meta(path)
            except StereocalibError:
                return False
            return bool(meta.get("complete")) and meta.get("pairs") == self.size.pairs and meta.get("seed") == self.seed

        if finished(folder):
            return None
        for other in SPLIT_PROTOCOLS:
            path = folder.with_name(f"{protocol.preset}-{other}-{self.size.name}")
            if other != protocol.split and finished(path):
                return path
        return None

    def train_key(self, protocol: Protocol) -> str:
        """The run folder's name: protocols that train alike share it; another training seed gets its own."""
        seed = [f"seed{self.train_seed}"] if self.train_seed != self.seed else []
        return "-".join([protocol.preset, protocol.split, *(a.strip("-") for a in protocol.train_args), *seed])

    def train(self, protocol: Protocol, method: str, data: Path) -> tuple[Path, list[str]]:
        """Train (or resume, or reuse) the method for the protocol; return the run folder and the command."""
        config = self.configs / f"{method}.yaml"
        if not config.is_file():
            raise StereocalibError(f"{config}: no config for method '{method}'")
        run = self.work / "runs" / self.size.name / self.train_key(protocol) / method
        from stereocalib.training.config import builtin_configs

        # A built-in config by its name (what a user types, and a path-free record in cell.json).
        spec = method if config.parent.resolve() == builtin_configs().resolve() else str(config)
        cmd = _cli("train", "--config", spec, "--data", str(data), "--out", str(run),
                   "--max-epochs", str(self.size.max_epochs), "--batch-size", str(self.size.batch_size),
                   "--split", protocol.split, "--seed", str(self.train_seed), *protocol.train_args)  # fmt: skip
        if swaps_backbone(config):
            cmd += ["--backbone", self.size.backbone]
        input_size = self.size.network_input(method, protocol.preset)
        if input_size:
            cmd += ["--input-size", input_size]
        if not (run / "done").exists():
            self._run(cmd + (["--resume"] if (run / "last.ckpt").exists() else []), run.parent / f"{method}.log")
            atomic_write_text(run / "done", time.strftime("%Y-%m-%d %H:%M:%S\n"))
        else:
            self.log(f"  reusing trained model {run}")
        return run, cmd

    def cell(self, protocol: Protocol, method: str) -> Path:
        """Run one (protocol, method) cell unless its results for this size exist; return its folder."""
        out = self.results / protocol.name / method
        info = out / "cell.json"
        if (out / "metrics.json").exists() and info.exists():
            record = json.loads(info.read_text())
            if record.get("size") == self.size.name and record.get("evaluation") == EVALUATION_PATH:
                self.log(f"[{protocol.name} / {method}] done, skipping")
                return out
        if method == SHIPPED and protocol.name not in SHIPPED_PROTOCOLS:
            raise StereocalibError(
                f"{protocol.name}: no shipped row (its test images or label semantics are not the shipped model's; "
                f"see benchmark.runner.SHIPPED); it runs on {', '.join(SHIPPED_PROTOCOLS)}"
            )
        self.log(f"[{protocol.name} / {method}]")
        t0 = time.time()
        data = self.dataset(protocol)
        commands, config_method = [], method
        if method == SHIPPED or method in GEOMETRY_METHODS:
            # No training of its own: the shipped model; `geometric` needs no network; `hybrid` refines the prior
            # network's estimate.
            eval_cmd = _cli("evaluate", "--method", method, "--data", str(data), "--split", "test", "--out", str(out),
                            *protocol.eval_args)  # fmt: skip
            config_method = GEOMETRY_METHODS.get(method)
            if config_method:
                run, train_cmd = self.train(protocol, config_method, data)
                commands.append(train_cmd)
                eval_cmd += ["--checkpoint", str(run / "best.ckpt")]
        else:
            run, train_cmd = self.train(protocol, method, data)
            commands.append(train_cmd)
            eval_cmd = _cli("evaluate", "--checkpoint", str(run / "best.ckpt"), "--data", str(data), "--split", "test",
                            "--out", str(out), *protocol.eval_args)  # fmt: skip
        commands.append(eval_cmd)
        self._run(eval_cmd, self.work / "logs" / f"evaluate-{protocol.name}-{method}.log")
        record = {
            "protocol": protocol.name,
            "description": protocol.description,
            "method": method,
            "size": self.size.name,
            "evaluation": EVALUATION_PATH,
            "pairs": self.size.pairs,
            "image_size": self.size.size.get(protocol.preset),
            "backbone": self.size.backbone if config_method else None,
            "input_size": self.size.network_input(config_method, protocol.preset) if config_method else None,
            "max_epochs": self.size.max_epochs if config_method else None,
            "seed": self.seed,
            "train_seed": self.train_seed,
            "config": (self.configs / f"{config_method}.yaml").read_text(encoding="utf-8") if config_method else None,
            "commands": [" ".join(["stereocalib", *c[3:]]) for c in commands],
            "seconds": round(time.time() - t0, 1),
        }
        atomic_write_text(info, json.dumps(record, indent=2) + "\n")
        return out

    def run(self, protocols: Sequence[Protocol], methods: Sequence[str]) -> list[str]:
        """All cells; a failing cell is reported and the run goes on. Returns the failures."""
        failures = []
        for protocol in protocols:
            for method in methods:
                try:
                    self.cell(protocol, method)
                except StereocalibError as e:
                    self.log(f"[{protocol.name} / {method}] FAILED: {e}")
                    failures.append(f"{protocol.name}/{method}: {e}")
        return failures
