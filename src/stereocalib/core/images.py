"""Reading user images for calibration: any format Pillow reads, converted to RGB, with one-line errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from stereocalib.errors import StereocalibError

#: Smallest usable image side (px): below this a stereo pair holds too little to calibrate from.
MIN_SIDE = 32


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB; grayscale, palette, 16-bit and RGBA are converted."""
    path = Path(path)
    if not path.exists():
        raise StereocalibError(f"{path}: no such file")
    if path.is_dir():
        raise StereocalibError(f"{path}: is a folder, expected an image file")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float64)
                im = Image.fromarray(np.clip(arr / max(arr.max(), 1.0) * 255.0, 0, 255).astype(np.uint8))
            rgb = im.convert("RGB")
    except UnidentifiedImageError:
        raise StereocalibError(f"{path}: not an image Pillow can read (PNG, JPEG, TIFF, BMP, ...)") from None
    except (OSError, ValueError) as e:
        raise StereocalibError(f"{path}: cannot read image ({e})") from None
    return np.asarray(rgb, dtype=np.uint8)


def read_pair(left: str | os.PathLike, right: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a rectified stereo pair; both must exist, decode, have equal sizes and be at least MIN_SIDE px."""
    a, b = read_rgb(left), read_rgb(right)
    check_pair(a, b, f"{left} and {right}")
    return a, b


def check_pair(left: np.ndarray, right: np.ndarray, what: str = "left and right images") -> None:
    """Raise if the two (H, W, 3) images differ in size or are too small to use."""
    if left.shape != right.shape:
        raise StereocalibError(
            f"{what} differ in size ({left.shape[1]}x{left.shape[0]} vs {right.shape[1]}x{right.shape[0]}); "
            "a rectified pair has equal sizes"
        )
    h, w = left.shape[:2]
    if min(h, w) < MIN_SIDE:
        raise StereocalibError(f"{what}: image of {w}x{h} px is too small (need at least {MIN_SIDE} px a side)")
