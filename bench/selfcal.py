"""Benchmark of sequence self-calibration (docs/design.md section 6): synthetic turning drives of unseen rigs
and the real KITTI sequences of ../shared/data/real.

    python bench/selfcal.py [--drives 20] [--out bench/results/selfcal] [--work bench/work]
    python bench/selfcal.py --seed 11 --fit-sigma --out bench/results/selfcal_sigma   # the sigmas' calibration

Each drive is one episode of the ``drive`` preset (24 frames, 640x320, a turn part-way; seed 7, rigs never used
for training), rendered by ``stereocalib generate`` (resumable). Every sequence goes through
``Calibrator.predict_sequence`` with the shipped model, self-calibration on, the ground-plane refinement on and
the baseline given as known (so the height is metric). Results are written per sequence as they finish
(``sequences.jsonl``; a rerun skips what is done), then ``summary.json`` and ``summary.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from stereocalib.atomic import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real"
FRAMES = 24
SEED = 7


def truth_of_pair(camera_json: Path):
    from stereocalib.io import cityscapes

    return cityscapes.read(camera_json)


def kitti_truth(folder: Path):
    from stereocalib.io import kitti

    return kitti.read(folder / "calib.txt", cameras=(0, 1))  # the grayscale pair, image_0 / image_1


#: The real drives of ../shared/data/real: folder, frames used, grayscale pair.
REAL_DRIVES = (("kitti_odometry_00", 11), ("kitti_odometry_06", 51), ("karlsruhe_2010_03_09_drive_0023", 64))
#: Karlsruhe's rectified-and-cropped projection (its SOURCE.txt: P1_roi / P2_roi of calib.txt).
KARLSRUHE = {"fx": 645.2401, "fy": 645.2401, "u0": 635.9587, "v0": 194.1291, "baseline": 368.2632 / 645.2401}


def real_truth(folder: Path):
    """The published rectified calibration of a real drive's grayscale pair (image_0 / image_1)."""
    from stereocalib.core.camera import StereoRig

    if folder.name.startswith("karlsruhe"):
        return StereoRig(**KARLSRUHE)
    return kitti_truth(folder)


def real_jobs() -> list[tuple[str, list[tuple[str, str, str]], object]]:
    """(name, [(frame, left path, right path)], truth) of the real drives present."""
    jobs = []
    for name, size in REAL_DRIVES:
        folder = REAL / name
        if folder.is_dir():
            names = sorted(f.name for f in (folder / "image_0").iterdir())[:size]
            pairs = [(n, str(folder / "image_0" / n), str(folder / "image_1" / n)) for n in names]
            jobs.append((name, pairs, real_truth(folder)))
    return jobs


def run_sequence(calibrator, pairs, known: dict) -> tuple[dict, float]:
    t0 = time.perf_counter()
    result, _ = calibrator.predict_sequence(pairs, progress=False, refine=True, known=known)
    return result.to_json(), time.perf_counter() - t0


def row(name: str, kind: str, truth, out: dict, seconds: float) -> dict:
    intr, sigma = out["intrinsic"], out["uncertainty"]
    report = out["diagnostics"].get("self_calibration", {})
    r = {"name": name, "kind": kind, "seconds": seconds, "frames": report.get("frames")}
    for n in ("fx", "u0", "v0"):
        est, true = intr[n], getattr(truth, n)
        r[n] = {"truth": true, "estimate": est, "sigma": sigma.get(n), "error": est - true,
                "statistical_sigma": report.get("statistical_sigma", {}).get(n),
                "uncalibrated_sigma": report.get("uncalibrated_sigma", {}).get(n)}  # fmt: skip
    r["disparity_offset_px"] = report.get("disparity_offset_px")
    r["fx"]["relative_error"] = r["fx"]["error"] / r["fx"]["truth"]
    if math.isfinite(truth.tz):
        est = out["extrinsic"]["z"]
        r["tz"] = {"truth": truth.tz, "estimate": est, "sigma": sigma.get("tz"), "error": est - truth.tz}
    r["constrained"] = report.get("constrained", {})
    r["rotation_deg"] = report.get("rotation_deg", {})
    r["warnings"] = out["warnings"]
    return r


