"""The on-disk synthetic dataset (docs/design.md section 3): format, resumable deterministic writer, torch reader.

One folder::

    meta.json            format version, preset, seed, size, antialias, generator version, split protocol, pairs
    labels.csv           one row per pair, sorted by id: LABEL_COLUMNS (floats written repr-exact)
    left/ID.png          uint8 RGB
    right/ID.png         uint8 RGB
    disparity/ID.png     uint16, Cityscapes encoding p = round(256 d) + 1, d = (p - 1) / 256, 0 = invalid
                         (65535 = saturated, read as invalid; see SATURATED)
    camera/ID.json       Cityscapes camera JSON of the rig; its ``sample`` key holds the pair's labels row
    camera/ID.yml        raw presets only: the exact rig (both lenses, R, T) as an OpenCV stereo file
                         (:func:`stereocalib.io.opencv.dumps_raw`), written before the JSON

IDs are the pair index zero-padded to :data:`ID_DIGITS` digits. Every file is written atomically (temporary file,
then rename) and the camera JSON last, so a pair is finished exactly when its four files exist; a killed run
leaves no half file, and a rerun renders only the missing pairs and rebuilds ``labels.csv`` from the camera files.
PNGs are written by Pillow at a fixed compression level without timestamps, so the same (preset, seed, size,
antialias) gives byte-identical files for any number of workers; ``meta.json`` differs only in ``timings``.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import inspect
import io
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from PIL import Image
from tqdm import tqdm

from stereocalib._version import __version__
from stereocalib.atomic import atomic_write_bytes, atomic_write_text
from stereocalib.core import images
from stereocalib.core.camera import StereoRig
from stereocalib.core.params import RIG_FIELDS
from stereocalib.errors import StereocalibError
from stereocalib.io import cityscapes, opencv
from stereocalib.synth.presets import get_preset
from stereocalib.synth.splits import BLOCK, SHARES, SPLITS, assign_splits, check_protocol

FORMAT = "stereocalib-synthetic"
FORMAT_VERSION = 1
ID_DIGITS = 6
#: Resource limits of one dataset: pairs (the id width) and the image side in px (tests render tiny datasets;
#: calibrating a pair needs at least :data:`stereocalib.core.images.MIN_SIDE` px a side).
MAX_PAIRS = 10**ID_DIGITS
MIN_SIDE = 8
MAX_SIDE = 4096
#: Disparity PNG: p = round(DISPARITY_SCALE * d) + 1 for valid d > 0, clipped to [1, SATURATED]; 0 = invalid.
#: Valid disparities below 1/512 px (a point over 512 fx * baseline metres away) read back as 0, i.e. invalid.
#: The top code SATURATED marks "at least DISPARITY_MAX + 1/256 px": such a pixel (the uint16 range clipped it)
#: holds a lower bound, not a value, and reads back as invalid. The ``cvgl`` preset's huge offsets (|baseline| up
#: to 168 m) saturate most of its map; its labels (labels.csv, camera JSON) are exact regardless.
DISPARITY_SCALE = images.DISPARITY_STEPS
SATURATED = 65535
DISPARITY_MAX = (SATURATED - 2) / DISPARITY_SCALE
#: zlib level 2: 2.5x faster to encode than 6 on our renders, files 14 % larger.
PNG_COMPRESS_LEVEL = 2
#: Pairs per rendering task (one call of the render function).
CHUNK = 16
KINDS: tuple[str, ...] = ("left", "right", "disparity", "camera")
#: The extra file of a raw preset's pair: its exact calibration, camera/ID.yml (an OpenCV stereo file).
TRUTH = "truth"
LABEL_COLUMNS: tuple[str, ...] = (
    ("id", "split", "episode", "frame", "town") + RIG_FIELDS + ("disparity", "u_ref", "v_ref")
)
#: meta.json fields that must agree between runs writing into one folder.
IDENTITY = ("format", "format_version", "preset", "seed", "size", "antialias", "generator", "split")

RenderFn = Callable[..., list]


# --- format ---------------------------------------------------------------------------------------------------
def pair_id(index: int) -> str:
    """The file stem of pair ``index``: zero-padded decimal."""
    return f"{index:0{ID_DIGITS}d}"


def pair_paths(root: str | os.PathLike, pid: str) -> dict[str, Path]:
    """Paths of the files of pair ``pid`` (keys :data:`KINDS` and :data:`TRUTH`, which only raw presets write)."""
    root = Path(root)
    paths = {kind: root / kind / f"{pid}{'.json' if kind == 'camera' else '.png'}" for kind in KINDS}
    paths[TRUTH] = root / "camera" / f"{pid}.yml"
    return paths


def pair_kinds(preset: str) -> tuple[str, ...]:
    """The files a pair of ``preset`` has, in writing order (the camera JSON last): :data:`KINDS`, and for a raw
    preset (docs/design.md section 3.2) the truth file before the JSON."""
    extra = (TRUTH,) if get_preset(preset).raw is not None else ()
    return (*KINDS[:-1], *extra, KINDS[-1])


def encode_disparity(disparity: np.ndarray) -> np.ndarray:
    """Disparity [px] (H, W), NaN/0/negative invalid -> uint16 Cityscapes PNG values (see DISPARITY_SCALE)."""
    d = np.asarray(disparity, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    p = np.clip(np.round(np.where(valid, d, 0.0) * DISPARITY_SCALE) + 1, 1, SATURATED)
    return np.where(valid, p, 0).astype(np.uint16)


def decode_disparity(p: np.ndarray) -> np.ndarray:
    """uint16 Cityscapes PNG values -> disparity [px] float32, NaN where invalid (p = 0) or saturated (p = 65535)."""
    p = np.asarray(p)
    return np.where(p >= SATURATED, np.float32(np.nan), images.decode_disparity(p, offset=1)).astype(np.float32)


def png_bytes(array: np.ndarray) -> bytes:
    """Deterministic PNG bytes of a uint8 (H, W, 3) or uint16 (H, W) array (fixed compression, no metadata)."""
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(array)).save(buffer, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return buffer.getvalue()


def read_png(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as image:
            return np.array(image)
    except FileNotFoundError:
        raise StereocalibError(f"{path}: missing file of the synthetic dataset (regenerate it)") from None
    except OSError as e:
        raise StereocalibError(f"{path}: unreadable PNG ({e})") from None


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _csv_value(x: Any) -> str:
    return repr(float(x)) if isinstance(x, float | np.floating) else str(x)


# --- writer ---------------------------------------------------------------------------------------------------
@dataclass
class WriteSummary:
    """What :func:`write_dataset` did: pairs in the folder, rendered now, already there, seconds, split counts."""

    root: Path
    pairs: int
    rendered: int
    skipped: int
    seconds: float
    splits: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        rate = self.rendered / self.seconds if self.seconds > 0 else float("nan")
        counts = ", ".join(f"{k} {v}" for k, v in self.splits.items())
        return (
            f"{self.root}: {self.pairs} pairs ({self.rendered} rendered, {self.skipped} already there) in "
            f"{self.seconds:.1f} s ({rate:.1f} pairs/s); {counts}"
        )


def _default_render() -> RenderFn:
    try:
        from stereocalib.synth.render import render_samples
    except ModuleNotFoundError as e:
        if e.name not in ("numba", "llvmlite"):
            raise
        raise StereocalibError(
            "rendering needs numba: pip install 'stereocalib[synth]' (or pip install numba)"
        ) from None
    return render_samples


def _generator(render: RenderFn) -> dict[str, Any]:
    module = sys.modules.get(getattr(render, "__module__", ""), None)
    return {"stereocalib": __version__, "renderer": getattr(module, "RENDERER_VERSION", None)}


def _label_row(index: int, split: str, sample) -> dict[str, Any]:
    row: dict[str, Any] = {
        "id": pair_id(index),
        "split": split,
        "episode": int(sample.episode),
        "frame": int(sample.frame),
        "town": int(sample.town),
    }
    row.update(sample.rig.to_dict())
    row.update(disparity=float(sample.d_ref), u_ref=float(sample.u_ref), v_ref=float(sample.v_ref))
    return row


def _write_pair(root: Path, row: dict[str, Any], sample, kinds: tuple[str, ...] = KINDS) -> None:
    """The files ``kinds`` of one pair, each atomic, the camera JSON (the 'finished' mark) last."""
    paths = pair_paths(root, row["id"])
    atomic_write_bytes(paths["left"], png_bytes(np.asarray(sample.left, dtype=np.uint8)))
    atomic_write_bytes(paths["right"], png_bytes(np.asarray(sample.right, dtype=np.uint8)))
    atomic_write_bytes(paths["disparity"], png_bytes(encode_disparity(sample.disparity)))
    if TRUTH in kinds:
        atomic_write_text(paths[TRUTH], opencv.dumps_raw(sample.truth))
    record = {k: row[k] for k in ("id", "split", "episode", "frame", "town")}
    record.update({k: _num(row[k]) for k in ("disparity", "u_ref", "v_ref")})
    rig = StereoRig(**sample.rig.to_dict(), extra={**sample.rig.extra, "sample": record})
    atomic_write_text(paths["camera"], cityscapes.dumps(rig))


#: The last 12 bytes of every complete PNG file: the IEND chunk (length 0, type, CRC).
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def png_complete(path: Path) -> bool:
    """Whether ``path`` is a PNG that ends with its IEND chunk (a truncated or foreign file does not)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
            fh.seek(-len(PNG_END), os.SEEK_END)
            return head == b"\x89PNG\r\n\x1a\n" and fh.read() == PNG_END
    except OSError:
        return False


