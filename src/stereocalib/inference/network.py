"""The network a :class:`~stereocalib.inference.calibrator.Calibrator` runs, behind one interface (docs/design.md
section 5.6): ONNX Runtime on the shipped ``model.onnx`` (the core install, no PyTorch) or PyTorch on the trained
state (the ``[torch]`` extra: training checkpoints, GPUs).

Both take the pair as float32 (B, 3, h, w) RGB in [0, 1] at the model's input size and return the standardised
outputs z (B, n) as a numpy array; :meth:`Network.decode` turns them into real units. Neither decides anything
else: crop, resize, mirror pass and uncertainty are the calibrator's, the same for both.
"""

from __future__ import annotations

import importlib.util
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stereocalib.core.scale_free import decode
from stereocalib.errors import StereocalibError

#: Backends, in the order ``backend=None`` tries them: ONNX Runtime first, since it runs the shipped network about
#: 3x faster than PyTorch on this project's CPU (bench/install_light.py, bench/results/install_light/).
BACKENDS = ("onnx", "torch")
#: The shipped network as ONNX, beside model.json and model.safetensors.
ONNX_FILE = "model.onnx"
#: Oldest ONNX Runtime accepted, as in pyproject.toml (the file is opset 17; older runtimes are not tested).
MIN_ONNXRUNTIME = (1, 16)
#: ONNX Runtime threads per session: one pair (and its mirror) is a small batch, and on this project's 2-core machine
#: one thread starts a session sooner and runs a pair faster than two (bench/install_light.py).
ONNX_THREADS = 1
INSTALL_TORCH = "pip install 'stereocalib[torch]'"
INSTALL_ONNXRUNTIME = f"pip install 'onnxruntime>={MIN_ONNXRUNTIME[0]}.{MIN_ONNXRUNTIME[1]}'"


def torch_installed() -> bool:
    """Whether PyTorch can be imported here (without importing it: that takes seconds)."""
    try:
        return importlib.util.find_spec("torch") is not None
    except (ImportError, ValueError):  # an import hook that refuses it, a half-removed install
        return False


def require_torch(what: str) -> None:
    """Raise a one-line StereocalibError naming the install when ``what`` needs PyTorch and it is missing."""
    if not torch_installed():
        raise StereocalibError(f"{what} needs PyTorch, which is not installed here: {INSTALL_TORCH}")


class Network(ABC):
    """Standardised outputs ``names`` (n) with the training labels' ``mean`` and ``std`` (n,) of a network with
    input size ``input_size`` (w, h) px; the backends implement :meth:`__call__`."""

    backend = ""

    def __init__(self, names: Sequence[str], mean: Any, std: Any, input_size: Sequence[int]) -> None:
        self.names = tuple(names)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.asarray(std, dtype=np.float64)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.device = "cpu"

    @abstractmethod
    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(B, 3, h, w) float32 pairs -> standardised outputs z (B, n) float32."""

    def index(self, name: str) -> int:
        return self.names.index(name)

    def decode(self, z: np.ndarray) -> np.ndarray:
        """Standardised outputs (B, n) -> real units (B, n) float64 (px, m, rad) at the network's input size."""
        size = np.broadcast_to(np.asarray(self.input_size, dtype=np.float64), (len(z), 2))
        return decode(self.names, np.asarray(z, dtype=np.float64), self.mean, self.std, size)


class OnnxNetwork(Network):
    """The network as an ONNX file run by ONNX Runtime on the CPU (inputs ``left``, ``right``; output ``z``)."""

    backend = "onnx"

    def __init__(self, path: str | os.PathLike, names, mean, std, input_size) -> None:
        super().__init__(names, mean, std, input_size)
        self.path = Path(path)
        self.session = onnx_session(self.path)

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        feed = {"left": np.ascontiguousarray(left, np.float32), "right": np.ascontiguousarray(right, np.float32)}
        return self.session.run(["z"], feed)[0]


def onnx_session(path: Path, threads: int = ONNX_THREADS, prepack: bool = False):
    """An ONNX Runtime CPU session of ``path`` on ``threads`` threads (``prepack``: ONNX Runtime's Gemm weight
    prepacking, off by default); a missing runtime, an old one, a missing or unreadable file: one line naming the
    fix."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise StereocalibError(
            f"ONNX Runtime is not installed here: {INSTALL_ONNXRUNTIME} (or {INSTALL_TORCH} and --backend torch)"
        ) from None
    version = tuple(int(p) for p in ort.__version__.split(".")[:2] if p.isdigit())
    if version < MIN_ONNXRUNTIME:
        raise StereocalibError(f"ONNX Runtime {ort.__version__} is too old for {path.name}: {INSTALL_ONNXRUNTIME}")
    if not path.is_file():
        raise StereocalibError(
            f"{path}: no such ONNX file; reinstall stereocalib, or write it with `stereocalib export --onnx {path}` "
            f"({INSTALL_TORCH}), or use --backend torch"
        )
    options = ort.SessionOptions()
    options.log_severity_level = 3  # errors only: no notes on stderr
    options.intra_op_num_threads = threads
    if not prepack:  # starts no slower, a pair runs no slower (bench/install_light.py: 9.9 against 11.8 ms)
        options.add_session_config_entry("session.disable_prepacking", "1")
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as e:  # ONNX Runtime raises its own exception types for every kind of bad file
        detail = " ".join(str(e).split())[:160]
        raise StereocalibError(
            f"{path}: not a readable ONNX model ({detail}); reinstall stereocalib or rewrite it with "
            f"`stereocalib export --onnx {path}`"
        ) from None


class TorchNetwork(Network):
    """The trained PyTorch network (``model``, kept unchanged: what ships and exports) and the inference copy that
    runs (:func:`stereocalib.models.networks.inference_copy`), on ``device``."""

    backend = "torch"

    def __init__(self, model, input_size) -> None:
        from stereocalib.models.networks import inference_copy

        codec = model.codec
        super().__init__(codec.names, codec.mean.double().cpu().numpy(), codec.std.double().cpu().numpy(), input_size)
        self.model = model.eval()
        # The copy is made here: changing ``model``'s weights afterwards does not reach it.
        self.inference_model = inference_copy(self.model)

    def to(self, device: str) -> TorchNetwork:
        """Run on ``device`` ("cpu", "cuda", "cuda:1", ...); a device this machine lacks is a one-line error."""
        import torch

        try:
            target = torch.device(device)
            if target.type == "cuda" and not torch.cuda.is_available():
                raise StereocalibError(f"device {device!r}: no CUDA GPU is visible here; use device='cpu'")
            self.model.to(target)
            self.inference_model.to(target)
        except (RuntimeError, ValueError) as e:
            raise StereocalibError(f"device {device!r}: {' '.join(str(e).split())}") from None
        self.device = str(target)
        return self

    def __call__(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            pair = (torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device) for x in (left, right))
            return self.inference_model(*pair).float().cpu().numpy()
