"""`stereocalib predict`: calibrate a rectified stereo rig from one pair or a sequence of pairs.

Examples::

    stereocalib predict left.png right.png                       # Cityscapes camera JSON on stdout
    stereocalib predict left.png right.png --format kitti --out calib.txt
    stereocalib predict --left-dir seq/image_2 --right-dir seq/image_3 --per-frame frames.csv

stdout gets a Cityscapes camera JSON (metres, radians, pixels of the images' own resolution) plus ``hfov_deg``,
``uncertainty`` (1-sigma per parameter, same units), ``image_size`` and ``model`` (and ``frames`` for a
sequence); with ``--format`` other than cityscapes and no ``--out``, that format's text instead. A readable
summary (angles in degrees) goes to stderr unless ``--json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from typing import Any

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import ANGLES, RIG_FIELDS, UNITS
from stereocalib.errors import StereocalibError
from stereocalib.io import FORMATS

UNCERTAINTY_HELP = (
    "uncertainty: the 1-sigma of each parameter in its own unit (px, m, rad), sqrt(v^2 + m^2) with v = 1.2533 x "
    "the model's mean absolute error on its validation split (synthetic streets; measured scale-free, so valid at "
    "any resolution; real images are usually harder) and m = half the disagreement between the pair and its "
    "mirrored-and-swapped pair. A sequence fuses frames by inverse variance; its sigma shrinks only by the part "
    "of the error that varies between frames (measured on validation drives)."
)


def register(sub) -> None:
    p = sub.add_parser(
        "predict",
        help="calibrate a stereo rig from a pair or a sequence of pairs",
        description=__doc__.split("\n\n")[0],
        epilog=UNCERTAINTY_HELP,
    )
    p.add_argument("left", nargs="?", help="left image of a rectified pair (any format Pillow reads)")
    p.add_argument("right", nargs="?", help="right image of the pair (same size as the left)")
    p.add_argument("--left-dir", help="sequence mode: folder (or glob) of left images, paired with --right-dir by name")
    p.add_argument("--right-dir", help="sequence mode: folder (or glob) of right images")
    p.add_argument("--model", help="trained checkpoint (.ckpt) or shipped-model folder (default: the shipped model)")
    p.add_argument(
        "--format", choices=FORMATS, default="cityscapes", help="calibration file format (default cityscapes)"
    )
    p.add_argument("--out", help="write the calibration to this file (atomically) in --format")
    p.add_argument("--json", action="store_true", help="machine-readable output only (no summary, no progress bar)")
    p.add_argument(
        "--no-mirror",
        action="store_true",
        help="skip the mirrored-pair pass (about 2x faster; the uncertainty then lacks its mirror part)",
    )
    p.add_argument(
        "--refine",
        action="store_true",
        help="refine pitch, roll and height with the pair's own geometry (SGBM disparity and a RANSAC "
        "ground-plane fit, fused with the network by their uncertainties; falls back to the network, "
        "with a warning, when no ground is visible)",
    )
    p.add_argument("--per-frame", metavar="FILE.csv", help="sequence mode: write each frame's estimate to a CSV")
    p.set_defaults(func=run)


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _json_safe(value: Any) -> Any:
    """Nested dicts/lists with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return _finite(value) if isinstance(value, float) else value


def result_rig(rig: StereoRig, model: str) -> StereoRig:
    """The rig with the output's extra keys: hfov_deg, uncertainty (NaN -> null), image_size, model[, frames]."""
    w, h = rig.extra["image_size"]
    extra: dict[str, Any] = {
        "hfov_deg": rig.extra["hfov_deg"],
        "uncertainty": {k: _finite(v) for k, v in rig.extra["uncertainty"].items() if k in RIG_FIELDS},
        "image_size": {"width": w, "height": h},
        "model": model,
    }
    if "frames" in rig.extra:
        extra["frames"] = rig.extra["frames"]
    if "refine" in rig.extra:
        extra["refine"] = _json_safe(rig.extra["refine"])
    return StereoRig(**rig.to_dict(), extra=extra)