def _finished(root: Path, index: int, kinds: tuple[str, ...] = KINDS) -> bool:
    """Whether pair ``index`` is complete: its camera JSON (written last), three whole PNGs and the other files of
    ``kinds``. A pair whose PNG was truncated (a disk problem, a copy cut short) counts as unfinished, so a resumed
    run renders it again."""
    paths = pair_paths(root, pair_id(index))
    pngs = all(png_complete(paths[k]) for k in ("left", "right", "disparity"))
    return paths["camera"].exists() and pngs and all(paths[k].exists() for k in kinds if k not in KINDS)


def _row_from_camera(path: Path) -> dict[str, Any]:
    """The labels row of a finished pair, read back from its camera JSON (bit-exact floats)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        record = data["sample"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise StereocalibError(f"{path}: not a camera file of this dataset ({e}); delete it and rerun") from None
    rig = cityscapes.from_dict(data, str(path))
    row = {k: record[k] for k in ("id", "split", "episode", "frame", "town")}
    row.update(rig.to_dict())
    row.update({k: float("nan") if record[k] is None else float(record[k]) for k in ("disparity", "u_ref", "v_ref")})
    return row


def _render_chunk(
    indices: list[int],
    render: RenderFn,
    root: Path,
    preset: str,
    seed: int,
    size: tuple[int, int],
    antialias: int,
    protocol: str,
) -> list[dict[str, Any]]:
    """Render and write one chunk of pairs; returns their labels rows (runs in a worker or in-process)."""
    samples = render(preset, seed, indices, size=size, antialias=antialias)
    if len(samples) != len(indices):
        raise RuntimeError(f"render returned {len(samples)} samples for {len(indices)} indices")
    config_of = get_preset(preset).config_of
    splits = assign_splits(protocol, seed, indices, [config_of(s.episode) for s in samples])
    kinds = pair_kinds(preset)
    rows = []
    for index, split, sample in zip(indices, splits, samples):
        if np.shape(sample.left) != (size[1], size[0], 3):
            raise RuntimeError(f"render returned a {np.shape(sample.left)} image for size {size}")
        row = _label_row(index, split, sample)
        _write_pair(root, row, sample, kinds)
        rows.append(row)
    return rows


def _init_worker(parent: int) -> None:
    """A render worker: one torch thread, and it dies with the process that started it (a ``kill -9`` of
    ``generate`` must not leave workers that hold the dataset's lock and keep rendering)."""
    torch.set_num_threads(1)
    die_with_parent(parent)


def die_with_parent(parent: int) -> None:
    """Ask Linux to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG); elsewhere a no-op."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def _run_chunks(
    job: Callable[[list[int]], list[dict[str, Any]]], chunks: list[list[int]], workers: int
) -> Iterator[list[dict[str, Any]]]:
    """``job(chunk)`` for every chunk, yielding each result as it finishes; one torch thread per renderer in
    either mode, so the rendered bytes never depend on the worker count."""
    if workers == 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for chunk in chunks:
                yield job(chunk)
        finally:
            torch.set_num_threads(threads)
        return
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(job, chunk) for chunk in chunks]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def read_meta(root: str | os.PathLike) -> dict[str, Any]:
    """The parsed meta.json of a dataset folder; a missing or broken one is an error naming the path."""
    path = Path(root) / "meta.json"
    if not Path(root).is_dir():
        raise StereocalibError(f"{root}: no such dataset folder (create one with `stereocalib generate`)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StereocalibError(f"{path}: missing; {root} is not a synthetic dataset folder") from None
    except (OSError, ValueError) as e:
        raise StereocalibError(f"{path}: unreadable ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise StereocalibError(f"{path}: not the meta.json of a {FORMAT} dataset")
    return meta


def _check_folder(root: Path, meta: dict[str, Any]) -> None:
    """Refuse a folder holding another dataset, a different run, or foreign files."""
    if not root.exists():
        return
    if not root.is_dir():
        raise StereocalibError(f"{root}: exists and is not a folder; choose another --out")
    if not (root / "meta.json").exists():
        if any(root.iterdir()):
            raise StereocalibError(
                f"{root}: not empty and not a synthetic dataset (no meta.json); choose an empty or new --out folder"
            )
        return
    old = read_meta(root)
    keys = (*IDENTITY, "shard")
    diffs = [
        f"{k} {json.dumps(old.get(k))} (asked {json.dumps(meta.get(k))})" for k in keys if old.get(k) != meta.get(k)
    ]
    if diffs:
        raise StereocalibError(
            f"{root}: holds another dataset: {'; '.join(diffs)}; use another --out folder "
            "or the same settings to resume it"
        )
    if int(old.get("pairs", 0)) > meta["pairs"]:
        raise StereocalibError(
            f"{root}: already holds a run of {old['pairs']} pairs; pass --pairs "
            f"{old['pairs']} or more to resume it, or use another --out folder"
        )


def _open_folder(root: Path, meta: dict[str, Any]) -> None:
    """Make a checked dataset folder ready to write: its subfolders, no stale temporaries, meta.json (unfinished)."""
    for kind in KINDS:
        (root / kind).mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(root)
    atomic_write_text(root / "meta.json", json.dumps(meta, indent=2) + "\n")


def _remove_stale_temporaries(root: Path) -> None:
    """Delete temporary files (``.NAME.*.tmp``, see stereocalib.atomic) left by a killed run."""
    for folder in (root, *(root / k for k in KINDS)):
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def writer_lock(root: str | os.PathLike) -> Iterator[None]:
    """Hold the exclusive lock on writing dataset folder ``root`` (a ``.NAME.lock`` file beside it): a second
    writer says on stderr that it waits, then waits for the first to finish. No lock where ``fcntl`` is missing."""
    try:
        import fcntl
    except ImportError:  # Windows: one writer per folder is then up to the user
        yield
        return
    root = Path(root).resolve()  # one lock per real folder, whatever symlinked path names it
    root.parent.mkdir(parents=True, exist_ok=True)
    with open(root.parent / f".{root.name}.lock", "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"{root}: another process is writing this dataset; waiting for it to finish", file=sys.stderr)
            fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _one_writer(func: Callable) -> Callable:
    """Run ``func`` holding :func:`writer_lock` on its ``root`` argument."""
    signature = inspect.signature(func)

    @functools.wraps(func)
    def locked(*args, **kwargs):
        with writer_lock(signature.bind(*args, **kwargs).arguments["root"]):
            return func(*args, **kwargs)

    return locked


def write_labels(root: Path, rows: dict[int, dict[str, Any]]) -> None:
    """labels.csv (atomically) from per-pair rows keyed by index, sorted by index."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(LABEL_COLUMNS)
    for index in sorted(rows):
        writer.writerow([_csv_value(rows[index][k]) for k in LABEL_COLUMNS])
    atomic_write_text(root / "labels.csv", buffer.getvalue())


@_one_writer
def write_dataset(
    root: str | os.PathLike,
    preset: str,
    pairs: int,
    seed: int = 0,
    size: tuple[int, int] | None = None,
    split: str = "frames",
    workers: int = 1,
    antialias: int = 2,
    render: RenderFn | None = None,
    progress: bool = True,
    chunk: int = CHUNK,
    shard: tuple[int, int] | None = None,
) -> WriteSummary:
    """Render pairs 0..pairs-1 of (preset, seed) at ``size`` = (W, H) into ``root``, resuming a previous run.

    ``render`` has the signature of :func:`stereocalib.synth.render.render_samples` (the default); ``workers``
    processes render chunks of ``chunk`` pairs; ``split`` is the protocol of :mod:`stereocalib.synth.splits`.
    Files are byte-identical for any ``workers`` and across interrupted and resumed runs. ``shard`` = (k, n):
    only part k (0-based) of n, the pairs of :func:`shard_range`; :func:`merge_shards` joins the n parts into the
    folder one run writes.
    """
    render = render or _default_render()
    spec = get_preset(preset)
    size = spec.size if size is None else (int(size[0]), int(size[1]))
    check_protocol(split)
    for name, value in (
        ("pairs", pairs),
        ("workers", workers),
        ("antialias", antialias),
        ("chunk", chunk),
        ("width", size[0]),
        ("height", size[1]),
    ):
        if int(value) < 1:
            raise StereocalibError(f"{name} must be a positive integer, got {value}")
    if int(pairs) > MAX_PAIRS:
        raise StereocalibError(f"pairs {pairs}: at most {MAX_PAIRS:,} pairs per dataset (ids have {ID_DIGITS} digits)")
    if min(size) < MIN_SIDE or max(size) > MAX_SIDE:
        raise StereocalibError(
            f"size {size[0]}x{size[1]}: each side must be {MIN_SIDE} to {MAX_SIDE} px (calibrating a pair needs at "
            f"least {images.MIN_SIDE} px a side)"
        )
    if int(antialias) > 4:
        raise StereocalibError(f"antialias {antialias}: at most 4 samples per axis")
    lo, hi = shard_range(int(pairs), shard) if shard is not None else (0, int(pairs))
    root = Path(root)
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "preset": preset,
        "seed": int(seed),
        "size": list(size),
        "antialias": int(antialias),
        "generator": _generator(render),
        "split": {"protocol": split, "block": BLOCK, "shares": dict(zip(SPLITS, SHARES))},
        "disparity_encoding": "uint16 PNG: d = (p - 1) / 256 px; p = 0 invalid, p = 65535 saturated",
        "pairs": int(pairs),
        "complete": False,
    }
    if shard is not None:
        meta["shard"] = {"index": int(shard[0]), "count": int(shard[1]), "range": [lo, hi]}
    _check_folder(root, meta)
    _open_folder(root, meta)

    kinds = pair_kinds(preset)
    done = [i for i in range(lo, hi) if _finished(root, i, kinds)]
    rows = {i: _row_from_camera(pair_paths(root, pair_id(i))["camera"]) for i in done}
    todo = [i for i in range(lo, hi) if i not in rows]
    chunks = [todo[k : k + chunk] for k in range(0, len(todo), chunk)]
    start = time.perf_counter()
    bar = tqdm(total=hi - lo, initial=len(done), unit="pair", desc=f"generate {preset}", disable=not progress)
    try:
        job = functools.partial(
            _render_chunk,
            render=render,
            root=root,
            preset=preset,
            seed=int(seed),
            size=size,
            antialias=int(antialias),
            protocol=split,
        )
        for new in _run_chunks(job, chunks, workers):
            for row in new:
                rows[int(row["id"])] = row
            bar.update(len(new))
    finally:
        bar.close()
        # Also the pairs finished on disk by a chunk that did not complete (a worker died, Ctrl-C).
        for i in todo:
            if i not in rows and _finished(root, i, kinds):
                rows[i] = _row_from_camera(pair_paths(root, pair_id(i))["camera"])
        write_labels(root, rows)
    seconds = time.perf_counter() - start
    meta.update(complete=True, timings={"seconds": round(seconds, 3), "rendered": len(todo), "workers": workers})
    atomic_write_text(root / "meta.json", json.dumps(meta, indent=2) + "\n")
    counts = {s: sum(r["split"] == s for r in rows.values()) for s in SPLITS}
    return WriteSummary(root, hi - lo, len(todo), len(done), seconds, counts)


