"""`stereocalib demo`: the main job on the built-in example — calibrate the bundled stereo pair with the
shipped model, refine it with the pair's geometry, and compare with the pair's true calibration.

The bundled pair (``stereocalib/data/example/``) is a 448x224 rectified pair rendered by the project's street
engine from a seed no training set uses, so its exact calibration (``camera.json``) is known.
"""

from __future__ import annotations

import math
import sys

from stereocalib.cli import add_backend
from stereocalib.core.params import ANGLES, RIG_FIELDS, UNITS


def register(sub) -> None:
    p = sub.add_parser("demo", help="calibrate the bundled example pair with the shipped model")
    p.add_argument("--model", help="a checkpoint or shipped-model folder instead of the shipped model")
    p.add_argument("--no-refine", action="store_true", help="the network's estimate only")
    add_backend(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from stereocalib.assets import example_files
    from stereocalib.inference.calibrator import Calibrator

    files = example_files()
    from stereocalib.io import cityscapes

    truth = cityscapes.read(files["camera"])
    calibrator = Calibrator.load(args.model, backend=args.backend)
    result = calibrator.predict(files["left"], files["right"], refine=not args.no_refine)
    rig = result.rig
    out = sys.stdout
    w, h = result.image_size
    print(
        f"stereocalib demo: the bundled {w}x{h} pair ({files['left']}), model "
        f"{args.model or 'shipped'}{'' if args.no_refine else ', refined by the ground plane'}",
        file=out,
    )
    print(f"  {'parameter':<10}{'estimate':>11}{'1-sigma':>10}{'truth':>11}{'error':>10}  unit", file=out)
    for name in RIG_FIELDS:
        scale, unit = (math.degrees(1.0), "deg") if name in ANGLES else (1.0, UNITS[name])
        value, true = getattr(rig, name) * scale, getattr(truth, name) * scale
        sigma = result.sigma.get(name, math.nan) * scale
        print(f"  {name:<10}{value:>11.3f}{sigma:>10.3f}{true:>11.3f}{value - true:>+10.3f}  {unit}", file=out)
    print(
        f"  {'hfov':<10}{result.hfov_deg:>11.2f}{'':>10}{math.degrees(truth.hfov(w)):>11.2f}"
        f"{result.hfov_deg - math.degrees(truth.hfov(w)):>+10.2f}  deg",
        file=out,
    )
    refine = result.diagnostics.get("refine")
    if refine:
        state = "used" if refine["used"] else "not used"
        print(
            f"  ground-plane refinement {state}"
            + (
                f" ({refine['reason']})"
                if not refine["used"]
                else f": inlier ratio {refine['inlier_ratio']:.2f}, residual {refine['residual_m'] * 100:.1f} cm"
            ),
            file=out,
        )
    print(
        "Calibrate your own pair: stereocalib predict LEFT.png RIGHT.png [--refine] [--format kitti --out FILE]",
        file=out,
    )
    return 0
