"""The real-data benchmark: the shipped model on every real set beside the checkout, with and without what a
user may know, and the coverage of its 1-sigmas.

Sets (``../shared/data/real``, never trained on): KITTI odometry 00 (the 5 colour pairs, P2/P3), KITTI odometry 06
(every 5th of its 51 grey pairs, P0/P1), Middlebury 2021 artroom2, and the Middlebury 2014 Motorcycle pair bundled
with scikit-image. Truths: the published intrinsics and baseline; KITTI's camera height "about 1.65 m" and pitch
"about 0" (the set-up's description, not a per-frame survey: approximate, marked so); the indoor Middlebury scenes
have no road, so no height or pitch.

Rows: ``network``; ``+ refine`` (the ground plane); ``+ known intrinsics`` (fx, fy, u0, v0 given, refined);
``+ known intrinsics and baseline``; ``+ known intrinsics and height`` (KITTI only). Columns: |error| of fx (%), u0,
v0 (px), baseline (%), height (cm), pitch (deg) — medians over a set's pairs. Coverage: the fraction of (pair,
parameter) truths within 1 and 2 of the claimed sigmas, per parameter, for the ``network`` and ``+ refine`` rows.

Domain term (``--store-domain``): the real-image part of the uncertainty. From the ``network`` row, per parameter
with a truth (fx, fy, u0, v0, baseline, tz, pitch): the scale-free errors' mean square in each set, averaged over
the sets (so the 11 KITTI-06 frames count as one set, like the single Middlebury pairs), less the mean square of the
synthetic validation sigma (a principal point outside its image, artroom2's u0 = -133 px, is left out of the
fit); its root is stored in ``src/stereocalib/weights/model.json`` (``uncertainty``, ``domain_sigma_scale_free``).
The coverage that term gives on a set it was not fitted on (leave one set out) is
reported beside the in-sample one. These sets decide an uncertainty scale, never a network weight. Coverage is
counted in the quantities the sigma is defined in (log fx, u0 / W, metres, radians; see :func:`z_scores`).

Usage: python bench/real_data.py [--real ../shared/data/real] [--out bench/results/real] [--store-domain]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from stereocalib.atomic import atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.inference.calibrator import Calibrator

ROOT = Path(__file__).resolve().parents[1]
KITTI_HEIGHT, KITTI_PITCH = 1.65, 0.0
INTRINSICS = ("fx", "fy", "u0", "v0")
COLUMNS = ("fx", "u0", "v0", "baseline", "tz", "pitch")
ROWS = {
    "network": ((), False),
    "+ refine": ((), True),
    "+ known intrinsics": (INTRINSICS, True),
    "+ known intrinsics and baseline": (INTRINSICS + ("baseline",), True),
    "+ known intrinsics and height": (INTRINSICS + ("tz",), True),
}


def real_sets(real: Path) -> list[dict]:
    """Each set: name, pairs [(name, left, right)], truth StereoRig (NaN where unknown), approximate fields."""
    from stereocalib.datasets.middlebury import middlebury_motorcycle, read_calib
    from stereocalib.datasets.sample import as_uint8
    from stereocalib.io import kitti

    sets = []
    k00 = real / "kitti_odometry_00"
    if k00.is_dir():
        rig = kitti.read(k00 / "calib.txt", cameras=(2, 3)).replace(tz=KITTI_HEIGHT, pitch=KITTI_PITCH)
        frames = sorted(p.stem for p in (k00 / "image_2").glob("*.png"))
        pairs = [(f, k00 / "image_2" / f"{f}.png", k00 / "image_3" / f"{f}.png") for f in frames]
        sets.append({"name": "kitti-odometry-00 (colour)", "pairs": pairs, "truth": rig, "approx": ("tz", "pitch")})
    k06 = real / "kitti_odometry_06"
    if k06.is_dir():
        rig = kitti.read(k06 / "calib.txt", cameras=(0, 1)).replace(tz=KITTI_HEIGHT, pitch=KITTI_PITCH)
        frames = sorted(p.stem for p in (k06 / "image_0").glob("*.png"))[::5]
        pairs = [(f, k06 / "image_0" / f"{f}.png", k06 / "image_1" / f"{f}.png") for f in frames]
        sets.append({"name": "kitti-odometry-06 (grey)", "pairs": pairs, "truth": rig, "approx": ("tz", "pitch")})
    art = real / "middlebury2021_artroom2"
    if art.is_dir():
        rig = read_calib(art / "calib.txt").rig
        sets.append({"name": "middlebury-2021 artroom2", "pairs": [("artroom2", art / "im0.png", art / "im1.png")],
                     "truth": rig, "approx": ()})  # fmt: skip
    sample = middlebury_motorcycle()
    sets.append({"name": "middlebury-2014 motorcycle", "truth": sample["rig"], "approx": (),
                 "pairs": [("motorcycle", as_uint8(sample["left"]), as_uint8(sample["right"]))]})  # fmt: skip
    return sets


def errors(result, truth: StereoRig) -> dict[str, float]:
    """|error| per column: fx and baseline in %, u0, v0 in px, tz in cm, pitch in degrees (NaN: no truth)."""
    rig = result.rig
    return {
        "fx": 100 * abs(rig.fx / truth.fx - 1),
        "u0": abs(rig.u0 - truth.u0),
        "v0": abs(rig.v0 - truth.v0),
        "baseline": 100 * abs(rig.baseline / truth.baseline - 1),
        "tz": 100 * abs(rig.tz - truth.tz),
        "pitch": math.degrees(abs(rig.pitch - truth.pitch)),
    }


def z_scores(result, truth: StereoRig, cal) -> dict[str, float]:
    """|error| / sigma per column, in the network's scale-free quantities where its sigma is defined (log fx, u0 /
    W, ...; metres and radians are their own): a log-normal fx sigma of 1.1 means a factor e^1.1 either way, which
    one symmetric pixel sigma cannot say. NaN where no truth, no sigma, or the value was known."""
    errors_ = scale_free_errors(result, truth)
    _, _, w, h = result.diagnostics["crop"]
    parts = result.diagnostics["uncertainty_parts"]
    out = {}
    for name in COLUMNS:
        if result.sigma.get(name, math.nan) == 0.0 or not math.isfinite(errors_[name]):
            out[name] = math.nan
            continue
        if name in ("fx", "fy", "u0", "v0"):
            mirror = parts["mirror"][name] / {"fx": result.rig.fx, "fy": result.rig.fy, "u0": w, "v0": h}[name]
            sigma = math.sqrt(cal.stats.sigma[name] ** 2 + cal.stats.domain.get(name, 0.0) ** 2 + mirror**2)
        else:  # metres and radians: the result's own sigma (refined ones included)
            sigma = result.sigma[name]
        out[name] = abs(errors_[name]) / sigma if sigma > 0 else math.nan
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--real", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "real")
    parser.add_argument("--store-domain", action="store_true", help="fit the domain term and store it in the model")
    args = parser.parse_args(argv)
    cal = Calibrator.load()
    results: dict = {"command": "python bench/real_data.py", "model": "shipped", "sets": {}, "coverage": {}}
    z_rows: dict[str, list[dict]] = {"network": [], "+ refine": []}
    network_errors: list[tuple[str, dict, tuple]] = []  # (set, scale-free errors, (result, truth)): network row
    t0 = time.time()
    for s in real_sets(args.real):
        truth = s["truth"]
        table = {}
        for row, (given, refine) in ROWS.items():
            given = tuple(k for k in given if math.isfinite(getattr(truth, k)))
            if row.endswith("height") and "tz" not in given:
                continue
            known = {k: getattr(truth, k) for k in given}
            per_pair = []
            for _name, left, right in s["pairs"]:
                result = cal.predict(left, right, refine=refine, known=known)
                per_pair.append(errors(result, truth))
                if row in z_rows:
                    z_rows[row].append(z_scores(result, truth, cal))
                if row == "network":
                    network_errors.append((s["name"], scale_free_errors(result, truth), (result, truth)))
            table[row] = {c: float(np.nanmedian([e[c] for e in per_pair])) if any(
                math.isfinite(e[c]) for e in per_pair) else None for c in COLUMNS}  # fmt: skip
            for c in given:
                table[row][c] = "given"
        results["sets"][s["name"]] = {"pairs": len(s["pairs"]), "approximate_truth": list(s["approx"]), "rows": table}
        print(f"{s['name']}: {len(s['pairs'])} pairs done ({time.time() - t0:.0f} s)", flush=True)
    for row, zs in z_rows.items():
        results["coverage"][row] = {
            c: {"n": int(sum(math.isfinite(z[c]) for z in zs)), "within_1_sigma": _fraction([z[c] for z in zs], 1.0),
                "within_2_sigma": _fraction([z[c] for z in zs], 2.0)}
            for c in COLUMNS
        }  # fmt: skip
    domain, loso = fit_domain(network_errors, cal), {}
    for held_out in dict.fromkeys(name for name, _, _ in network_errors):
        others = fit_domain([e for e in network_errors if e[0] != held_out], cal)
        loso[held_out] = [domain_z(*pair, others, cal) for name, _, pair in network_errors if name == held_out]
    results["domain"] = {
        "sigma_scale_free": domain,
        "coverage_leave_one_set_out": {
            c: {"within_1_sigma": _fraction([z[c] for zs in loso.values() for z in zs], 1.0),
                "within_2_sigma": _fraction([z[c] for zs in loso.values() for z in zs], 2.0)}
            for c in DOMAIN_PARAMS
        },
    }  # fmt: skip
    if args.store_domain:
        store_domain(domain, [s for s in results["sets"]])
    results["seconds"] = round(time.time() - t0, 1)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "results.json", json.dumps(results, indent=2, allow_nan=False) + "\n")
    atomic_write_text(args.out / "results.md", markdown(results))
    print(markdown(results))
    return results


#: Parameters whose real-image error the sets measure (a truth on every set, or on KITTI for tz and pitch).
DOMAIN_PARAMS = ("fx", "fy", "u0", "v0", "baseline", "tz", "pitch")


def scale_free_errors(result, truth: StereoRig) -> dict[str, float]:
    """The network's signed errors in its scale-free quantities, at the window it saw (NaN: no truth)."""
    from stereocalib.core.scale_free import to_scale_free

    x0, y0, w, h = result.diagnostics["crop"]
    size = np.array([w, h], dtype=np.float64)
    shift = {"u0": x0, "v0": y0}
    out = {}
    for name in DOMAIN_PARAMS:
        pred, true = getattr(result.rig, name) - shift.get(name, 0), getattr(truth, name) - shift.get(name, 0)
        out[name] = float(to_scale_free(name, pred, size) - to_scale_free(name, true, size))
    return out