def shard_range(pairs: int, shard: tuple[int, int]) -> tuple[int, int]:
    """Pairs [lo, hi) of part k of n: contiguous, sizes differing by at most one, so episodes stay together."""
    k, n = int(shard[0]), int(shard[1])
    if n < 1 or not 0 <= k < n:
        raise StereocalibError(f"shard {k}/{n}: expected K/N with 0 <= K < N (parts are numbered from 0)")
    if n > pairs:
        raise StereocalibError(f"shard {k}/{n}: more parts than the {pairs} pairs")
    return k * pairs // n, (k + 1) * pairs // n


@_one_writer
def merge_shards(parts: list[str | os.PathLike], root: str | os.PathLike, progress: bool = True) -> WriteSummary:
    """The folder a single :func:`write_dataset` run writes, from the finished parts of a sharded one: every
    part must be complete and of the same run, and together they must cover each pair exactly once. Files are
    hard-linked (copied where links are impossible); labels.csv and meta.json are written as a single run writes
    them (meta.json differs only in ``timings``). Resumable."""
    parts, root = [Path(p) for p in parts], Path(root)
    if not parts:
        raise StereocalibError("no shard folders to merge")
    metas = [read_meta(p) for p in parts]
    first = metas[0]
    for part, meta in zip(parts, metas):
        if "shard" not in meta:
            raise StereocalibError(f"{part}: not a shard (its meta.json has no shard); give the --shard folders")
        if not meta.get("complete"):
            raise StereocalibError(f"{part}: unfinished shard; rerun its `stereocalib generate --shard` to finish it")
        diffs = [k for k in (*IDENTITY, "pairs") if meta.get(k) != first.get(k)]
        if diffs or meta["shard"]["count"] != first["shard"]["count"]:
            raise StereocalibError(f"{part}: another run than {parts[0]} (differs in {', '.join(diffs) or 'count'})")
    count, pairs = first["shard"]["count"], int(first["pairs"])
    indices = sorted(m["shard"]["index"] for m in metas)
    if indices != list(range(count)):
        missing = sorted(set(range(count)) - set(indices))
        twice = sorted({i for i in indices if indices.count(i) > 1})
        raise StereocalibError(
            f"shards of {count} parts: "
            + "; ".join(
                ([f"missing {', '.join(map(str, missing))}"] if missing else [])
                + ([f"given twice {', '.join(map(str, twice))}"] if twice else [])
            )
        )
    meta = {k: v for k, v in first.items() if k not in ("shard", "timings")}
    meta["complete"] = False
    _check_folder(root, meta)
    if any(root.resolve() == p.resolve() for p in parts):
        raise StereocalibError(f"{root}: is one of the shards; choose another --out folder")
    _open_folder(root, meta)
    start = time.perf_counter()
    owner = {}
    for part, m in zip(parts, metas):
        owner.update(dict.fromkeys(range(*m["shard"]["range"]), part))
    rows, done = {}, 0
    kinds = pair_kinds(first["preset"])
    for index in tqdm(range(pairs), unit="pair", desc="merge", disable=not progress):
        target = pair_paths(root, pair_id(index))
        if not _finished(root, index, kinds):
            if not _finished(owner[index], index, kinds):
                raise StereocalibError(
                    f"{owner[index]}: pair {pair_id(index)} missing or truncated; rerun its `stereocalib generate "
                    "--shard` to repair it"
                )
            origin = pair_paths(owner[index], pair_id(index))
            for kind in kinds:
                _link_or_copy(origin[kind], target[kind])
        else:
            done += 1
        rows[index] = _row_from_camera(target["camera"])
    write_labels(root, rows)
    seconds = time.perf_counter() - start
    meta.update(complete=True, timings={"seconds": round(seconds, 3), "rendered": 0, "merged_shards": count})
    atomic_write_text(root / "meta.json", json.dumps(meta, indent=2) + "\n")
    counts = {s: sum(r["split"] == s for r in rows.values()) for s in SPLITS}
    return WriteSummary(root, pairs, 0, done, seconds, counts)


