"""COLMAP (pycolmap) as the self-calibration's peer: incremental SfM on a drive's left images, one shared camera.

    python bench/colmap_peer.py [--drives 20] [--out bench/results/colmap_peer] [--models SIMPLE_RADIAL,...]

For each drive (the same rendered turning drives as ``bench/selfcal.py`` and the real drives in
../shared/data/real), pycolmap extracts SIFT features, matches them sequentially (overlap 10 frames) and runs the
incremental mapper with one camera for all images, for each camera model in ``--models``:
``SIMPLE_RADIAL`` (COLMAP's default: f, cx, cy, k; the principal point held at the image centre, COLMAP's
default ``ba_refine_principal_point = False``), ``SIMPLE_PINHOLE`` with ``ba_refine_principal_point`` on (the
configuration of issue 30's report) and ``PINHOLE`` with it on. The largest reconstruction's camera is the answer;
no reconstruction is a failure. One row per drive and model in ``rows.jsonl`` as it finishes (a rerun skips what
is done); ``summary.md`` puts them beside ours from ``bench/selfcal.py``'s ``sequences.jsonl`` (same frames).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selfcal import FRAMES, ROOT, real_jobs, truth_of_pair  # noqa: E402

from stereocalib.atomic import atomic_write_text  # noqa: E402

MODELS = ("SIMPLE_RADIAL", "SIMPLE_PINHOLE", "PINHOLE")
#: Sequential matching overlap [frames]: every frame is matched to the next 10 (COLMAP's default).
OVERLAP = 10


def colmap_camera(images: list[Path], model: str, threads: int = 1) -> dict:
    """Run pycolmap on ``images`` (one folder's files) with one shared camera of ``model``: the camera's fx, fy,
    u0, v0 (COLMAP's pixel centres are at +0.5: converted to ours), extra parameters, registered images, seconds."""
    import pycolmap

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "images").mkdir()
        for path in images:
            os.symlink(path.resolve(), tmp / "images" / path.name)
        database = tmp / "database.db"
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = model
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = threads
        pycolmap.extract_features(database, tmp / "images", camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extraction,
                                  device=pycolmap.Device.cpu)  # fmt: skip
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = OVERLAP
        pycolmap.match_sequential(database, pairing_options=pairing, device=pycolmap.Device.cpu)
        options = pycolmap.IncrementalPipelineOptions()
        options.ba_refine_principal_point = model != "SIMPLE_RADIAL"
        options.num_threads = threads
        options.random_seed = 0
        reconstructions = pycolmap.incremental_mapping(database, tmp / "images", tmp / "sparse", options=options)
    seconds = time.perf_counter() - t0
    if not reconstructions:
        return {"model": model, "registered": 0, "seconds": seconds}
    best = max(reconstructions.values(), key=lambda r: r.num_reg_images())
    camera = next(iter(best.cameras.values()))
    p = list(camera.params)
    if model == "PINHOLE":
        fx, fy, cx, cy, extra = p[0], p[1], p[2], p[3], p[4:]
    else:
        fx = fy = p[0]
        cx, cy, extra = p[1], p[2], p[3:]
    return {"model": model, "registered": int(best.num_reg_images()), "images": len(images), "fx": fx, "fy": fy,
            "u0": cx - 0.5, "v0": cy - 0.5, "extra": extra, "seconds": seconds}  # fmt: skip


def drive_jobs(drives: int, data: Path) -> list[tuple[str, list[Path], object]]:
    """(name, left image paths, truth rig) of the rendered drives and of the real drives present."""
    jobs = []
    for e in range(drives):
        ids = [f"{i:06d}" for i in range(e * FRAMES, (e + 1) * FRAMES)]
        jobs.append((f"drive-{e:02d}", [data / "left" / f"{i}.png" for i in ids],
                     truth_of_pair(data / "camera" / f"{ids[0]}.json")))  # fmt: skip
    for name, pairs, truth in real_jobs():
        jobs.append((name, [Path(a) for _, a, _ in pairs], truth))
    return jobs


def summary_table(rows: list[dict], ours: dict[str, dict]) -> str:
    """Markdown: per drive, COLMAP's fx / u0 / v0 errors, time and failures per model beside ours."""
    lines = [
        "| drive | method | fx err [%] | u0 err [px] | v0 err [px] | registered | s |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["name"] for r in rows):
        mine = ours.get(name)
        if mine:
            lines.append(
                f"| {name} | stereocalib | {100 * mine['fx']['relative_error']:+.2f} | {mine['u0']['error']:+.1f} | "
                f"{mine['v0']['error']:+.1f} | all | {mine['seconds']:.0f} |"
            )
        for r in (r for r in rows if r["name"] == name):
            if not r.get("registered"):
                lines.append(f"| {name} | COLMAP {r['model']} | failed | | | 0 | {r['seconds']:.0f} |")
                continue
            t = r["truth"]
            lines.append(
                f"| {name} | COLMAP {r['model']} | {100 * (r['fx'] / t['fx'] - 1):+.2f} | {r['u0'] - t['u0']:+.1f} | "
                f"{r['v0'] - t['v0']:+.1f} | {r['registered']}/{r['images']} | {r['seconds']:.0f} |"
            )
    return "\n".join(lines) + "\n"


def medians(rows: list[dict], ours: dict[str, dict], synthetic: bool) -> list[str]:
    """Median |errors| and failures over the rendered (or the real) drives, per method."""

    def med(values):
        values = [v for v in values if math.isfinite(v)]
        return statistics.median(values) if values else math.nan

    chosen = [r for r in rows if r["name"].startswith("drive-") == synthetic]
    lines = [
        "| method | drives | failed | fx median abs err [%] | u0 [px] | v0 [px] | median s |",
        "|---|---|---|---|---|---|---|",
    ]
    names = sorted({r["name"] for r in chosen})
    mine = [ours[n] for n in names if n in ours]
    if mine:
        lines.append(
            f"| stereocalib | {len(mine)} | 0 | {med([100 * abs(m['fx']['relative_error']) for m in mine]):.2f} | "
            f"{med([abs(m['u0']['error']) for m in mine]):.1f} | {med([abs(m['v0']['error']) for m in mine]):.1f} | "
            f"{med([m['seconds'] for m in mine]):.0f} |"
        )
    for model in dict.fromkeys(r["model"] for r in chosen):
        rs = [r for r in chosen if r["model"] == model]
        ok = [r for r in rs if r.get("registered")]
        lines.append(
            f"| COLMAP {model} | {len(rs)} | {len(rs) - len(ok)} | "
            f"{med([100 * abs(r['fx'] / r['truth']['fx'] - 1) for r in ok]):.2f} | "
            f"{med([abs(r['u0'] - r['truth']['u0']) for r in ok]):.1f} | "
            f"{med([abs(r['v0'] - r['truth']['v0']) for r in ok]):.1f} | {med([r['seconds'] for r in rs]):.0f} |"
        )
    return lines


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--drives", type=int, default=20)
    p.add_argument("--models", default=",".join(MODELS))
    p.add_argument("--only", help="comma-separated drive names (default: all)")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "colmap_peer")
    p.add_argument("--work", type=Path, default=ROOT / "bench" / "work")
    p.add_argument("--machine", default=f"{os.cpu_count()}-core CPU (this project's dev machine)")
    args = p.parse_args()
    import pycolmap

    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "rows.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    done = {(r["name"], r["model"]) for r in rows}
    only = set(args.only.split(",")) if args.only else None
    for name, images, truth in drive_jobs(args.drives, args.work / "data" / "drives"):
        if only and name not in only:
            continue
        for model in args.models.split(","):
            if (name, model) in done:
                continue
            r = {"name": name, **colmap_camera(images, model),
                 "truth": {n: getattr(truth, n) for n in ("fx", "fy", "u0", "v0")}}  # fmt: skip
            rows.append(r)
            with log.open("a") as f:
                f.write(json.dumps(r) + "\n")
            fx = f"fx {100 * (r['fx'] / truth.fx - 1):+.2f} %" if r.get("registered") else "failed"
            print(f"{name} {model}: {fx}, {r['seconds']:.0f} s", flush=True)
    ours_log = ROOT / "bench" / "results" / "selfcal" / "sequences.jsonl"
    ours = {r["name"]: r for r in map(json.loads, ours_log.read_text().splitlines())} if ours_log.exists() else {}
    text = [
        "# COLMAP beside the self-calibration, same frames",
        "",
        f"Command: `python bench/colmap_peer.py`; machine: {args.machine}; pycolmap {pycolmap.__version__} "
        "(CPU, 1 thread). COLMAP sees the left images only (monocular SfM, one shared camera); ours sees the "
        "stereo pairs (`bench/selfcal.py`, shipped prior, baseline known). One run each.",
        "",
        "## Rendered turning drives",
        "",
        *medians(rows, ours, True),
        "",
        "## Real drives",
        "",
        *medians(rows, ours, False),
        "",
        "## Per drive",
        "",
        summary_table(rows, ours),
    ]
    atomic_write_text(args.out / "summary.md", "\n".join(text))
    print(args.out / "summary.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
