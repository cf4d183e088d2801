"""`stereocalib export`: a trained model as ONNX, or in the shipped form the package loads by default.

Examples::

    stereocalib export --onnx model.onnx                                  # the shipped model
    stereocalib export --onnx src/stereocalib/weights/model.onnx          # regenerate the shipped ONNX file
    stereocalib export --checkpoint runs/mn/best.ckpt --onnx model.onnx
    stereocalib export --checkpoint runs/mn/best.ckpt --ship src/stereocalib/weights --data data/driving

ONNX: inputs ``left`` and ``right`` (float32 (B, 3, H, W) RGB in [0, 1], resized to the model's input size),
output ``z`` (standardised, one column per output); the metadata key ``stereocalib`` holds the output names,
the target mean and std and how z decodes to pixels, metres and radians at the caller's resolution. The export
is checked against PyTorch with ONNX Runtime. ``--ship``: model.safetensors (fp16 parameters) + model.json
(config, target statistics, the error scale measured on ``--data``'s validation split).
"""

from __future__ import annotations

import sys
from pathlib import Path

from stereocalib.errors import StereocalibError

#: Largest difference between ONNX Runtime's and PyTorch's raw outputs accepted by the export check.
TOLERANCE = 1e-4


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="export a model to ONNX or to the shipped form", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--checkpoint", help="training checkpoint or shipped-model folder (default: the shipped model)")
    p.add_argument("--onnx", metavar="FILE", help="write the network as ONNX to FILE (atomically)")
    p.add_argument("--ship", metavar="DIR", help="write model.safetensors + model.json into DIR (needs --data)")
    p.add_argument("--data", help="with --ship: dataset folder whose val split measures the error scale")
    p.add_argument("--fp32", action="store_true", help="with --ship: keep float32 parameters (default float16)")
    p.set_defaults(func=run)


def check_onnx(calibrator, path, batch: int = 2) -> float:
    """Largest |ONNX Runtime - PyTorch| over the raw outputs of a random batch of pairs."""
    import numpy as np
    import onnxruntime as ort
    import torch

    w, h = calibrator.input_size
    left, right = torch.rand(2, batch, 3, h, w, generator=torch.Generator().manual_seed(1))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(["z"], {"left": left.numpy(), "right": right.numpy()})[0]
    with torch.no_grad():
        want = calibrator.model(left, right).numpy()
    return float(np.abs(got - want).max())


def run(args) -> int:
    if not args.onnx and not args.ship:
        raise StereocalibError("nothing to do: give --onnx FILE and/or --ship DIR")
    if args.ship:
        from stereocalib.training.shipping import ship

        if args.checkpoint is None:
            raise StereocalibError("--ship needs --checkpoint (the training checkpoint to ship)")
        result = ship(args.checkpoint, args.ship, args.data, fp16=not args.fp32)
        print(
            f"wrote {result['out_dir']} ({result['bytes'] / 1e6:.1f} MB of weights; validation pairs "
            f"{result['validation']['pairs']}; largest output change from rounding {result['max_abs_z_change']:.2e})",
            file=sys.stderr,
        )
    if args.onnx:
        import onnx  # noqa: F401 - first, so that a missing [onnx] extra is named before anything is loaded

        from stereocalib.inference.calibrator import Calibrator

        calibrator = Calibrator.load(args.checkpoint, backend="torch")
        calibrator.export_onnx(args.onnx)
        error = check_onnx(calibrator, args.onnx)
        if not error <= TOLERANCE:
            Path(args.onnx).unlink()
            raise StereocalibError(f"{args.onnx}: ONNX Runtime differs from PyTorch by {error:.2e} (> {TOLERANCE})")
        w, h = calibrator.input_size
        print(
            f"wrote {args.onnx} (inputs left, right at {w}x{h} px; ONNX Runtime matches PyTorch within {error:.1e})",
            file=sys.stderr,
        )
    return 0