def cropped_principal_point(result, truth: StereoRig) -> set[str]:
    """``u0`` / ``v0`` where the true principal point lies outside the image (a crop of a larger frame, such as
    Middlebury 2021's): no image shows that, so it is no measure of the network's real-image error."""
    w, h = result.image_size
    return {name for name, size in (("u0", w), ("v0", h)) if not 0 <= getattr(truth, name) <= size}


def fit_domain(rows: list[tuple[str, dict, tuple]], cal) -> dict[str, float]:
    """The domain sigma per parameter (scale-free): set-averaged mean square error less the validation variance.
    A principal point outside its image (:func:`cropped_principal_point`) is left out of the fit, not the coverage."""
    out = {}
    for name in DOMAIN_PARAMS:
        per_set = {}
        for set_name, errors_, (result, truth) in rows:
            if math.isfinite(errors_[name]) and name not in cropped_principal_point(result, truth):
                per_set.setdefault(set_name, []).append(errors_[name] ** 2)
        if not per_set:
            continue
        mse = float(np.mean([np.mean(v) for v in per_set.values()]))
        out[name] = math.sqrt(max(mse - cal.stats.sigma.get(name, 0.0) ** 2, 0.0))
    return out


def domain_z(result, truth: StereoRig, domain: dict[str, float], cal) -> dict[str, float]:
    """Like :func:`z_scores` for the network row, with ``domain`` in place of the model's own domain term."""
    errors_ = scale_free_errors(result, truth)
    _, _, w, h = result.diagnostics["crop"]
    mirror = result.diagnostics["uncertainty_parts"]["mirror"]
    scale = {"fx": result.rig.fx, "fy": result.rig.fy, "u0": w, "v0": h}
    out = {}
    for name in DOMAIN_PARAMS:
        m = mirror[name] / scale.get(name, 1.0)
        sigma = math.sqrt(cal.stats.sigma.get(name, 0.0) ** 2 + domain.get(name, 0.0) ** 2 + m**2)
        out[name] = abs(errors_[name]) / sigma if math.isfinite(errors_[name]) and sigma > 0 else math.nan
    return out


