"""Shipping a trained model: a training checkpoint -> the folder :meth:`Calibrator.load` reads by default.

The folder holds ``model.safetensors`` (the network's state; parameters fp16 by default, buffers fp32),
``model.json`` (format, the :class:`~stereocalib.models.config.ModelConfig`, target statistics, and the error
scale measured through :meth:`Calibrator.measure` on the validation split of the data the model was trained on)
and ``model.onnx``, the same network for ONNX Runtime (:meth:`Calibrator.export_onnx`), written from the shipped
state after model.json; without it the folder still loads, on PyTorch.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from stereocalib._version import __version__
from stereocalib.atomic import atomic_write_bytes, atomic_write_text
from stereocalib.datasets.sample import as_uint8, truth
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibrator import DECODING, META, SHIPPED_DIR, SHIPPED_FORMAT, WEIGHTS, Calibrator
from stereocalib.inference.network import ONNX_FILE


def validation_samples(data: str | os.PathLike) -> Iterator[tuple[Any, Any, dict[str, float], Any]]:
    """(left, right, truth, episode) of every pair of a synthetic dataset's validation split, for
    :meth:`Calibrator.measure` (images as uint8 arrays, exactly as a user's files decode)."""
    from stereocalib.datasets.synthetic import SyntheticDataset

    dataset = SyntheticDataset(data, split="val")
    if len(dataset) == 0:
        raise StereocalibError(f"{data}: the val split is empty; the error scale needs validation pairs")
    for i in range(len(dataset)):
        sample = dataset[i]
        yield as_uint8(sample["left"]), as_uint8(sample["right"]), truth(sample), sample["meta"].get("episode")


def measure_on(calibrator: Calibrator, data: str | os.PathLike, progress: bool = False):
    """The calibrator's error scale on the validation split of dataset folder ``data``."""
    return calibrator.measure(validation_samples(data), progress=progress)


def ship(
    checkpoint: str | os.PathLike,
    out_dir: str | os.PathLike = SHIPPED_DIR,
    data: str | os.PathLike | None = None,
    *,
    fp16: bool = True,
    max_mb: float = 25.0,
) -> dict[str, Any]:
    """Convert a training checkpoint into the shipped form in ``out_dir`` (default: the package's weights folder).

    ``data``: the dataset folder the model was trained on; its validation split measures the error scale stored
    in model.json (required: without it the shipped uncertainty would be made up). ``fp16``: parameters as
    float16 (buffers stay float32). Raises if the weights exceed ``max_mb`` megabytes (10^6 bytes). Returns a
    summary: paths, bytes, the validation statistics and the largest output change from fp16 rounding.
    """
    from safetensors.torch import save

    if data is None:
        raise StereocalibError(
            "shipping a model needs --data: the dataset folder whose val split measures its error scale"
        )
    calibrator = Calibrator.load(checkpoint)
    stats = measure_on(calibrator, data)
    model = calibrator.model
    parameters = {name for name, _ in model.named_parameters()}
    tensors = {
        k: (v.half() if fp16 and k in parameters and v.is_floating_point() else v).detach().clone().contiguous()
        for k, v in model.state_dict().items()
    }
    blob = save(tensors, metadata={"format": SHIPPED_FORMAT})
    if len(blob) > max_mb * 1e6:
        raise StereocalibError(
            f"{checkpoint}: weights take {len(blob) / 1e6:.1f} MB, more than {max_mb:g} MB; "
            "ship with fp16 or a smaller backbone"
        )
    codec = model.codec
    meta = {
        "format": SHIPPED_FORMAT,
        "version": 1,
        "stereocalib": __version__,
        "model": calibrator.config.to_dict(),
        "target_statistics": {
            "outputs": list(codec.names),
            "mean": codec.mean.tolist(),
            "std": codec.std.tolist(),
            "decoding": DECODING,
        },
        "uncertainty": stats.to_dict(),
        "weights": {
            "file": WEIGHTS,
            "parameters": "float16" if fp16 else "float32",
            "bytes": len(blob),
            "sha256": hashlib.sha256(blob).hexdigest(),
        },
        "source": {"checkpoint": Path(checkpoint).name, **calibrator.info},
    }
    out = Path(out_dir)
    atomic_write_bytes(out / WEIGHTS, blob)
    atomic_write_text(out / META, json.dumps(meta, indent=2, default=str) + "\n")  # last: marks the folder done

    shipped = Calibrator.load(out, backend="torch")
    shipped.export_onnx(out / ONNX_FILE)
    left, right, _, _ = next(validation_samples(data))
    x0, y0, w, h = calibrator.crop_box((left.shape[1], left.shape[0]))
    inputs = [torch.from_numpy(calibrator.network_input(x[y0 : y0 + h, x0 : x0 + w])[None]) for x in (left, right)]
    with torch.no_grad():
        change = float((shipped.model(*inputs) - model(*inputs)).abs().max())
    return {"out_dir": str(out), "bytes": len(blob), "validation": stats.to_dict(), "max_abs_z_change": change}
