"""`Calibrator`: the one estimator that turns stereo pairs into :class:`Calibration` results (docs/design.md section 5).

    cal = Calibrator.load()                        # the model shipped in stereocalib/weights/
    result = cal.predict("left.png", "right.png")  # a Calibration at the images' own resolution
    result.rig.fx, result.sigma["fx"], result.hfov_deg

Every path that runs a network goes through :meth:`Calibrator.predict_batch`: ``predict``, ``predict_sequence``,
``evaluate``, the benchmark's network and hybrid rows, the validation measurement behind the uncertainty
(:meth:`Calibrator.measure`) and shipping. Per pair: the centred window of the model's aspect ratio is cut out
(:meth:`Calibrator.crop_box`), resized to the input size (:func:`stereocalib.core.images.resize` on the 8-bit
image), run through the network with its mirrored-and-swapped twin (:meth:`StereoRig.mirrored`), decoded to real
units at the window's size, averaged with the twin, shifted back to the whole image, and given its uncertainty
(:mod:`stereocalib.inference.uncertainty`).

Shipped form: a folder with ``model.safetensors`` (the network's state; parameters fp16, buffers fp32), ``model.onnx``
(the same network for ONNX Runtime, written from it by :meth:`Calibrator.export_onnx`) and ``model.json`` (format, the
:class:`~stereocalib.models.config.ModelConfig`, target statistics, validation statistics, source); written by
:func:`stereocalib.training.shipping.ship`. The network runs on ONNX Runtime or PyTorch
(:mod:`stereocalib.inference.network`); everything else is numpy, so the core install needs no PyTorch.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stereocalib._version import __version__
from stereocalib.atomic import atomic_write_bytes
from stereocalib.core.camera import StereoRig
from stereocalib.core.images import as_rgb, check_pair, equalised_principal_points, resize_rgb
from stereocalib.core.params import GROUND_POSE, POINT, RIG_FIELDS
from stereocalib.core.scale_free import to_scale_free
from stereocalib.errors import StereocalibError
from stereocalib.inference.calibration import Calibration
from stereocalib.inference.known import check_known, contradiction_warnings, implied_known, unit_warnings
from stereocalib.inference.network import (
    BACKENDS,
    ONNX_FILE,
    Network,
    OnnxNetwork,
    TorchNetwork,
    require_torch,
    torch_installed,
)
from stereocalib.inference.uncertainty import ValidationStats, fuse_frames, measure, real_sigma
from stereocalib.models.config import ModelConfig

#: Where the shipped model lives inside the package.
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "weights"
WEIGHTS = "model.safetensors"
META = "model.json"
SHIPPED_FORMAT = "stereocalib-shipped-model"
NO_SHIPPED_MODEL = "no shipped model in this install; pass --model CKPT"
#: Outputs a Calibrator decodes (those of them its network predicts), in this order: the rig, the reference pixel's
#: disparity and its 3D point X, Y, Z (the paper's proxy variables; evaluated, not part of a calibration file).
REPORTED = RIG_FIELDS + ("disparity",) + POINT
#: Pairs per forward pass in :meth:`Calibrator.predict_batch`.
BATCH_SIZE = 32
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
    """One frame of a sequence: its calibration (None if the frame was skipped) or the reason it was skipped."""

    name: str
    calibration: Calibration | None
    error: str | None = None


def with_known(
    estimate: Calibration, known: Mapping[str, float], implied: Mapping[str, str] | None = None
) -> Calibration:
    """The estimate with the known values (px, m, rad) put in exactly, sigma 0, and each parameter's source
    ("known", or for a value a known one implies, ``implied``'s text: :func:`.known.implied_known`)."""
    if not known:
        return estimate
    rig = estimate.rig.replace(**known)
    sigma = {**estimate.sigma, **dict.fromkeys(known, 0.0)}
    source = {**estimate.diagnostics.get("source", {}), **dict.fromkeys(known, "known"), **(implied or {})}
    return estimate.replace(rig=rig, sigma=sigma, diagnostics={**estimate.diagnostics, "source": source})


#: A number in a warning's text (what differs between frames of one finding).
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def counted_warnings(per_frame: Sequence[Sequence[str]]) -> tuple[str, ...]:
    """The frames' warnings as one line per finding: lines that differ only in their numbers are one finding,
    said once with its count ("on 14 of 51 frames: ..." and the ranges of the numbers), in first-seen order."""
    groups: dict[str, list[str]] = {}
    for frame in per_frame:
        for text in dict.fromkeys(frame):
            groups.setdefault(_NUMBER.sub("#", text), []).append(text)
    out = []
    for template, texts in groups.items():
        if len(per_frame) == 1:
            out.append(texts[0])
            continue
        numbers = np.array([[float(x) for x in _NUMBER.findall(t)] for t in texts])
        parts = iter(template.split("#"))
        line = next(parts)
        for column, part in zip(numbers.T, parts):
            lo, hi = column.min(), column.max()
            line += (f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}") + part
        out.append(f"on {len(texts)} of {len(per_frame)} frames: {line}")
    return tuple(out)


def known_warnings(estimate: Calibration, known: Mapping[str, float]) -> list[str]:
    """Warnings on the known values (px, m, rad) for an estimate before they are put in: a value almost surely in
    the wrong unit, and a network value that contradicts a known one (:mod:`stereocalib.inference.known`)."""
    network = {n: getattr(estimate.rig, n) for n in known}
    return unit_warnings(known, estimate.image_size[0]) + contradiction_warnings(network, estimate.sigma, known)


def constrained(estimate: Calibration, square_pixels: bool = False, centred: bool = False) -> Calibration:
    """The estimate under the constraints users state: ``square_pixels`` fuses the network's fx and fy into one
    focal length (inverse-variance mean of the two estimates of it; known values win); ``centred`` puts the
    principal point at the image centre ((W - 1) / 2, (H - 1) / 2) exactly, sigma 0."""
    rig, sigma = estimate.rig, dict(estimate.sigma)
    source = dict(estimate.diagnostics.get("source", {}))
    if square_pixels:
        from stereocalib.core.fusion import fuse_many

        fused, fused_sigma = fuse_many([{"f": rig.fx}, {"f": rig.fy}], [{"f": sigma["fx"]}, {"f": sigma["fy"]}])
        rig = rig.replace(fx=fused["f"], fy=fused["f"])
        sigma.update(fx=fused_sigma["f"], fy=fused_sigma["f"])
        if "known" not in (source.get("fx"), source.get("fy")):
            source.update(fx="network (square pixels)", fy="network (square pixels)")
    if centred:
        w, h = estimate.image_size
        rig = rig.replace(u0=(w - 1) / 2.0, v0=(h - 1) / 2.0)
        sigma.update(u0=0.0, v0=0.0)
        source.update(u0="centred", v0="centred")
    return estimate.replace(rig=rig, sigma=sigma, diagnostics={**estimate.diagnostics, "source": source})


def refined(left: np.ndarray, right: np.ndarray, estimate: Calibration) -> Calibration:
    """A network estimate refined by the pair's geometry (:func:`stereocalib.refine.refine`) with its sigmas as
    the prior's; the fit goes to ``diagnostics["refine"]``, its warnings to the result's warnings."""
    from stereocalib.refine import refine

    result = refine(left, right, estimate.rig, prior_sigma=dict(estimate.sigma))
    ground = result.diagnostics.get("ground", {})
    sigma = {**estimate.sigma, **{k: v for k, v in result.sigma.items() if math.isfinite(v)}}
    fit = {
        "used": bool(ground.get("reliable")),
        "reason": ground.get("reason"),
        "inlier_ratio": ground.get("inlier_ratio"),
        "residual_m": ground.get("residual_m"),
        "ground": {k: ground.get(k) for k in GROUND_POSE},
    }
    source = dict(estimate.diagnostics.get("source", {}))
    if fit["used"]:
        geometric = [*GROUND_POSE, "baseline"] if "scale" in result.diagnostics else list(GROUND_POSE)
        for name in geometric:
            if source.get(name) != "known":
                known_height = name == "baseline" and source.get("tz") == "known"
                source[name] = "ground plane + " + ("known height" if known_height else "network")
    return estimate.replace(
        rig=result.rig,
        sigma=sigma,
        warnings=estimate.warnings + tuple(result.warnings),
        diagnostics={**estimate.diagnostics, "refine": fit, "source": source},
    )


#: Frames (evenly spaced) whose ground planes refine a sequence.
GROUND_FRAMES = 8


def _images(pairs: Sequence, step: int = 1, doffs: float = 0.0):
    """(left, right) uint8 RGB arrays of (left, right) paths or images, every ``step``-th pair; the right image
    shifted by ``doffs`` px (:func:`stereocalib.core.images.equalised_principal_points`)."""
    return (
        (as_rgb(a, "left image"), equalised_principal_points(as_rgb(b, "right image"), doffs))
        for a, b in list(pairs)[::step]
    )


def sequence_features(pairs: Sequence, progress: bool = False, doffs: float = 0.0) -> list:
    """SIFT stereo features of every (left, right) pair (:func:`stereocalib.refine.selfcal.stereo_features`);
    ``doffs`` [px] as in :meth:`Calibrator.predict`."""
    from tqdm import tqdm

    from stereocalib.refine.selfcal import stereo_features

    bar = tqdm(
        _images(pairs, doffs=doffs),
        total=len(pairs),
        disable=not progress,
        file=sys.stderr,
        unit="frame",
        desc="features",
    )
    return [stereo_features(a, b) for a, b in bar]


def self_calibrated(
    estimate: Calibration, features: Sequence, known: Mapping[str, float], square_pixels: bool, progress: bool = False
) -> Calibration:
    """A sequence's fused estimate with the intrinsics its motion constrains replaced by the self-calibration's
    (:func:`stereocalib.refine.selfcal.self_calibrate` on the frames' ``features``, the estimate as prior); its
    report in ``diagnostics["self_calibration"]``, its warnings joined. ``progress``: a bar of its steps."""
    from tqdm import tqdm

    from stereocalib.refine.selfcal import self_calibrate

    bar = tqdm(total=3, disable=not progress, file=sys.stderr, desc="self-calibration", unit="step")

    def stage(name: str) -> None:
        bar.set_postfix_str(name)
        bar.update(1)

    names = ("fx", "fy", "u0", "v0")
    result = self_calibrate(
        features,
        {n: getattr(estimate.rig, n) for n in names},
        {n: estimate.sigma.get(n, math.nan) for n in names},
        estimate.image_size[0],
        known={n: v for n, v in known.items() if n in names},
        square_pixels=square_pixels,
        stage=stage,
    )
    bar.update(bar.total - bar.n)  # steps it skipped (nothing left to calibrate, a straight drive) count as done
    bar.close()
    used = [n for n in names if result.constrained[n]]
    source = {**estimate.diagnostics.get("source", {}), **dict.fromkeys(used, "drive (self-calibration)")}
    report = {
        **result.diagnostics,
        "constrained": result.constrained,
        "values": result.values,
        "sigma": result.sigma,
        "data_sigma": result.data_sigma,
    }
    return estimate.replace(
        rig=estimate.rig.replace(**{n: result.values[n] for n in used}),
        sigma={**estimate.sigma, **{n: result.sigma[n] for n in used}},
        warnings=estimate.warnings + tuple(result.warnings),
        diagnostics={**estimate.diagnostics, "source": source, "self_calibration": report},
    )


def sequence_refined(estimate: Calibration, pairs: Sequence, doffs: float = 0.0) -> Calibration:
    """A sequence's estimate with pitch, roll and height (or baseline) from the ground planes of up to
    ``GROUND_FRAMES`` of its frames (:func:`stereocalib.refine.refine_sequence`, the estimate as prior); ``doffs``
    [px] as in :meth:`Calibrator.predict`."""
    from stereocalib.refine import refine_sequence

    step = max(1, math.ceil(len(pairs) / GROUND_FRAMES))
    images = _images(pairs, step, doffs)
    values, sigma, report, found = refine_sequence(images, estimate.rig, dict(estimate.sigma))
    source = dict(estimate.diagnostics.get("source", {}))
    if report["reliable"]:
        changed = [*GROUND_POSE, "baseline"] if "scale" in report else list(GROUND_POSE)
        for name in changed:
            if source.get(name) != "known":
                source[name] = "ground plane + " + source.get(name, "network")
    sigma = {**estimate.sigma, **{k: v for k, v in sigma.items() if math.isfinite(v)}}
    return estimate.replace(
        rig=estimate.rig.replace(**values),
        sigma=sigma,
        warnings=estimate.warnings + tuple(found),
        diagnostics={**estimate.diagnostics, "refine": report, "source": source},
    )


class Calibrator:
    """A trained calibration network ready to calibrate stereo pairs of any size.

    network: what runs (:class:`~stereocalib.inference.network.Network`: ONNX Runtime or PyTorch); config: its
    :class:`ModelConfig`; stats: its validation error scale (None: the training-label spread, see
    :mod:`stereocalib.inference.uncertainty`); source: where it came from; tta: average with the
    mirrored-and-swapped pair (and measure their disagreement); info: checkpoint details.
    """

    def __init__(
        self,
        network: Network,
        config: ModelConfig,
        stats: ValidationStats | None = None,
        source: str = "",
        tta: bool = True,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.network = network
        self.config = config
        self.input_size = config.input_size
        self.names = tuple(n for n in REPORTED if n in network.names)
        self.stats = stats or ValidationStats(
            {n: float(network.std[network.index(n)]) for n in self.names},
            source="training-label spread (no validation statistics: an upper bound)",
        )
        self.source = source
        # The Average method ignores its images: a mirror pass would only move its constant answer (u0 -> the
        # image centre, ty, yaw, roll -> their mirror means), so it has none.
        self.tta = tta and config.arch != "average"
        self.info = dict(info or {})

    @classmethod
    def from_model(cls, model, config: ModelConfig, stats=None, source: str = "", tta: bool = True, info=None):
        """A calibrator running the PyTorch network ``model`` (a ``CalibrationNet``) on the CPU."""
        return cls(TorchNetwork(model, config.input_size), config, stats, source, tta, info)

    @property
    def backend(self) -> str:
        """What runs the network: "onnx" (ONNX Runtime) or "torch"."""
        return self.network.backend

    @property
    def device(self) -> str:
        return self.network.device

    @property
    def model(self):
        """The trained PyTorch network (what ships and exports); only with the torch backend."""
        if not isinstance(self.network, TorchNetwork):
            raise StereocalibError(
                "this calibrator runs ONNX Runtime and holds no PyTorch network; load it with backend='torch'"
            )
        return self.network.model

    # --- loading -------------------------------------------------------------------------------------------
    @classmethod
    def load(
        cls,
        path: str | os.PathLike | None = None,
        *,
        tta: bool = True,
        device: str = "cpu",
        backend: str | None = None,
    ) -> Calibrator:
        """The shipped model (``path`` None), a shipped-form folder (or one of its files) or a training checkpoint.

        ``device``: where the network runs ("cpu", "cuda", "cuda:1", ...; not "cpu" needs PyTorch). ``backend``:
        "onnx" (ONNX Runtime, the shipped folder's model.onnx), "torch", or None: the fastest available, i.e.
        ONNX Runtime on the CPU when the folder has model.onnx, else PyTorch (:data:`.network.BACKENDS`).
        """
        if backend not in (None, *BACKENDS):
            raise StereocalibError(f"backend {backend!r}: choose one of {', '.join(BACKENDS)}")
        if path is None:
            if not (SHIPPED_DIR / META).is_file():
                raise StereocalibError(NO_SHIPPED_MODEL)
            path = SHIPPED_DIR
        path = Path(path)
        if (path / META).is_file() or path.suffix.lower() in (".json", ".safetensors", ".onnx"):
            folder = path if path.is_dir() else path.parent
            if backend is None:
                usable = device == "cpu" and ((folder / ONNX_FILE).is_file() or not torch_installed())
                backend = "onnx" if usable else "torch"
            return cls._load_shipped(folder, tta, backend).to(device)
        if backend == "onnx":
            raise StereocalibError(f"{path}: a training checkpoint runs on PyTorch; use --backend torch")
        require_torch(f"{path}: a training checkpoint")
        from stereocalib.models.config import load_network

        model, config, info = load_network(path)
        return cls.from_model(model, config, None, str(path), tta, info).to(device)

    def to(self, device: str) -> Calibrator:
        """Run the network on ``device``; a device this machine lacks is a one-line error."""
        if isinstance(self.network, TorchNetwork):
            self.network.to(device)
        elif device != "cpu":
            raise StereocalibError(f"device {device!r}: the onnx backend runs on the CPU; use backend='torch'")
        return self

    @classmethod
    def _load_shipped(cls, folder: Path, tta: bool, backend: str) -> Calibrator:
        meta_path, weights_path = folder / META, folder / (ONNX_FILE if backend == "onnx" else WEIGHTS)
        if not meta_path.is_file():
            raise StereocalibError(
                f"{folder}: not a shipped model (no {META}); "
                "pass a training checkpoint or a folder written by `stereocalib export --ship`"
            )
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise StereocalibError(f"{meta_path}: unreadable ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != SHIPPED_FORMAT:
            raise StereocalibError(f"{meta_path}: not a stereocalib shipped-model file")
        if not isinstance(meta.get("model"), dict):
            raise StereocalibError(f"{meta_path}: no 'model' entry (the model config); re-export the model")
        config = ModelConfig.from_dict(meta["model"], f"{meta_path}: model")
        stats = ValidationStats.from_dict(meta["uncertainty"]) if meta.get("uncertainty") else None
        if backend == "onnx":
            targets = meta.get("target_statistics")
            if not isinstance(targets, dict) or not {"outputs", "mean", "std"} <= set(targets):
                raise StereocalibError(f"{meta_path}: no 'target_statistics' (outputs, mean, std); re-export the model")
            network = OnnxNetwork(weights_path, targets["outputs"], targets["mean"], targets["std"], config.input_size)
            return cls(network, config, stats, str(folder), tta, meta.get("source"))
        require_torch("the torch backend")
        if not weights_path.is_file():
            raise StereocalibError(f"{weights_path}: no such file; reinstall stereocalib or re-export the model")
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        from stereocalib.models.config import build

        model = build(config, pretrained=False)
        try:
            state = load_file(weights_path)
            model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
        except (SafetensorError, OSError, RuntimeError) as e:
            raise StereocalibError(f"{weights_path}: weights do not load into the config's network ({e})") from None
        return cls.from_model(model, config, stats, str(folder), tta, meta.get("source"))

    # --- the estimator -------------------------------------------------------------------------------------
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

    def network_input(self, rgb: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB (an already cropped window) -> (3, h', w') float32 in [0, 1] at the input size.

        The resize runs on the 8-bit image (:func:`stereocalib.core.images.resize_rgb`): tens of times faster on
        the CPU than on floats, and within 1/255 of the float resize the network was trained with.
        """
        return resize_rgb(rgb, self.input_size).transpose(2, 0, 1).astype(np.float32) / np.float32(255.0)

    def _decode(self, left: np.ndarray, right: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Network-size inputs (B, 3, h, w) of windows ``size`` (w, h) px -> estimates and mirror parts (B, k) in
        real units at that size, in :attr:`names` order."""
        B = left.shape[0]
        if self.tta:
            left, right = np.concatenate([left, right[..., ::-1]]), np.concatenate([right, left[..., ::-1]])
        real = self.network.decode(self.network(left, right))
        values, mirror = np.empty((B, len(self.names))), np.zeros((B, len(self.names)))
        for b in range(B):
            plain = self._at_size(real[b], size)
            back = StereoRig.from_dict(self._at_size(real[B + b], size)).mirrored(size[0]).to_dict() if self.tta else {}
            for i, name in enumerate(self.names):
                if name in back:  # rig fields; the disparity refers to another pixel in the mirrored pair
                    values[b, i] = (plain[name] + back[name]) / 2.0
                    mirror[b, i] = abs(plain[name] - back[name]) / 2.0
                else:
                    values[b, i] = plain[name]
        return values, mirror

    def _at_size(self, values: np.ndarray, size: tuple[int, int]) -> dict[str, float]:
        """Decoded outputs at the network's input size -> the reported parameters at window ``size`` (w, h)."""
        named = dict(zip(self.network.names, (float(v) for v in values)))
        out = StereoRig.from_dict(named).resized(self.input_size, size).to_dict()
        if "disparity" in named:
            out["disparity"] = named["disparity"] * size[0] / self.input_size[0]
        out.update({n: named[n] for n in POINT if n in named})  # metres: independent of the image size
        return out

    def _calibration(self, values: np.ndarray, mirror: np.ndarray, size: tuple[int, int], crop) -> Calibration:
        """One window's estimate (real units at the window) -> the whole image's Calibration with its sigmas."""
        x0, y0, w, h = crop
        estimate = dict(zip(self.names, (float(v) for v in values)))
        validation = {
            n: real_sigma(n, self.stats.sigma[n], estimate[n], (w, h)) if n in self.stats.sigma else math.nan
            for n in self.names
        }
        domain = {
            n: real_sigma(n, self.stats.domain[n], estimate[n], (w, h)) if n in self.stats.domain else 0.0
            for n in self.names
        }
        mirror_part = dict(zip(self.names, (float(m) for m in mirror)))
        sigma = {n: math.sqrt(validation[n] ** 2 + domain[n] ** 2 + mirror_part[n] ** 2) for n in self.names}
        return Calibration(
            rig=StereoRig.from_dict(estimate).cropped(-x0, -y0),
            sigma=sigma,
            image_size=size,
            disparity=estimate.get("disparity", math.nan),
            point=tuple(estimate.get(n, math.nan) for n in POINT),
            diagnostics={
                "model": self.source or "in memory",
                "crop": [x0, y0, w, h],
                "uncertainty_parts": {"validation": validation, "domain": domain, "mirror": mirror_part},
                "uncertainty_source": self.stats.source,
                "source": {n: "network" for n in self.names if n in RIG_FIELDS},
            },
        )

    def predict_batch(
        self, pairs: Sequence[tuple[Any, Any]], batch_size: int = BATCH_SIZE, *, bgr: bool = False
    ) -> list[Calibration]:
        """Calibrate many pairs (left, right), each as :meth:`predict` takes them, in batched forward passes;
        ``bgr``: numpy arrays are in OpenCV's BGR channel order.

        Pairs of one size share a pass; the result for a pair does not depend on what else is in the batch
        (eval-mode network) beyond float rounding.
        """
        images = []
        for i, (left, right) in enumerate(pairs):
            a, b = as_rgb(left, f"pair {i}: left image", bgr), as_rgb(right, f"pair {i}: right image", bgr)
            what = f"{left} and {right}" if isinstance(left, str | os.PathLike) else f"pair {i}: left and right images"
            check_pair(a, b, what)
            images.append((a, b))
        results: list[Calibration | None] = [None] * len(images)
        by_size: dict[tuple[int, int], list[int]] = {}
        for i, (a, _) in enumerate(images):
            by_size.setdefault((a.shape[1], a.shape[0]), []).append(i)
        for size, indices in by_size.items():
            x0, y0, w, h = crop = self.crop_box(size)
            for start in range(0, len(indices), batch_size):
                chunk = indices[start : start + batch_size]
                left = np.stack([self.network_input(images[i][0][y0 : y0 + h, x0 : x0 + w]) for i in chunk])
                right = np.stack([self.network_input(images[i][1][y0 : y0 + h, x0 : x0 + w]) for i in chunk])
                values, mirror = self._decode(left, right, (w, h))
                for j, i in enumerate(chunk):
                    results[i] = self._calibration(values[j], mirror[j], size, crop)
        return results

    def predict(
        self,
        left: Any,
        right: Any,
        refine: bool = False,
        known: Mapping[str, float] | None = None,
        *,
        square_pixels: bool = False,
        centred: bool = False,
        bgr: bool = False,
        doffs: float = 0.0,
    ) -> Calibration:
        """Calibrate one rectified pair: paths, PIL images, numpy (H, W, 3) uint8 or float [0, 1] arrays, or torch
        (3, H, W) tensors in [0, 1], of equal size.

        Returns a :class:`Calibration` at the images' own resolution (fields the network does not predict NaN).
        ``refine``: the estimate is the prior of :func:`stereocalib.refine.refine` (SGBM disparity and a RANSAC
        ground-plane fit for pitch, roll and height, fused by their uncertainties); ``diagnostics["refine"]``
        reports the fit, and its warnings (e.g. no ground in view: the network's pose is kept) join the result's.

        ``known``: parameters the caller knows (px, m, rad; ``height`` = tz; see :mod:`stereocalib.inference.known`).
        They come back exactly with sigma 0 and are the geometry's prior: known fx and v0 make pitch, roll and the
        height/baseline ratio observable from the ground plane, a known baseline fixes the height and vice versa.
        ``diagnostics["source"]`` says where each parameter came from (known, network, ground plane + network).
        ``square_pixels`` (fx = fy, one focal length from both of the network's estimates) and ``centred`` (the
        principal point at the image centre) constrain the estimate before the geometry uses it. ``bgr``: numpy
        arrays are in OpenCV's BGR order (as ``cv2.imread`` gives them).

        ``doffs`` [px]: the right camera's principal point sits ``doffs`` px right of the left one (Middlebury's
        ``doffs`` = cx1 - cx0; 0 for a rectified rig). The right image is shifted left by it before the network
        and the geometry (:func:`stereocalib.core.images.equalised_principal_points`), so depth = fx * baseline /
        disparity holds; a non-zero one is reported as ``diagnostics["doffs_px"]``.
        """
        from stereocalib.inference.checks import estimate_warnings, looks_swapped, pair_warnings, scene_checked

        known, implied = implied_known(check_known(known or {}))
        a, b = as_rgb(left, "left image", bgr), as_rgb(right, "right image", bgr)
        what = f"{left} and {right}" if isinstance(left, str | os.PathLike) else "left and right images"
        check_pair(a, b, what)
        b = equalised_principal_points(b, doffs)
        estimate = self.predict_batch([(a, b)])[0]
        if doffs:
            estimate = estimate.with_diagnostics(doffs_px=float(doffs))
        found, facts = pair_warnings(a, b)
        estimate = constrained(estimate, square_pixels, centred)
        found += known_warnings(estimate, known)
        estimate = with_known(estimate, known, implied)
        found += estimate_warnings(self, estimate)
        estimate, scene, scene_facts = scene_checked(a, b, estimate)  # not a road view: wider baseline, height
        estimate = estimate.replace(warnings=tuple(found + scene)).with_diagnostics(checks={**facts, **scene_facts})
        if not refine:
            return estimate
        if looks_swapped(facts):  # its disparities are not depths: the geometry would fit noise
            reason = "left and right look swapped: the pair's disparities are not depths"
            return estimate.with_diagnostics(refine={"used": False, "reason": reason})
        return with_known(refined(a, b, estimate), known, implied)

    # --- sequences -----------------------------------------------------------------------------------------
    def fuse(self, calibrations: Sequence[Calibration]) -> Calibration:
        """One calibration from per-frame estimates of one rig (same image size), weighted by their uncertainty."""
        names = [n for n in self.names if n in RIG_FIELDS]
        parts = [c.diagnostics["uncertainty_parts"] for c in calibrations]
        # The real-image (domain) part is the same bias in every frame of one rig: it does not average away, so it
        # is set aside, the rest is fused, and it is added back in full.
        domain = [p.get("domain", {}) for p in parts]
        values = [{n: getattr(c.rig, n) for n in names} for c in calibrations]
        sigmas = [
            {n: math.sqrt(max(c.sigma[n] ** 2 - d.get(n, 0.0) ** 2, 0.0)) for n in names}
            for c, d in zip(calibrations, domain)
        ]
        validation = [p["validation"] for p in parts]
        fused, sigma = fuse_frames(values, sigmas, validation, self.stats.correlation)
        for n in names:
            sigma[n] = math.hypot(sigma[n], float(np.mean([d.get(n, 0.0) for d in domain])))
        return Calibration(
            rig=StereoRig.from_dict(fused),
            sigma=sigma,
            image_size=calibrations[0].image_size,
            warnings=counted_warnings([c.warnings for c in calibrations]),
            diagnostics={
                "model": calibrations[0].diagnostics.get("model"),
                "source": dict(calibrations[0].diagnostics.get("source", {})),
                "frames": len(calibrations),
                "uncertainty_source": self.stats.source,
            },
        )

    def predict_sequence(
        self,
        pairs: Iterable,
        progress: bool = True,
        on_error: Callable[[str, str], None] | None = None,
        refine: bool = False,
        known: Mapping[str, float] | None = None,
        self_calibrate: bool = True,
        doffs: float = 0.0,
        **constraints: bool,
    ) -> tuple[Calibration, list[FrameEstimate]]:
        """Calibrate a sequence of pairs of one rig: (fused Calibration, one FrameEstimate per pair).

        ``pairs``: (name, left, right) tuples (as :func:`stereocalib.inference.sequence.match_pairs` gives) or
        (left, right). A pair that cannot be used (unreadable, mismatched, too small, another size than the first
        usable frame) is skipped and reported through ``on_error(name, message)``; if none is usable, a
        StereocalibError. The fused result's ``diagnostics["frames"]`` counts the frames used; the fusion is
        described in :mod:`stereocalib.inference.uncertainty`. ``self_calibrate``: the drive's own motion gives the
        intrinsics where it constrains them (:mod:`stereocalib.refine.selfcal`; ``diagnostics["self_calibration"]``,
        a warning for each it does not). ``refine``: the ground planes of the frames, fused, give pitch, roll and
        height (:func:`stereocalib.refine.refine_sequence`) with the final intrinsics. ``known`` and
        ``constraints`` (square_pixels, centred) and ``doffs`` (px, applied to every frame) as in :meth:`predict`.
        """
        from tqdm import tqdm

        from stereocalib.inference.checks import looks_swapped

        items = list(pairs)
        if not items:
            raise StereocalibError("the sequence has no frames")
        frames: list[FrameEstimate] = []
        size = None
        for index, item in enumerate(tqdm(items, disable=not progress, file=sys.stderr, unit="pair", desc="predict")):
            name, left, right = item if len(item) == 3 else (str(index), *item)
            try:  # the known values join the fused estimate, where they are checked against it once
                result = self.predict(left, right, doffs=doffs, **constraints)
                if size is None:
                    size = result.image_size
                elif result.image_size != size:
                    w, h = result.image_size
                    raise StereocalibError(
                        f"frame {name}: {w}x{h} px, but the sequence's first usable frame is "
                        f"{size[0]}x{size[1]} px (one rig, one image size)"
                    )
                frames.append(FrameEstimate(str(name), result))
            except StereocalibError as e:
                frames.append(FrameEstimate(str(name), None, str(e)))
                if on_error is not None:
                    on_error(str(name), str(e))
        good = [f.calibration for f in frames if f.calibration is not None]
        if not good:
            raise StereocalibError(
                f"none of the {len(frames)} frames of the sequence is usable (first problem: {frames[0].error})"
            )
        known, implied = implied_known(check_known(known or {}))
        fused = self.fuse(good)
        fused = with_known(fused.replace(warnings=fused.warnings + tuple(known_warnings(fused, known))), known, implied)
        usable = [item[-2:] for item, f in zip(items, frames) if f.calibration is not None]
        features = None
        if self_calibrate and len(usable) < self.MIN_SELF_CALIBRATION_FRAMES:
            warning = (
                f"self-calibration needs {self.MIN_SELF_CALIBRATION_FRAMES}+ frames, got {len(usable)}: the "
                "intrinsics come from the network"
            )
            fused = fused.replace(warnings=fused.warnings + (warning,))
        elif self_calibrate:
            features = sequence_features(usable, progress, doffs)
            fused = self_calibrated(fused, features, known, constraints.get("square_pixels", False), progress)
        swapped = sum(looks_swapped(c.diagnostics.get("checks", {})) for c in good)
        if refine and 2 * swapped > len(good):  # its disparities are not depths: the geometry would fit noise
            reason = f"left and right look swapped on {swapped} of {len(good)} frames: the disparities are not depths"
            fused = fused.with_diagnostics(refine={"used": False, "reason": reason})
        elif refine:  # with the disparity offset the drive measured, when it is clear (selfcal.DOFFS_REPORTED_PX)
            offset = fused.diagnostics.get("self_calibration", {}).get("disparity_offset_px", {})
            fused = sequence_refined(fused, usable, doffs + (offset["value"] if offset.get("significant") else 0.0))
        if doffs:
            fused = fused.with_diagnostics(doffs_px=float(doffs))
        return self._with_rectification_health(fused, usable, features, doffs), frames

    #: Frames a sequence needs before its motion is used for the intrinsics.
    MIN_SELF_CALIBRATION_FRAMES = 4

    #: Frames (evenly spaced) whose matches measure a sequence's rectification health.
    HEALTH_FRAMES = 50

    def _with_rectification_health(
        self, fused: Calibration, pairs: list, features: list | None, doffs: float = 0.0
    ) -> Calibration:
        """The fused result with ``diagnostics["rectification"]`` (the residual rotation between the cameras over
        the usable (left, right) ``pairs``) and its warning: from the self-calibration's SIFT ``features`` when
        there are some (:func:`stereocalib.inference.checks.rectification_from_offsets`), else from ORB matches
        of up to ``HEALTH_FRAMES`` evenly spaced frames (:func:`stereocalib.inference.checks.rectification_health`)."""
        from stereocalib.inference.checks import rectification_from_offsets, rectification_health

        rig = fused.rig
        if features is not None:
            w, h = fused.image_size
            report, found = rectification_from_offsets([(f.offsets, w, h) for f in features], rig.fx, rig.u0, rig.v0)
        else:
            step = max(1, len(pairs) // self.HEALTH_FRAMES)
            report, found = rectification_health(_images(pairs, step, doffs), rig.fx, rig.u0, rig.v0)
        report["matcher"] = "sift" if features is not None else "orb"
        return fused.replace(warnings=fused.warnings + tuple(found)).with_diagnostics(rectification=report)

    # --- validation statistics -----------------------------------------------------------------------------
    def measure(self, samples: Iterable[tuple[Any, Any, dict[str, float], Any]], progress: bool = False):
        """The error scale of this calibrator's estimates over validation pairs -> :class:`ValidationStats`.

        ``samples``: (left, right, truth {output: value in real units at the images' size}, episode) tuples; the
        pairs run through :meth:`predict_batch` exactly as a user's would.
        """
        from tqdm import tqdm

        errors, mirrors, absolute, episodes, first = [], [], [], [], None
        batch: list = []

        def flush() -> None:
            nonlocal first
            results = self.predict_batch([(a, b) for a, b, _, _ in batch])
            for (_, _, truth, episode), result in zip(batch, results):
                size = np.array(result.image_size, dtype=np.float64)
                value = result.values()
                row = [float(to_scale_free(n, value[n], size) - to_scale_free(n, truth[n], size)) for n in self.names]
                errors.append(row)
                mirrors.append([result.diagnostics["uncertainty_parts"]["mirror"][n] for n in self.names])
                absolute.append([abs(value[n] - truth[n]) for n in self.names])
                episodes.append(episode if episode is not None else f"pair {len(episodes)}")
                first = first or list(result.image_size)
            batch.clear()

        for sample in tqdm(samples, disable=not progress, file=sys.stderr, unit="pair", desc="measure"):
            batch.append(sample)
            if len(batch) == BATCH_SIZE:
                flush()
        if batch:
            flush()
        if not errors:
            raise StereocalibError("no validation pairs to measure the error scale on")
        sigma, correlation = measure(np.asarray(errors), episodes, self.names)
        mae = dict(zip(self.names, (float(x) for x in np.nanmean(np.asarray(absolute), 0))))
        mirror_mae = dict(zip(self.names, (float(x) for x in np.mean(np.asarray(mirrors), 0))))
        return ValidationStats(
            sigma, correlation, len(episodes), first, mae, mirror_mae, f"validation split ({len(episodes)} pairs)"
        )

    # --- export --------------------------------------------------------------------------------------------
    def export_onnx(self, path: str | os.PathLike, opset: int = 17) -> dict[str, Any]:
        """Write the network as ONNX (inputs ``left``, ``right`` at the input size -> raw output ``z``), atomically.

        The trained network is exported as it is (BatchNorm unfolded, :func:`compact_initialisers`), so every
        weight the shipped fp16 file holds is stored as the same fp16 number and cast to float32 when ONNX Runtime
        loads it: the file is about as large as model.safetensors. The batch axis is dynamic. The metadata key
        ``stereocalib`` holds JSON: input size, inputs, output names, target mean/std, :data:`DECODING` and, for a
        shipped folder, the sha256 of the model.safetensors it was written from. Returns that dict.
        """
        import hashlib

        import onnx
        import torch

        w, h = self.input_size
        example = torch.rand(2, 1, 3, h, w, generator=torch.Generator().manual_seed(0))
        buffer = io.BytesIO()
        axes = {name: {0: "batch"} for name in ("left", "right", "z")}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and tracer notes
            torch.onnx.export(
                self.model.eval(),
                (example[0], example[1]),
                buffer,
                input_names=["left", "right"],
                output_names=["z"],
                dynamic_axes=axes,
                opset_version=opset,
                dynamo=False,
                training=torch.onnx.TrainingMode.PRESERVE,  # eval mode, but no BatchNorm folded into new weights
            )
        proto = compact_initialisers(onnx.load_from_string(buffer.getvalue()))
        weights = Path(self.source) / WEIGHTS
        info = {
            "input_size": [w, h],
            "inputs": INPUTS,
            "outputs": list(self.network.names),
            "mean": self.network.mean.tolist(),
            "std": self.network.std.tolist(),
            "decoding": DECODING,
            "source": Path(self.source).name,  # no absolute path: the file is the same in every checkout
            "weights_sha256": hashlib.sha256(weights.read_bytes()).hexdigest() if weights.is_file() else None,
            "stereocalib": __version__,
        }
        onnx.helper.set_model_props(proto, {"stereocalib": json.dumps(info)})
        atomic_write_bytes(path, proto.SerializeToString())
        return info


def compact_initialisers(proto):
    """An ONNX model with every float32 initialiser that float16 holds exactly (the shipped fp16 parameters) stored
    as float16 and cast back by a ``Cast`` node: lossless, half the bytes. ONNX Runtime folds the casts at load."""
    from onnx import TensorProto, helper, numpy_helper

    graph = proto.graph
    kept, casts = [], []
    for init in graph.initializer:
        a = numpy_helper.to_array(init)
        if a.dtype == np.float32 and a.size > 1 and np.array_equal(a.astype(np.float16).astype(np.float32), a):
            half = numpy_helper.from_array(a.astype(np.float16), f"{init.name}.fp16")
            kept.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=TensorProto.FLOAT))
        else:
            kept.append(init)
    nodes = casts + list(graph.node)
    del graph.initializer[:], graph.node[:]
    graph.initializer.extend(kept)
    graph.node.extend(nodes)
    return proto