def summarise(rows: list[dict]) -> dict:
    def median(values):
        values = [v for v in values if v is not None and math.isfinite(v)]
        return statistics.median(values) if values else None

    def covered(rows, n, k=2.0):
        ok = [abs(r[n]["error"]) <= k * r[n]["sigma"] for r in rows if r[n].get("sigma") is not None]
        return sum(ok) / len(ok) if ok else None

    def z_scores(rows, n, key="sigma"):
        """Error / sigma of the drives whose n the motion gave (the others report the network's prior)."""
        return [r[n]["error"] / r[n][key] for r in rows if r["constrained"].get(n) and r[n].get(key)]

    def z_summary(rows, key):
        out = {}
        for n in ("fx", "u0", "v0"):
            z = z_scores(rows, n, key)
            out[n] = {"drives": len(z), "within_1": sum(abs(x) <= 1 for x in z) / len(z) if z else None,
                      "within_2": sum(abs(x) <= 2 for x in z) / len(z) if z else None,
                      "within_3": sum(abs(x) <= 3 for x in z) / len(z) if z else None,
                      "max_abs": max(map(abs, z)) if z else None}  # fmt: skip
        return out

    synth = [r for r in rows if r["kind"] == "synthetic"]
    used = [r for r in synth if r["constrained"].get("fx")]
    return {
        "z_scores": {
            "reported sigma": z_summary(synth, "sigma"),
            "statistical sigma": z_summary(synth, "statistical_sigma"),
        },
        "synthetic": {
            "drives": len(synth),
            "fx_self_calibrated": len(used),
            "fx_median_abs_rel_error_pct": median([100 * abs(r["fx"]["relative_error"]) for r in synth]),
            "fx_median_abs_rel_error_pct_self_calibrated": median([100 * abs(r["fx"]["relative_error"]) for r in used]),
            "u0_median_abs_error_px": median([abs(r["u0"]["error"]) for r in synth]),
            "v0_median_abs_error_px": median([abs(r["v0"]["error"]) for r in synth]),
            "tz_median_abs_error_m": median([abs(r["tz"]["error"]) for r in synth if "tz" in r]),
            "coverage_2sigma": {n: covered(synth, n) for n in ("fx", "u0", "v0")},
            "median_seconds": median([r["seconds"] for r in synth]),
        },
        "real": [
            {
                k: r.get(k)
                for k in (
                    "name",
                    "frames",
                    "fx",
                    "u0",
                    "v0",
                    "rotation_deg",
                    "constrained",
                    "warnings",
                    "disparity_offset_px",
                )
            }  # fmt: skip
            | {"seconds": r["seconds"]}
            for r in rows
            if r["kind"] == "real"
        ],
    }


def fit_calibration(rows: list[dict]) -> dict:
    """Maximum-likelihood (scale, floor) per intrinsic of sigma^2 = (scale x uncalibrated)^2 + floor^2 [px] over the
    drives whose parameter the motion gave, and the z-scores the fit leaves (in-sample) - the constants
    ``SIGMA_SCALE`` and ``SIGMA_FLOOR_PX`` of stereocalib.refine.selfcal."""
    import numpy as np
    from scipy.optimize import minimize

    out = {}
    for n in ("fx", "u0", "v0"):
        pairs = [(r[n]["error"], r[n]["uncalibrated_sigma"]) for r in rows
                 if r["constrained"].get(n) and r[n].get("uncalibrated_sigma")]  # fmt: skip
        if len(pairs) < 5:
            continue
        e, s = np.array(pairs).T

        def nll(p, e=e, s=s):
            v = (np.exp(p[0]) * s) ** 2 + np.exp(p[1]) ** 2
            return 0.5 * np.sum(e**2 / v + np.log(v))

        scale, floor = np.exp(minimize(nll, [0.0, -1.0], method="Nelder-Mead").x)
        z = np.abs(e) / np.sqrt((scale * s) ** 2 + floor**2)
        out[n] = {"drives": len(e), "scale": float(scale), "floor_px": float(floor),
                  "within_1": float(np.mean(z <= 1)), "within_2": float(np.mean(z <= 2)),
                  "within_3": float(np.mean(z <= 3)), "max_abs_z": float(z.max())}  # fmt: skip
    return out


