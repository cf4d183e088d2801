"""`Calibrator`: calibrate a rectified stereo rig from its images with a trained network (DESIGN section 6).

    cal = Calibrator.load()                        # the model shipped in stereocalib/weights/
    rig = cal.predict("left.png", "right.png")     # a StereoRig at the images' own resolution
    rig.fx, rig.extra["hfov_deg"], rig.extra["uncertainty"]["fx"]

The network sees both images resized to its input size (:func:`stereocalib.training.transforms.resize`); its outputs
are decoded to real units at that size and mapped back with :meth:`StereoRig.resized`, so fx, fy, u0, v0 and
the disparity are in the caller's pixels. With the mirror test-time augmentation (default) the estimate is
the mean of the predictions for the pair and for its mirrored-and-swapped pair (mapped back with
:func:`stereocalib.training.transforms.mirror_rig`); the uncertainty is defined in :mod:`stereocalib.inference.uncertainty`.

Shipped form (:func:`ship`): a folder with ``model.safetensors`` (the network's state; parameters fp16,
buffers fp32) and ``model.json`` (format, training config, target statistics, validation statistics, source).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import sys
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from tqdm import tqdm

from stereocalib import __version__
from stereocalib.atomic import atomic_write_bytes, atomic_write_text
from stereocalib.core.camera import StereoRig
from stereocalib.core.images import check_pair, read_rgb
from stereocalib.core.params import OUTPUTS, RIG_FIELDS
from stereocalib.errors import StereocalibError
from stereocalib.inference.uncertainty import ValidationStats, fuse_frames, measure, real_sigma, scale_free
from stereocalib.models.networks import CalibrationNet
from stereocalib.training.checkpoint import build_model, load_checkpoint
from stereocalib.training.config import TrainConfig
from stereocalib.training.transforms import mirror_rig, resize

#: Where the shipped model lives inside the package.
SHIPPED_DIR = Path(__file__).resolve().parent / "weights"
WEIGHTS = "model.safetensors"
META = "model.json"
SHIPPED_FORMAT = "stereocalib-shipped-model"
NO_SHIPPED_MODEL = "no shipped model in this install; pass --model CKPT"
#: Parameters a Calibrator reports (those its network predicts), in this order; X, Y, Z are internal.
REPORTED = RIG_FIELDS + ("disparity",)
#: How the raw network outputs decode to real units (written into exported ONNX files).
DECODING = (
    "z: (B, n) standardised outputs in the order of 'outputs'. q = z * std + mean. For images whose own size is "
    "W x H px (whatever they were resized to for the network): fx = exp(q) * W, fy = exp(q) * H, "
    "disparity = exp(q) * W, u0 = q * W - 0.5, v0 = q * H - 0.5 (pixel centres at integer coordinates); "
    "baseline, tx, ty, tz, X, Y, Z = q in metres; pitch, yaw, roll = q in radians (vehicle frame x forward, "
    "y left, z up; positive pitch tilts the optical axis down). See stereocalib.models.targets."
)
INPUTS = (
    "left, right: float32 (B, 3, H, W) RGB in [0, 1], the rectified pair cropped to the centred window of "
    "the model's aspect ratio (x0, y0, W, H), then resized to the model's input size (bilinear, antialiased: "
    "torch.nn.functional.interpolate(antialias=True, align_corners=False)); decode at that window's W x H, "
    "then add x0 to u0 and y0 to v0 for the whole image"
)


@dataclass
class FrameEstimate:
    """One frame of a sequence: its estimate (None if the frame was skipped) or the reason it was skipped."""

    name: str
    rig: StereoRig | None
    error: str | None = None


def as_rgb(image: Any, what: str) -> np.ndarray:
    """A path, PIL image or numpy array (H, W[, 1|3|4], uint8 or float in [0, 1]) -> (H, W, 3) uint8 RGB."""
    if isinstance(image, str | os.PathLike):
        return read_rgb(image)
    if isinstance(image, Image.Image):
        return np.asarray(image.convert("RGB"), dtype=np.uint8)
    if not isinstance(image, np.ndarray):
        raise StereocalibError(
            f"{what}: expected a file path, a PIL image or a numpy array, got {type(image).__name__}"
        )
    a = image[..., None] if image.ndim == 2 else image
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise StereocalibError(f"{what}: array of shape {image.shape} is not an image (expected H x W x 3)")
    a = np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a[..., :3]
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if np.issubdtype(a.dtype, np.floating) and np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0:
        return np.round(a * 255.0).astype(np.uint8)
    raise StereocalibError(f"{what}: array of {a.dtype} must be uint8 or float in [0, 1]")


def validation_loader(data: str | os.PathLike, input_size: tuple[int, int], batch_size: int = 32):
    """Batches of the validation split of a dataset folder, prepared as in training (no augmentation)."""
    from torch.utils.data import DataLoader

    from stereocalib.datasets.sample import collate
    from stereocalib.training.loaders import open_dataset
    from stereocalib.training.transforms import PrepareSample

    dataset = open_dataset(data, "val", PrepareSample(input_size, 1, False))
    if len(dataset) == 0:
        raise StereocalibError(f"{data}: the val split is empty; the error scale needs validation pairs")
    return DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate)


def refined(left: np.ndarray, right: np.ndarray, rig: StereoRig) -> StereoRig:
    """A network estimate refined by the pair's geometry (:func:`stereocalib.refine.refine`), prior sigmas =
    its uncertainty; ``extra`` keeps the network's keys, updates ``uncertainty`` and adds ``refine``."""
    from stereocalib.refine import refine

    result = refine(left, right, rig, prior_sigma=rig.extra["uncertainty"])
    ground = result.diagnostics.get("ground", {})
    extra = dict(rig.extra)
    extra["uncertainty"] = {**rig.extra["uncertainty"], **{k: v for k, v in result.sigma.items() if math.isfinite(v)}}
    extra["refine"] = {
        "used": bool(ground.get("reliable")),
        "reason": ground.get("reason"),
        "inlier_ratio": ground.get("inlier_ratio"),
        "residual_m": ground.get("residual_m"),
        "ground": {k: ground.get(k) for k in ("pitch", "roll", "tz")},
        "warnings": list(result.warnings),
    }
    return StereoRig(**result.rig.to_dict(), extra=extra)