def _link_or_copy(source: Path, target: Path) -> None:
    """``target`` as a hard link to ``source`` (a byte copy where links are impossible), replacing atomically."""
    if target.exists() and os.path.samefile(source, target):
        return  # rename() onto another link of the same file would do nothing and leave the temporary behind
    tmp = target.with_name(f".{target.name}.link.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(source, tmp)
    except OSError:
        tmp.write_bytes(source.read_bytes())
    os.replace(tmp, target)


@_one_writer
def resplit_dataset(
    source: str | os.PathLike, root: str | os.PathLike, split: str, progress: bool = True
) -> WriteSummary:
    """A copy of the finished dataset ``source`` whose pairs are split under protocol ``split``, in ``root``.

    The rendered images do not depend on the split, so ``root`` gets exactly the files :func:`write_dataset` would
    render for (preset, seed, size, antialias) with ``split``: the PNGs are hard-linked from ``source`` and only the
    camera JSONs (which carry each pair's split) and labels.csv are rewritten. Resumable like :func:`write_dataset`.
    """
    source, root = Path(source), Path(root)
    old = read_meta(source)
    if not old.get("complete"):
        raise StereocalibError(f"{source}: unfinished dataset; finish it with `stereocalib generate` first")
    check_protocol(split)
    labels = read_labels(source)
    indices = [int(i) for i in labels["id"]]
    kinds = pair_kinds(old["preset"])
    broken = [i for i in indices if not _finished(source, i, kinds)]
    if broken:  # check everything before linking anything: no partial copy of a damaged source
        raise StereocalibError(
            f"{source}: {len(broken)} pair(s) missing or truncated (first: {pair_id(broken[0])}); rerun "
            f"`stereocalib generate` with the source's options on {source} to repair it"
        )
    meta = {**{k: v for k, v in old.items() if k != "timings"}, "complete": False}
    meta["split"] = {"protocol": split, "block": BLOCK, "shares": dict(zip(SPLITS, SHARES))}
    _check_folder(root, meta)
    if root.resolve() == source.resolve():
        raise StereocalibError(f"{root}: is the source dataset itself; choose another --out folder")
    _open_folder(root, meta)
    start = time.perf_counter()
    config_of = get_preset(old["preset"]).config_of
    splits = assign_splits(split, int(old["seed"]), indices, [config_of(int(e)) for e in labels["episode"]])
    rows, done = {}, 0
    for index, new_split in tqdm(list(zip(indices, splits)), unit="pair", desc="resplit", disable=not progress):
        target = pair_paths(root, pair_id(index))
        if _finished(root, index, kinds):
            rows[index] = _row_from_camera(target["camera"])
            done += 1
            continue
        origin = pair_paths(source, pair_id(index))
        for kind in kinds[:-1]:  # all but the camera JSON, which carries the split
            _link_or_copy(origin[kind], target[kind])
        data = json.loads(origin["camera"].read_text(encoding="utf-8"))
        data["sample"]["split"] = new_split
        rig = cityscapes.from_dict(data, str(origin["camera"]))
        atomic_write_text(target["camera"], cityscapes.dumps(rig))
        rows[index] = _row_from_camera(target["camera"])
    write_labels(root, rows)
    seconds = time.perf_counter() - start
    meta.update(complete=True, timings={"seconds": round(seconds, 3), "rendered": 0, "resplit_from": str(source)})
    atomic_write_text(root / "meta.json", json.dumps(meta, indent=2) + "\n")
    counts = {s: sum(r["split"] == s for r in rows.values()) for s in SPLITS}
    return WriteSummary(root, len(rows), 0, done, seconds, counts)


# --- reader ---------------------------------------------------------------------------------------------------
def read_labels(root: str | os.PathLike) -> pd.DataFrame:
    """labels.csv of a dataset folder as a DataFrame (columns LABEL_COLUMNS; id kept as the zero-padded string)."""
    read_meta(root)
    path = Path(root) / "labels.csv"
    try:
        # Parsed as text, then converted by Python's correctly rounded float(): bit-exact on every pandas version.
        labels = pd.read_csv(path, dtype=str, keep_default_na=False)
    except FileNotFoundError:
        raise StereocalibError(f"{path}: missing; rerun `stereocalib generate` on {root} to finish it") from None
    except (OSError, ValueError, pd.errors.ParserError) as e:
        raise StereocalibError(f"{path}: unreadable ({e})") from None
    missing = [c for c in LABEL_COLUMNS if c not in labels.columns]
    if missing:
        raise StereocalibError(f"{path}: missing columns {', '.join(missing)}")
    try:
        for column in LABEL_COLUMNS[2:]:
            kind = int if column in ("episode", "frame", "town") else float
            labels[column] = np.array([kind(x) for x in labels[column]], dtype=np.int64 if kind is int else float)
    except ValueError as e:
        raise StereocalibError(f"{path}: bad value in column {column!r} ({e})") from None
    return labels


__all__ = [
    "FORMAT_VERSION",
    "LABEL_COLUMNS",
    "WriteSummary",
    "decode_disparity",
    "encode_disparity",
    "pair_id",
    "pair_kinds",
    "pair_paths",
    "read_labels",
    "read_meta",
    "write_dataset",
    "write_labels",
]
