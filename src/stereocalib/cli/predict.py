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
from pathlib import Path
from typing import Any

from stereocalib.cli import add_backend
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
    add_backend(p)
    p.add_argument(
        "--format", choices=FORMATS, default="cityscapes", help="calibration file format (default cityscapes)"
    )
    p.add_argument(
        "--out",
        help="write the calibration to this file (atomically) in --format; ros and colmap: a folder (an existing "
        "one or a name without a suffix) gets left.yaml + right.yaml / cameras.txt + rig_config.json",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="the JSON calibration on stdout whatever --format (no summary, no progress bar)",
    )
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
    p.add_argument(
        "--known",
        metavar="NAME=VALUE,...",
        action="append",
        help="what you already know, e.g. fx=721.5,fy=721.5,u0=609.6,v0=172.9,baseline=0.5327 (px, m, degrees; "
        "doffs = the right camera's principal-point offset cx1 - cx0 in px, as in Middlebury calib.txt; "
        "height = tz; fx alone means fy = fx): returned exactly with sigma 0 and used by the geometry, which then "
        "runs by default; may be repeated (--known fx=721.5 --known baseline=0.54)",
    )
    p.add_argument(
        "--calib",
        metavar="FILE",
        help="take the known values from a calibration file (Cityscapes JSON, KITTI calib, OpenCV YAML, COLMAP "
        "cameras.txt or folder, ROS, Kalibr, Middlebury calib.txt with its doffs)",
    )
    p.add_argument(
        "--no-refine", action="store_true", help="with --known/--calib: the network and the known values only"
    )
    p.add_argument(
        "--no-self-calibration",
        action="store_true",
        help="sequence mode: keep the network's intrinsics instead of self-calibrating them from the drive's motion",
    )
    p.add_argument("--square-pixels", action="store_true", help="fx = fy: one focal length from both estimates")
    p.add_argument("--centred", action="store_true", help="the principal point at the image centre, (W-1)/2, (H-1)/2")
    p.add_argument("--strict", action="store_true", help="exit with code 3 if any warning was given")
    p.add_argument(
        "--viz",
        metavar="OUT.png",
        help="draw the calibration on the left image: horizon, ground-plane inliers, disparity inset, parameters",
    )
    p.add_argument(
        "--cloud", metavar="OUT.ply", help="write the pair's coloured point cloud (vehicle frame, binary PLY)"
    )
    p.add_argument("--per-frame", metavar="FILE.csv", help="sequence mode: write each frame's estimate to a CSV")
    p.add_argument(
        "--raw",
        action="store_true",
        help="the pairs are raw (never rectified): re-estimate the right camera's pose R, T over the frames with the "
        "lenses of --calib (an OpenCV stereo file K1 D1 K2 D2 R T, or a Kalibr camchain.yaml) held, e.g. a rig whose "
        "calibration drifted; --known baseline=M sets |T|; --out FILE writes the new rig (--format opencv, the "
        "default, or kalibr; then: stereocalib rectify)",
    )
    p.set_defaults(func=run)


def summary(result, what: str) -> str:
    """Readable lines: each parameter with its 1-sigma, angles in degrees, the HFoV, the refinement, warnings."""
    w, h = result.image_size
    lines = [
        f"stereocalib predict: {what}, {w}x{h} px, model {result.diagnostics.get('model')}",
        f"  {'parameter':<10}{'value':>12}{'1-sigma':>12}",
    ]
    for name in RIG_FIELDS:
        value, sigma = getattr(result.rig, name), result.sigma.get(name, math.nan)
        unit = "deg" if name in ANGLES else UNITS[name]
        scale = math.degrees(1.0) if name in ANGLES else 1.0
        sigma_text = f"{sigma * scale:.4g}" if math.isfinite(sigma) else "-"
        lo, hi = (x * scale for x in result.interval(name))
        band = f"  [{lo:.4g}, {hi:.4g}]" if math.isfinite(sigma) and name in ("fx", "fy") else ""
        lines.append(f"  {name:<10}{value * scale:>12.4f}{sigma_text:>12} {unit}{band}")
    lines.append(f"  {'hfov':<10}{result.hfov_deg:>12.4f}{'':>12} deg")
    lines.append(f"  1-sigma from: {result.diagnostics.get('uncertainty_source')}; see `stereocalib predict --help`")
    drive = result.diagnostics.get("self_calibration")
    if drive and any(drive["constrained"].values()):
        names = ", ".join(n for n, used in drive["constrained"].items() if used)
        lines.append(
            f"  self-calibrated from the drive: {names} ({drive['pairs']} frame pairs, largest rotation "
            f"{drive['rotation_deg']['max']:.1f} deg, residual {drive['noise_px']:.2f} px)"
        )
    fit = result.diagnostics.get("refine")
    if fit and "frames" in fit and fit["reliable"]:
        lines.append(f"  refined by the ground planes of {fit['reliable']} of {fit['frames']} frames")
    elif fit and fit.get("used"):
        lines.append(
            f"  refined by the ground plane: inlier ratio {fit['inlier_ratio']:.2f}, residual "
            f"{fit['residual_m'] * 100:.1f} cm"
        )
    lines += [f"  warning: {w}" for w in result.warnings]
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
            "status": "ok" if f.calibration is not None else "skipped",
            "error": f.error or "",
        }
        if f.calibration is not None:
            c = f.calibration
            values = {**c.rig.to_dict(), "disparity": c.disparity}
            row.update({n: repr(float(values[n])) for n in names})
            row["hfov_deg"] = repr(c.hfov_deg)
            row.update({f"sigma_{n}": repr(float(c.sigma.get(n, math.nan))) for n in names})
        writer.writerow(row)
    return text.getvalue()