def summary(rig: StereoRig, what: str, model: str, source: str) -> str:
    """Readable lines: each parameter with its 1-sigma, angles in degrees, then the HFoV."""
    w, h = rig.extra["image_size"]["width"], rig.extra["image_size"]["height"]
    lines = [
        f"stereocalib predict: {what}, {w}x{h} px, model {model}",
        f"  {'parameter':<10}{'value':>12}{'1-sigma':>12}",
    ]
    for name in RIG_FIELDS:
        value, sigma = getattr(rig, name), rig.extra["uncertainty"].get(name)
        unit = "deg" if name in ANGLES else UNITS[name]
        scale = math.degrees(1.0) if name in ANGLES else 1.0
        sigma_text = "-" if sigma is None else f"{sigma * scale:.4g}"
        lines.append(f"  {name:<10}{value * scale:>12.4f}{sigma_text:>12} {unit}")
    lines.append(f"  {'hfov':<10}{rig.extra['hfov_deg']:>12.4f}{'':>12} deg")
    lines.append(f"  1-sigma from: {source}; see `stereocalib predict --help`")
    refine = rig.extra.get("refine")
    if refine:
        if refine["used"]:
            lines.append(
                f"  refined by the ground plane: inlier ratio {refine['inlier_ratio']:.2f}, residual "
                f"{refine['residual_m'] * 100:.1f} cm"
            )
        lines += [f"  warning: {w}" for w in refine["warnings"]]
    return "\n".join(lines)


def per_frame_csv(frames) -> str:
    """One CSV row per frame: name, status, the parameters (px, m, rad), disparity, hfov_deg, sigma_*, error."""
    names = RIG_FIELDS + ("disparity",)
    columns = ["frame", "status", *names, "hfov_deg", *(f"sigma_{n}" for n in names), "error"]
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, lineterminator="\n")
    writer.writeheader()
    for f in frames:
        row: dict[str, Any] = {
            "frame": f.name,
            "status": "ok" if f.rig is not None else "skipped",
            "error": f.error or "",
        }
        if f.rig is not None:
            row.update({n: repr(float(getattr(f.rig, n, f.rig.extra.get(n, math.nan)))) for n in names})
            row["hfov_deg"] = repr(f.rig.extra["hfov_deg"])
            row.update({f"sigma_{n}": repr(float(f.rig.extra["uncertainty"].get(n, math.nan))) for n in names})
        writer.writerow(row)
    return text.getvalue()


def run(args) -> int:
    from stereocalib.atomic import atomic_write_text
    from stereocalib.core.images import read_pair
    from stereocalib.inference.sequence import match_pairs
    from stereocalib.io import dumps_calibration, write_calibration

    sequence = args.left_dir is not None or args.right_dir is not None
    if sequence and (args.left or args.right):
        raise StereocalibError("give either LEFT RIGHT or --left-dir/--right-dir, not both")
    if sequence and (args.left_dir is None or args.right_dir is None):
        raise StereocalibError("sequence mode needs both --left-dir and --right-dir")
    if not sequence and (args.left is None or args.right is None):
        raise StereocalibError("give LEFT RIGHT image files, or --left-dir and --right-dir for a sequence")
    if args.per_frame and not sequence:
        raise StereocalibError("--per-frame needs sequence mode (--left-dir and --right-dir)")

    # Input errors first: they need no model.
    if sequence:
        pairs = match_pairs(args.left_dir, args.right_dir)
        what = f"{len(pairs)} pairs from {args.left_dir} and {args.right_dir}"
    else:
        left, right = read_pair(args.left, args.right)
        what = f"{args.left} and {args.right}"

    from stereocalib.inference.calibrator import Calibrator

    calibrator = Calibrator.load(args.model, tta=not args.no_mirror)
    model = str(args.model) if args.model else "shipped"
    if sequence:
        from tqdm import tqdm

        def report(name: str, message: str) -> None:
            tqdm.write(f"stereocalib predict: skipped frame {name}: {message}", file=sys.stderr)

        rig, frames = calibrator.predict_sequence(
            [(n, str(a), str(b)) for n, a, b in pairs], progress=not args.json, on_error=report, refine=args.refine
        )
        skipped = sum(f.rig is None for f in frames)
        what += f" ({len(frames) - skipped} used, {skipped} skipped)"
        if args.per_frame:
            atomic_write_text(args.per_frame, per_frame_csv(frames))
    else:
        rig = calibrator.predict(left, right, refine=args.refine)

    out = result_rig(rig, model)
    w, h = out.extra["image_size"]["width"], out.extra["image_size"]["height"]
    if args.out:
        write_calibration(out, args.out, args.format, width=w, height=h)
    if args.format == "cityscapes" or args.out:
        print(json.dumps(out.to_cityscapes_json(), indent=2))
    else:
        print(dumps_calibration(out, args.format, width=w, height=h), end="")
    if not args.json:
        print(summary(out, what, model, calibrator.stats.source), file=sys.stderr)
        if args.out:
            print(f"wrote {args.out} ({args.format})", file=sys.stderr)
    return 0