def markdown(summary: dict, machine: str) -> str:
    s = summary["synthetic"]

    def fmt(v, spec=".3g"):
        return "-" if v is None else format(v, spec)

    lines = [
        "# Sequence self-calibration benchmark",
        "",
        f"Command: `python bench/selfcal.py`; machine: {machine}. Shipped model as the prior, baseline known, "
        "ground plane on. One render seed (7); one run each.",
        "",
        f"## Synthetic turning drives ({s['drives']} drives of unseen rigs, 24 frames each, 640x320)",
        "",
        "| measure | value |",
        "|---|---|",
        f"| drives whose fx the motion constrained | {s['fx_self_calibrated']} / {s['drives']} |",
        f"| fx median abs error, all drives | {fmt(s['fx_median_abs_rel_error_pct'])} % |",
        f"| fx median abs error, self-calibrated drives | {fmt(s['fx_median_abs_rel_error_pct_self_calibrated'])} % |",
        f"| u0 / v0 median abs error | {fmt(s['u0_median_abs_error_px'])} / {fmt(s['v0_median_abs_error_px'])} px |",
        f"| height median abs error (baseline known) | {fmt(s['tz_median_abs_error_m'])} m |",
        "| fraction within 2 sigma (fx / u0 / v0) | "
        + " / ".join(fmt(s["coverage_2sigma"][n], ".2f") for n in ("fx", "u0", "v0"))
        + " |",
        f"| median seconds a drive (network, features, adjustment, ground) | {fmt(s['median_seconds'])} |",
        "",
        "## z-scores on the synthetic drives (error / sigma, drives whose parameter the motion gave)",
        "",
        "| sigma | parameter | drives | within 1 sigma | within 2 | within 3 | max abs z |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, table in summary["z_scores"].items():
        for n, z in table.items():
            lines.append(f"| {key} | {n} | {z['drives']} | {fmt(z['within_1'], '.2f')} | {fmt(z['within_2'], '.2f')} "
                         f"| {fmt(z['within_3'], '.2f')} | {fmt(z['max_abs'], '.2f')} |")  # fmt: skip
    lines += [
        "",
        "## Real drives (KITTI 00 and 06 nearly straight; Karlsruhe 0023 turns 90 deg)",
        "",
        "| sequence | frames | fx truth | fx estimate +- sigma | fx z | u0 err +- sigma | v0 err +- sigma | "
        "disparity offset | largest rotation | fx from | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["real"]:
        fx = r["fx"]
        src = "drive" if r["constrained"].get("fx") else "network (warned)"
        offset = r.get("disparity_offset_px") or {}
        off = f"{offset['value']:+.2f} +- {offset['sigma']:.2f} px" if offset.get("sigma") else "-"
        z = fx["error"] / fx["sigma"] if fx.get("sigma") else None
        lines.append(
            f"| {r['name']} | {r['frames']} | {fx['truth']:.1f} | {fx['estimate']:.1f} +- {fmt(fx['sigma'], '.1f')} "
            f"| {fmt(z, '+.2f')} | {r['u0']['error']:+.1f} +- {fmt(r['u0']['sigma'], '.1f')} "
            f"| {r['v0']['error']:+.1f} +- {fmt(r['v0']['sigma'], '.1f')} | {off} "
            f"| {r['rotation_deg'].get('max', 0):.2f} deg | {src} | {r['seconds']:.0f} |"
        )
    lines += ["", "Warnings on the real sequences:", ""]
    lines += [f"- {r['name']}: " + ("; ".join(r["warnings"]) or "none") for r in summary["real"]]
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--drives", type=int, default=20)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "selfcal")
    p.add_argument("--work", type=Path, default=ROOT / "bench" / "work")
    p.add_argument("--machine", default=f"{os.cpu_count()}-core CPU (this project's dev machine)")
    p.add_argument("--seed", type=int, default=SEED, help="render seed of the synthetic drives")
    p.add_argument("--fit-sigma", action="store_true", help="rendered drives only; fit the sigmas' calibration")
    args = p.parse_args()

    data = args.work / "data" / ("drives" if args.seed == SEED else f"drives-s{args.seed}")
    exe = Path(sys.executable).with_name("stereocalib")
    subprocess.run(
        [exe, "generate", "--preset", "drive", "--pairs", str(FRAMES * args.drives), "--seed", str(args.seed)]
        + ["--out", str(data), "--workers", "1", "--quiet"],
        check=True,
    )
    from stereocalib.inference.calibrator import META, SHIPPED_DIR, Calibrator

    calibrator = Calibrator.load()
    # The prior's identity (its weights and its sigmas): results of another prior are not resumed but redone.
    from stereocalib.refine import selfcal as solver

    # The prior's and the solver's identity (weights, sigmas, self-calibration code): other results are redone.
    model = hashlib.sha256((SHIPPED_DIR / META).read_bytes() + Path(solver.__file__).read_bytes()).hexdigest()
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "sequences.jsonl"
    logged = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    if any(r.get("model") != model for r in logged):
        print(f"{log}: results of another model; starting over", flush=True)
        log.unlink()
        logged = []
    done = {r["name"] for r in logged}

    jobs = []
    for e in range(args.drives):
        ids = [f"{i:06d}" for i in range(e * FRAMES, (e + 1) * FRAMES)]
        jobs.append((f"drive-{e:02d}", "synthetic", ids))
    real = {} if args.fit_sigma else {name: (pairs, truth) for name, pairs, truth in real_jobs()}
    jobs += [(name, "real", None) for name in real]
    for name, kind, what in jobs:
        if name in done:
            continue
        if kind == "synthetic":
            pairs = [(i, str(data / "left" / f"{i}.png"), str(data / "right" / f"{i}.png")) for i in what]
            truth = truth_of_pair(data / "camera" / f"{what[0]}.json")
        else:
            pairs, truth = real[name]
        out, seconds = run_sequence(calibrator, pairs, {"baseline": truth.baseline})
        r = row(name, kind, truth, out, seconds) | {"model": model}
        with log.open("a") as f:
            f.write(json.dumps(r) + "\n")
        print(f"{name}: fx {r['fx']['estimate']:.1f} (truth {r['fx']['truth']:.1f}), {seconds:.0f} s", flush=True)

    rows = [json.loads(line) for line in log.read_text().splitlines()]
    if args.fit_sigma:
        fit = fit_calibration(rows)
        atomic_write_text(args.out / "calibration.json", json.dumps(fit, indent=2, allow_nan=False) + "\n")
        lines = [f"# Sigma calibration of the self-calibration (render seed {args.seed}, {len(rows)} drives)", "",
                 f"Command: `python bench/selfcal.py --seed {args.seed} --fit-sigma --out "
                 f"{os.path.relpath(args.out, ROOT)}`; machine: {args.machine}.",
                 "sigma^2 = (scale x uncalibrated sigma)^2 + floor^2, maximum likelihood; z-scores in-sample.", "",
                 "| parameter | drives | scale | floor [px] | within 1 sigma | within 2 | within 3 | max abs z |",
                 "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for n, f in fit.items():
            lines.append(f"| {n} | {f['drives']} | {f['scale']:.2f} | {f['floor_px']:.2f} | {f['within_1']:.2f} "
                         f"| {f['within_2']:.2f} | {f['within_3']:.2f} | {f['max_abs_z']:.2f} |")  # fmt: skip
        atomic_write_text(args.out / "calibration.md", "\n".join(lines) + "\n")
        print("\n".join(lines))
        return 0
    summary = summarise(rows)
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    atomic_write_text(args.out / "summary.md", markdown(summary, args.machine))
    print(markdown(summary, args.machine))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