def write_pictures(left, right, result, viz: str | None, cloud: str | None) -> None:
    """--viz: the overlay PNG; --cloud: the binary PLY point cloud (both written atomically)."""
    import io as bytes_io

    from PIL import Image

    from stereocalib import viz as pictures
    from stereocalib.atomic import atomic_write_bytes

    if viz:
        buffer = bytes_io.BytesIO()
        Image.fromarray(pictures.overlay(left, right, result)).save(buffer, format="PNG")
        atomic_write_bytes(viz, buffer.getvalue())
        print(f"wrote {viz} (overlay)", file=sys.stderr)
    if cloud:
        points, colours = pictures.point_cloud(left, right, result.rig)
        pictures.write_ply(cloud, points, colours)
        print(f"wrote {cloud} ({len(points)} points, vehicle frame)", file=sys.stderr)


def run_raw(args) -> int:
    """``predict --raw``: a raw rig's pose from its frames, its lenses known (:mod:`stereocalib.inference.raw`)."""
    from stereocalib.atomic import check_writable
    from stereocalib.inference.known import parse_known
    from stereocalib.inference.raw import raw_json, raw_pose
    from stereocalib.inference.sequence import match_pairs
    from stereocalib.io import RAW_FORMATS, read_raw_rig, write_raw_rig

    if not args.calib:
        raise StereocalibError(
            "--raw needs --calib with both cameras' K and D (an OpenCV stereo file or a Kalibr camchain): "
            "calibrating the lenses of a raw rig from its images is not built yet; the pose R, T is re-estimated"
        )
    out_format = "opencv" if args.format == "cityscapes" else args.format  # the default: OpenCV's stereo file
    if out_format not in RAW_FORMATS:
        raise StereocalibError(f"--raw writes {' or '.join(RAW_FORMATS)} (--format), not {args.format}")
    known = {}
    for text in args.known or ():
        known.update(parse_known(text))
    if set(known) - {"baseline"}:
        raise StereocalibError(f"--raw takes --known baseline=M only, got {', '.join(sorted(known))}")
    if args.out:
        check_writable(Path(args.out))
    if args.left_dir or args.right_dir:
        if not (args.left_dir and args.right_dir) or args.left or args.right:
            raise StereocalibError("give LEFT RIGHT or both --left-dir and --right-dir")
        pairs = [(left, right) for _, left, right in match_pairs(args.left_dir, args.right_dir)]
    elif args.left and args.right:
        pairs = [(args.left, args.right)]
    else:
        raise StereocalibError("give LEFT RIGHT raw image files, or --left-dir and --right-dir")
    calib = read_raw_rig(args.calib)
    rig, result = raw_pose(pairs, calib, known.get("baseline"), progress=not args.json)
    out = raw_json(rig, result, calib)
    for warning in out["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    if args.out:
        write_raw_rig(rig, args.out, out_format)
    text = json.dumps(out, indent=2, allow_nan=False)
    if args.json or not args.out:
        print(text)
    else:
        change = ", ".join(f"{v:+.4f}" for v in out["rotation_change_deg"])
        print(f"raw rig: rotation {out['rotation_deg']:.4f} deg, change from {args.calib} ({change}) deg; "
              f"written to {args.out}")  # fmt: skip
    return 0


def run(args) -> int:
    if args.raw:
        return run_raw(args)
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
    if (args.viz or args.cloud) and sequence:
        raise StereocalibError("--viz and --cloud draw one pair: give LEFT RIGHT, not a sequence")
    from stereocalib.atomic import check_writable

    for option, path in (("--out", args.out), ("--per-frame", args.per_frame), ("--viz", args.viz),
                         ("--cloud", args.cloud)):  # fmt: skip
        if path is None or (option == "--out" and args.format == "ros"):  # ros: a folder of left/right.yaml
            continue
        if option == "--out" and args.format == "colmap":  # a folder gets cameras.txt and rig_config.json
            from stereocalib.io.colmap import targets

            for target in filter(None, targets(path)):
                check_writable(target)
            continue
        check_writable(Path(path))  # before any work: a bad output path is a one-line error, not a late one

    from stereocalib.inference.known import known_from_file, merge_known, parse_known, split_doffs

    sources = []
    if args.calib:
        sources.append((f"--calib {args.calib}", known_from_file(args.calib)))
    for text in args.known or ():
        sources.append((f"--known {text}", parse_known(text)))
    known, doffs = split_doffs(merge_known(*sources))  # doffs: the right principal point's offset, px
    refine = (args.refine or bool(known)) and not args.no_refine

    # Input errors first: they need no model.
    if sequence:
        pairs = match_pairs(args.left_dir, args.right_dir)
        what = f"{len(pairs)} pairs from {args.left_dir} and {args.right_dir}"
    else:
        left, right = read_pair(args.left, args.right)
        what = f"{args.left} and {args.right}"

    if args.strict and known:  # a unit mistake is a user error under --strict, before any work
        from stereocalib.inference.known import implied_known, unit_warnings

        width = left.shape[1] if not sequence else read_pair(str(pairs[0][1]), str(pairs[0][2]))[0].shape[1]
        for warning in unit_warnings(implied_known(known)[0], width):
            raise StereocalibError(f"--strict: {warning}")

    from stereocalib.inference.calibrator import Calibrator

    calibrator = Calibrator.load(args.model, tta=not args.no_mirror, backend=args.backend)
    if sequence:
        from tqdm import tqdm

        def report(name: str, message: str) -> None:
            tqdm.write(f"stereocalib predict: skipped frame {name}: {message}", file=sys.stderr)

        result, frames = calibrator.predict_sequence(
            [(n, str(a), str(b)) for n, a, b in pairs],
            progress=not args.json,
            on_error=report,
            refine=refine,
            known=known,
            square_pixels=args.square_pixels,
            centred=args.centred,
            self_calibrate=not args.no_self_calibration,
            doffs=doffs,
        )
        skipped = sum(f.calibration is None for f in frames)
        what += f" ({len(frames) - skipped} used, {skipped} skipped)"
        if args.per_frame:
            atomic_write_text(args.per_frame, per_frame_csv(frames))
    else:
        result = calibrator.predict(
            left,
            right,
            refine=refine,
            known=known,
            square_pixels=args.square_pixels,
            centred=args.centred,
            doffs=doffs,
        )

    w, h = result.image_size
    text = json.dumps(result.to_json(), indent=2, allow_nan=False)
    if args.out and args.format == "cityscapes":  # the native file keeps the uncertainty and diagnostics
        atomic_write_text(args.out, text + "\n")
    elif args.out:
        write_calibration(result.rig, args.out, args.format, width=w, height=h)
    if args.json or args.out or args.format == "cityscapes":
        print(text)
    else:
        print(dumps_calibration(result.rig, args.format, width=w, height=h), end="")
    if not args.json:
        print(summary(result, what), file=sys.stderr)
        if args.out:
            print(f"wrote {args.out} ({args.format})", file=sys.stderr)
    else:
        for warning in result.warnings:
            print(f"stereocalib predict: warning: {warning}", file=sys.stderr)
    if args.viz or args.cloud:
        from stereocalib.core.images import equalised_principal_points

        write_pictures(left, equalised_principal_points(right, doffs), result, args.viz, args.cloud)
    if args.strict and result.warnings:
        print(f"stereocalib predict: --strict: {len(result.warnings)} warning(s); exit code 3", file=sys.stderr)
        return 3
    return 0
