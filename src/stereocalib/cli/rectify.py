"""`stereocalib rectify`: raw stereo images rectified with a raw rig's calibration.

Examples::

    stereocalib rectify --calib rig.yml left.png right.png --out rectified
    stereocalib rectify --calib rig.yml --left-dir raw/left --right-dir raw/right --out rectified

``--calib``: an OpenCV stereo file (K1 D1 K2 D2 R T, the image size and ``lens_model`` radtan or fisheye; what
``cv2.stereoCalibrate`` gives and ``generate --preset raw`` writes per pair) or a Kalibr camchain.yaml (pinhole
cameras, radtan or equidistant distortion, cam1's T_cn_cnm1). Writes DIR/left/ and DIR/right/ (the
input files' names, as PNG) and DIR/calib.json, the rectified rig (Cityscapes camera JSON), which ``predict --calib``
reads: raw frames -> ``rectify`` -> ``predict --refine`` for the mount pose.
"""

from __future__ import annotations

from pathlib import Path

from stereocalib.errors import StereocalibError


def register(sub) -> None:
    p = sub.add_parser("rectify", help="rectify raw stereo images with a raw rig's calibration",
                       description=__doc__.split("\n\n")[0])  # fmt: skip
    p.add_argument("images", nargs="*", metavar="LEFT RIGHT", help="one raw pair (or --left-dir/--right-dir)")
    p.add_argument("--calib", required=True, help="the raw rig: OpenCV stereo YAML (K1 D1 K2 D2 R T), Kalibr camchain")
    p.add_argument("--left-dir", default=None, help="folder of raw left frames (names matched to --right-dir)")
    p.add_argument("--right-dir", default=None, help="folder of raw right frames")
    p.add_argument("--alpha", default="0", help="0 (default): only valid pixels; 1: every raw pixel kept (OpenCV)")
    p.add_argument("--out", required=True, help="output folder: left/, right/, calib.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import sys

    import cv2
    from tqdm import tqdm

    from stereocalib.atomic import atomic_write_bytes
    from stereocalib.core.images import image_size, read_rgb
    from stereocalib.inference.sequence import match_pairs
    from stereocalib.io import read_raw_rig, write_calibration
    from stereocalib.refine.rectify import Rectifier

    folders = args.left_dir is not None or args.right_dir is not None
    if folders and (args.left_dir is None or args.right_dir is None):
        raise StereocalibError("--left-dir and --right-dir go together: give both folders")
    if folders == bool(args.images) or (args.images and len(args.images) != 2):
        raise StereocalibError("give one raw pair (LEFT RIGHT) or --left-dir and --right-dir, not both")
    try:
        alpha = float(args.alpha)
    except ValueError:
        raise StereocalibError(f"--alpha {args.alpha!r}: a number between 0 and 1") from None
    rectifier = Rectifier(read_raw_rig(args.calib), alpha)
    if folders:
        pairs = [(Path(left), Path(right)) for _, left, right in match_pairs(args.left_dir, args.right_dir)]
    else:
        pairs = [(Path(args.images[0]), Path(args.images[1]))]
    for left, right in pairs:  # every size checked before anything is written (image headers only)
        rectifier.rig.check_image_size(image_size(left), str(left))
        rectifier.rig.check_image_size(image_size(right), str(right))
    out = Path(args.out)
    for left, right in tqdm(pairs, disable=args.quiet, file=sys.stderr, desc="rectify", unit="pair"):
        rectified = rectifier.pair(read_rgb(left), read_rgb(right))
        for side, path, image in zip(("left", "right"), (left, right), rectified):
            ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            if not ok:
                raise StereocalibError(f"cannot encode the rectified {side} image of {path}")
            atomic_write_bytes(out / side / (path.stem + ".png"), png.tobytes())
    rig = rectifier.rectified
    write_calibration(rig, out / "calib.json", "cityscapes", width=rig.extra["image_width"],
                      height=rig.extra["image_height"])  # fmt: skip
    print(f"{len(pairs)} pair(s) rectified into {out}; rectified rig fx {rig.fx:.2f} px, baseline "
          f"{rig.baseline:.4f} (T's unit) in {out / 'calib.json'}")  # fmt: skip
    return 0