class Calibrator:
    """A trained calibration network ready to calibrate stereo pairs of any size.

    model: the network (eval mode); config: its training config (input size); stats: its validation error
    scale (None: the training-label spread, see :mod:`stereocalib.inference.uncertainty`); source: where it came from;
    tta: average with the mirrored-and-swapped pair (and measure their disagreement); info: checkpoint details.
    """

    def __init__(
        self,
        model: CalibrationNet,
        config: TrainConfig,
        stats: ValidationStats | None = None,
        source: str = "",
        tta: bool = True,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.model = model.eval()
        self.config = config
        self.input_size = (int(config.input_size[0]), int(config.input_size[1]))
        self.names = tuple(n for n in REPORTED if n in model.names)
        codec = model.codec
        self.stats = stats or ValidationStats(
            {n: float(codec.std[codec.index(n)]) for n in self.names},
            source="training-label spread (no validation statistics: an upper bound)",
        )
        self.source = source
        self.tta = tta
        self.info = dict(info or {})

    # --- loading -------------------------------------------------------------------------------------------
    @classmethod
    def load(
        cls, path: str | os.PathLike | None = None, *, val_data: str | os.PathLike | None = None, tta: bool = True
    ) -> Calibrator:
        """The shipped model (``path`` None), a shipped-form folder (or its model.json) or a training checkpoint.

        ``val_data``: a dataset folder whose validation split measures the model's error scale now (a training
        checkpoint carries none; the shipped model has its own).
        """
        if path is None:
            if not (SHIPPED_DIR / META).is_file():
                raise StereocalibError(NO_SHIPPED_MODEL)
            path = SHIPPED_DIR
        path = Path(path)
        if path.is_dir() or path.suffix.lower() in (".json", ".safetensors"):
            calibrator = cls._load_shipped(path if path.is_dir() else path.parent, tta)
        else:
            loaded = load_checkpoint(path)
            calibrator = cls(loaded.model, loaded.config, None, str(path), tta, loaded.info)
        if val_data is not None:
            calibrator.stats = calibrator.measure(validation_loader(val_data, calibrator.input_size))
        return calibrator

    @classmethod
    def _load_shipped(cls, folder: Path, tta: bool) -> Calibrator:
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        meta_path, weights_path = folder / META, folder / WEIGHTS
        if not meta_path.is_file() or not weights_path.is_file():
            raise StereocalibError(
                f"{folder}: not a shipped model (needs {META} and {WEIGHTS}); "
                "pass a training checkpoint or a folder written by `stereocalib export --ship`"
            )
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise StereocalibError(f"{meta_path}: unreadable ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != SHIPPED_FORMAT:
            raise StereocalibError(f"{meta_path}: not a stereocalib shipped-model file")
        config = TrainConfig.from_dict(meta["config"], f"{meta_path}: config")
        model = build_model(config, pretrained=False)
        try:
            state = load_file(weights_path)
            model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
        except (SafetensorError, OSError, RuntimeError) as e:
            raise StereocalibError(f"{weights_path}: weights do not load into the config's network ({e})") from None
        stats = ValidationStats.from_dict(meta["uncertainty"]) if meta.get("uncertainty") else None
        return cls(model, config, stats, str(folder), tta)

    # --- prediction ----------------------------------------------------------------------------------------
    def network_input(self, rgb: np.ndarray) -> torch.Tensor:
        """(H, W, 3) uint8 RGB -> (3, h, w) float in [0, 1] at the network's input size.

        The training resize (bilinear, antialiased) runs on the 8-bit image: tens of times faster on the CPU than
        on floats, and like reading an 8-bit image of the network's size (within 1/255 of the float resize).
        """
        return resize(torch.from_numpy(rgb.copy()).permute(2, 0, 1), self.input_size).float().div(255.0).contiguous()

    def _at_size(self, values: np.ndarray, size: tuple[int, int]) -> dict[str, float]:
        """Decoded outputs at the network's input size -> the reported parameters at image ``size`` (W, H)."""
        named = dict(zip(self.model.names, (float(v) for v in values)))
        out = StereoRig.from_dict(named).resized(self.input_size, size).to_dict()
        if "disparity" in named:
            out["disparity"] = named["disparity"] * size[0] / self.input_size[0]
        return out

    @torch.no_grad()
    def _estimate(self, left: torch.Tensor, right: torch.Tensor, sizes) -> tuple[np.ndarray, np.ndarray]:
        """Network-size images (B, 3, h, w) of pairs whose own sizes are ``sizes`` (B, 2) -> estimates (B, k) and
        mirror parts of the uncertainty (B, k), real units at those sizes, in :attr:`names` order."""
        B = left.shape[0]
        if self.tta:
            left, right = torch.cat([left, right.flip(-1)]), torch.cat([right, left.flip(-1)])
        z = self.model(left, right)
        net = torch.tensor([self.input_size], dtype=z.dtype).expand(len(z), 2)
        real = self.model.codec.decode(z, net).double().numpy()
        values, mirror = np.empty((B, len(self.names))), np.zeros((B, len(self.names)))
        for b in range(B):
            size = (int(sizes[b][0]), int(sizes[b][1]))
            plain = self._at_size(real[b], size)
            back = (
                mirror_rig(StereoRig.from_dict(self._at_size(real[B + b], size)), size[0]).to_dict() if self.tta else {}
            )
            for i, name in enumerate(self.names):
                if name in back:  # rig fields; the disparity refers to another pixel in the mirrored pair
                    values[b, i] = (plain[name] + back[name]) / 2.0
                    mirror[b, i] = abs(plain[name] - back[name]) / 2.0
                else:
                    values[b, i] = plain[name]
        return values, mirror

    def _rig(self, values: np.ndarray, mirror: np.ndarray, size: tuple[int, int]) -> StereoRig:
        estimate = dict(zip(self.names, (float(v) for v in values)))
        validation = {
            n: real_sigma(n, self.stats.sigma[n], estimate[n], size) if n in self.stats.sigma else math.nan
            for n in self.names
        }
        parts = {"validation": validation, "mirror": dict(zip(self.names, (float(m) for m in mirror)))}
        sigma = {n: math.hypot(validation[n], parts["mirror"][n]) for n in self.names}
        rig = StereoRig.from_dict(estimate)
        extra = {
            "hfov_deg": math.degrees(rig.hfov(size[0])),
            "uncertainty": sigma,
            "image_size": list(size),
            "uncertainty_parts": parts,
            "uncertainty_source": self.stats.source,
        }
        if "disparity" in estimate:
            extra["disparity"] = estimate["disparity"]
        return StereoRig(**rig.to_dict(), extra=extra)

    def predict(self, left: Any, right: Any, refine: bool = False) -> StereoRig:
        """Calibrate one rectified pair: paths, PIL images or numpy (H, W, 3) uint8 arrays of equal size.

        Returns the rig at the images' own resolution (px, m, rad; fields the network does not predict NaN)
        with ``extra``: ``hfov_deg`` (horizontal field of view, degrees), ``uncertainty`` {parameter: 1-sigma in
        real units, angles in radians; see :mod:`stereocalib.inference.uncertainty` for what it means}, ``image_size``
        [W, H], ``disparity`` (px, at the model's reference pixel), ``uncertainty_parts`` {"validation",
        "mirror"} and ``uncertainty_source``.

        ``refine``: the network's estimate is the prior of :func:`stereocalib.refine.refine` (SGBM disparity and
        a RANSAC ground-plane fit for pitch, roll and height, fused by their uncertainties); ``extra["refine"]``
        then reports the fit (reliable, reason, inlier ratio, residual) and its warnings, e.g. a fallback to the
        prior when no ground is visible.
        """
        a, b = as_rgb(left, "left image"), as_rgb(right, "right image")
        what = f"{left} and {right}" if isinstance(left, str | os.PathLike) else "left and right images"
        check_pair(a, b, what)
        size = (a.shape[1], a.shape[0])
        x0, y0, w, h = self.crop_box(size)
        crop_a, crop_b = a[y0 : y0 + h, x0 : x0 + w], b[y0 : y0 + h, x0 : x0 + w]
        values, mirror = self._estimate(self.network_input(crop_a)[None], self.network_input(crop_b)[None], [(w, h)])
        rig = self._rig(values[0], mirror[0], (w, h))
        extra = {**rig.extra, "image_size": list(size), "crop": [x0, y0, w, h]}
        rig = StereoRig(**rig.cropped(-x0, -y0).to_dict(), extra=extra)
        extra["hfov_deg"] = math.degrees(rig.hfov(size[0]))
        return refined(a, b, rig) if refine else rig

    def crop_box(self, size: tuple[int, int]) -> tuple[int, int, int, int]:
        """The centred window (x0, y0, w, h) of an image of ``size`` (W, H) with the network's aspect ratio.

        The network was trained on images of one aspect ratio (e.g. 2:1); a wider or taller image (KITTI's
        1241x376) is cropped to that ratio before resizing rather than squashed, so its content keeps its shape.
        The estimate is then shifted back to the whole image (u0 += x0, v0 += y0; fx, fy and disparity are
        unchanged by cropping).
        """
        W, H = size
        aspect = self.input_size[0] / self.input_size[1]
        w, h = (round(H * aspect), H) if W / H > aspect else (W, round(W / aspect))
        w, h = min(w, W), min(h, H)
        return (W - w) // 2, (H - h) // 2, w, h

    def fuse(self, rigs: list[StereoRig]) -> StereoRig:
        """One calibration from per-frame estimates of one rig (same image size), weighted by their uncertainty."""
        names = [n for n in self.names if n in RIG_FIELDS]
        values = [{n: getattr(r, n) for n in names} for r in rigs]
        sigmas = [{n: r.extra["uncertainty"][n] for n in names} for r in rigs]
        validation = [r.extra["uncertainty_parts"]["validation"] for r in rigs]
        fused, sigma = fuse_frames(values, sigmas, validation, self.stats.correlation)
        rig = StereoRig.from_dict(fused)
        size = rigs[0].extra["image_size"]
        return StereoRig(
            **rig.to_dict(),
            extra={
                "hfov_deg": math.degrees(rig.hfov(size[0])),
                "uncertainty": sigma,
                "image_size": list(size),
                "frames": len(rigs),
                "uncertainty_source": self.stats.source,
            },
        )

    def predict_sequence(
        self,
        pairs: Iterable,
        progress: bool = True,
        on_error: Callable[[str, str], None] | None = None,
        refine: bool = False,
    ) -> tuple[StereoRig, list[FrameEstimate]]:
        """Calibrate a sequence of pairs of one rig: (fused rig, one FrameEstimate per pair).

        ``pairs``: (name, left, right) tuples (as :func:`stereocalib.inference.sequence.match_pairs` gives) or (left,
        right). A pair that cannot be used (unreadable, mismatched, too small, another size than the first
        usable frame) is skipped and reported through ``on_error(name, message)``; if none is usable, a
        StereocalibError. The fused rig's ``extra`` has ``hfov_deg``, ``uncertainty``, ``image_size`` and
        ``frames`` (frames used); the fusion is described in :mod:`stereocalib.inference.uncertainty`. ``refine``: each
        frame is refined by its own geometry before fusing (see :meth:`predict`).
        """
        items = list(pairs)
        if not items:
            raise StereocalibError("the sequence has no frames")
        frames: list[FrameEstimate] = []
        size = None
        for index, item in enumerate(tqdm(items, disable=not progress, file=sys.stderr, unit="pair", desc="predict")):
            name, left, right = item if len(item) == 3 else (str(index), *item)
            try:
                rig = self.predict(left, right, refine=refine)
                if size is None:
                    size = rig.extra["image_size"]
                elif rig.extra["image_size"] != size:
                    w, h = rig.extra["image_size"]
                    raise StereocalibError(
                        f"frame {name}: {w}x{h} px, but the sequence's first usable frame is "
                        f"{size[0]}x{size[1]} px (one rig, one image size)"
                    )
                frames.append(FrameEstimate(str(name), rig))
            except StereocalibError as e:
                frames.append(FrameEstimate(str(name), None, str(e)))
                if on_error is not None:
                    on_error(str(name), str(e))
        good = [f.rig for f in frames if f.rig is not None]
        if not good:
            raise StereocalibError(
                f"none of the {len(frames)} frames of the sequence is usable (first problem: {frames[0].error})"
            )
        return self.fuse(good), frames

    # --- validation statistics -----------------------------------------------------------------------------
    def measure(self, loader: Iterable[dict]) -> ValidationStats:
        """The error scale of this calibrator's estimates over validation batches (training-format dicts)."""
        errors, mirrors, absolute, episodes, first = [], [], [], [], None
        columns = [OUTPUTS.index(n) for n in self.names]
        for batch in loader:
            sizes = batch["size"].double().numpy()
            values, mirror = self._estimate(batch["left"], batch["right"], sizes)
            truth = batch["target"].double().numpy()[:, columns]
            errors.append(
                np.stack(
                    [
                        scale_free(n, values[:, i], sizes) - scale_free(n, truth[:, i], sizes)
                        for i, n in enumerate(self.names)
                    ],
                    1,
                )
            )
            mirrors.append(mirror)
            absolute.append(np.abs(values - truth))
            episodes += [m.get("episode", f"pair {len(episodes) + j}") for j, m in enumerate(batch["meta"])]
            first = first or [int(sizes[0][0]), int(sizes[0][1])]
        if not errors:
            raise StereocalibError("no validation pairs to measure the error scale on")
        sigma, correlation = measure(np.concatenate(errors), episodes, self.names)
        mae = dict(zip(self.names, (float(x) for x in np.nanmean(np.concatenate(absolute), 0))))
        mirror_mae = dict(zip(self.names, (float(x) for x in np.mean(np.concatenate(mirrors), 0))))
        return ValidationStats(
            sigma, correlation, len(episodes), first, mae, mirror_mae, f"validation split ({len(episodes)} pairs)"
        )

    # --- export --------------------------------------------------------------------------------------------
    def export_onnx(self, path: str | os.PathLike, opset: int = 17) -> dict[str, Any]:
        """Write the network as ONNX (inputs ``left``, ``right`` at the input size -> raw output ``z``), atomically.

        The batch axis is dynamic. The file's metadata key ``stereocalib`` holds JSON: input size, inputs,
        output names, target mean/std and :data:`DECODING`. Returns that dict.
        """
        import onnx

        w, h = self.input_size
        example = torch.rand(2, 1, 3, h, w, generator=torch.Generator().manual_seed(0))
        buffer = io.BytesIO()
        axes = {name: {0: "batch"} for name in ("left", "right", "z")}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and tracer notes
            torch.onnx.export(
                self.model,
                (example[0], example[1]),
                buffer,
                input_names=["left", "right"],
                output_names=["z"],
                dynamic_axes=axes,
                opset_version=opset,
                dynamo=False,
            )
        proto = onnx.load_from_string(buffer.getvalue())
        codec = self.model.codec
        info = {
            "input_size": [w, h],
            "inputs": INPUTS,
            "outputs": list(codec.names),
            "mean": codec.mean.tolist(),
            "std": codec.std.tolist(),
            "decoding": DECODING,
            "source": self.source,
            "stereocalib": __version__,
        }
        onnx.helper.set_model_props(proto, {"stereocalib": json.dumps(info)})
        atomic_write_bytes(path, proto.SerializeToString())
        return info


def ship(
    checkpoint: str | os.PathLike,
    out_dir: str | os.PathLike = SHIPPED_DIR,
    data: str | os.PathLike | None = None,
    *,
    fp16: bool = True,
    batch_size: int = 32,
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
    loader = validation_loader(data, calibrator.input_size, batch_size)
    stats = calibrator.measure(loader)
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
    info = {"checkpoint": Path(checkpoint).name, **calibrator.info}
    meta = {
        "format": SHIPPED_FORMAT,
        "version": 1,
        "stereocalib": __version__,
        "config": calibrator.config.to_dict(),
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
        "source": info,
    }
    out = Path(out_dir)
    atomic_write_bytes(out / WEIGHTS, blob)
    atomic_write_text(out / META, json.dumps(meta, indent=2, default=str) + "\n")  # last: marks the folder done

    shipped = Calibrator.load(out)
    batch = next(iter(loader))
    with torch.no_grad():
        change = float(
            (shipped.model(batch["left"], batch["right"]) - model(batch["left"], batch["right"])).abs().max()
        )
    return {"out_dir": str(out), "bytes": len(blob), "validation": stats.to_dict(), "max_abs_z_change": change}