def store_domain(domain: dict[str, float], sets: list[str]) -> None:
    """Write the domain term into the shipped model's model.json (atomically)."""
    from stereocalib.inference.calibrator import META, SHIPPED_DIR

    path = SHIPPED_DIR / META
    meta = json.loads(path.read_text(encoding="utf-8"))
    meta["uncertainty"]["domain_sigma_scale_free"] = domain
    meta["uncertainty"]["domain_source"] = (
        f"real pairs with published calibration ({'; '.join(sets)}; bench/real_data.py)"
    )
    atomic_write_text(path, json.dumps(meta, indent=2) + "\n")
    print(f"stored the domain term in {path}", flush=True)


def _fraction(values: list[float], k: float) -> float | None:
    good = [v for v in values if math.isfinite(v)]
    return float(np.mean([v <= k for v in good])) if good else None


def markdown(results: dict) -> str:
    """The errors table (one block per set) and the coverage table."""
    head = "| set | row | fx [%] | u0 [px] | v0 [px] | baseline [%] | height [cm] | pitch [deg] |\n" + "|---" * 8 + "|"

    def cell(v) -> str:
        return "-" if v is None else v if isinstance(v, str) else f"{v:.3g}"

    lines = [head]
    for name, s in results["sets"].items():
        for row, values in s["rows"].items():
            approx = {c: "~" for c in s["approximate_truth"]}
            lines.append(f"| {name} ({s['pairs']}) | {row} | " + " | ".join(
                approx.get(c, "") + cell(values[c]) for c in COLUMNS) + " |")  # fmt: skip
    lines += ["", "Coverage of the 1-sigmas (fraction of truths within 1 / 2 sigma; n = pairs with a truth):", "",
              "| row | " + " | ".join(COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]  # fmt: skip
    for row, cov in results["coverage"].items():
        lines.append(f"| {row} | " + " | ".join(
            f"{cell(cov[c]['within_1_sigma'])} / {cell(cov[c]['within_2_sigma'])} (n {cov[c]['n']})" for c in COLUMNS)
            + " |")  # fmt: skip
    domain = results.get("domain", {})
    if domain:
        loso = domain["coverage_leave_one_set_out"]
        lines += ["", "Domain term fitted on these sets (scale-free sigma) and the `network` row's coverage with it "
                  "on a set it was not fitted on (leave one set out):", "",
                  "| | " + " | ".join(DOMAIN_PARAMS) + " |", "|---|" + "---|" * len(DOMAIN_PARAMS),
                  "| domain sigma | " + " | ".join(cell(domain["sigma_scale_free"].get(c)) for c in DOMAIN_PARAMS)
                  + " |",
                  "| within 1 / 2 sigma | " + " | ".join(
                      f"{cell(loso[c]['within_1_sigma'])} / {cell(loso[c]['within_2_sigma'])}" for c in DOMAIN_PARAMS)
                  + " |"]  # fmt: skip
    lines += ["", "~: against an approximate truth (KITTI's set-up height 1.65 m and pitch 0)."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
