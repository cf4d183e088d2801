"""Images in one place: decoding files and arrays to 8-bit RGB, and the resize every network input goes through.

Decoding rule (the same for user images, dataset images and synthetic renders): any format Pillow reads, turned
upright by its EXIF orientation;
grey, palette and RGBA are converted to RGB; 16-bit images map their full range 0..65535 onto 0..255
(p / 257, rounded). The network-input resize is bilinear with antialiasing (``F.interpolate(antialias=True,
align_corners=False)``), so pixel centres stay at integer coordinates (docs/design.md section 1).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

from stereocalib.errors import StereocalibError

#: Smallest usable image side (px): below this a stereo pair holds too little to calibrate from.
MIN_SIDE = 32
#: Largest image accepted (px a side, and pixels): a guard against decompression bombs and typos, far above any
#: camera's resolution.
MAX_SIDE = 16384
MAX_PIXELS = 120_000_000
#: Pillow modes of 16- and 32-bit single-channel images.
DEEP_MODES = ("I;16", "I;16B", "I;16L", "I")


def decode(image: Image.Image) -> np.ndarray:
    """A loaded Pillow image -> (H, W, 3) uint8 RGB by the module's decoding rule."""
    if image.mode in DEEP_MODES:
        deep = np.clip(np.asarray(image, dtype=np.float64), 0, 65535)
        image = Image.fromarray(np.round(deep / 257.0).astype(np.uint8))
    return np.asarray(image.convert("RGB"), dtype=np.uint8)


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB; a missing, foreign or broken file is a one-line error."""
    path = Path(path)
    if not path.exists():
        raise StereocalibError(f"{path}: no such file")
    if path.is_dir():
        raise StereocalibError(f"{path}: is a folder, expected an image file")
    try:
        with Image.open(path) as im:
            check_size(im.size, str(path))
            if im.format == "JPEG" and not _jpeg_complete(path):
                raise StereocalibError(f"{path}: truncated JPEG (no end-of-image marker); re-copy or re-export it")
            im.load()
            return decode(ImageOps.exif_transpose(im))  # as a viewer shows it: the EXIF orientation applied
    except Image.DecompressionBombError:
        raise StereocalibError(f"{path}: image too large to decode safely (over {MAX_PIXELS:,} pixels)") from None
    except UnidentifiedImageError:
        raise StereocalibError(f"{path}: cannot read: not an image Pillow knows (PNG, JPEG, TIFF, BMP, ...)") from None
    except (OSError, ValueError) as e:
        raise StereocalibError(f"{path}: cannot read image ({e})") from None


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(W, H) [px] of an image file as :func:`read_rgb` would return it (EXIF orientation applied), from its
    header alone; a missing or unreadable file is a one-line error."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            width, height = im.size
            turned = im.getexif().get(0x0112, 1) in (5, 6, 7, 8)  # EXIF orientations that swap the axes
    except FileNotFoundError:
        raise StereocalibError(f"{path}: no such file") from None
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise StereocalibError(f"{path}: cannot read image ({e})") from None
    return (height, width) if turned else (width, height)


def check_size(size: tuple[int, int], what: str) -> None:
    """Raise if an image of ``size`` (W, H) px is larger than :data:`MAX_SIDE` a side or :data:`MAX_PIXELS`."""
    w, h = size
    if max(w, h) > MAX_SIDE or w * h > MAX_PIXELS:
        raise StereocalibError(
            f"{what}: image of {w}x{h} px is too large (at most {MAX_SIDE} px a side and {MAX_PIXELS:,} pixels); "
            "downscale it first (the calibration scales back exactly)"
        )


def _jpeg_complete(path: Path) -> bool:
    """Whether a JPEG file ends with its end-of-image marker FF D9 (allowing trailing padding bytes)."""
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - 64))
        return b"\xff\xd9" in fh.read()


def as_rgb(image: Any, what: str, bgr: bool = False) -> np.ndarray:
    """A path, PIL image, numpy array (H, W[, 1|3|4], uint8 or float in [0, 1]; ``bgr``: in OpenCV's BGR order) or
    torch tensor (3, H, W) in [0, 1] -> (H, W, 3) uint8 RGB. Floats are rounded to the nearest 8-bit level."""
    if isinstance(image, str | os.PathLike):
        return read_rgb(image)
    if isinstance(image, Image.Image):
        return decode(image)
    if type(image).__module__.startswith("torch"):
        image = image.detach().cpu().numpy()
        image = image.transpose(1, 2, 0) if image.ndim == 3 and image.shape[0] in (1, 3, 4) else image
    if not isinstance(image, np.ndarray):
        raise StereocalibError(
            f"{what}: expected a file path, a PIL image or a numpy array, got {type(image).__name__}"
        )
    a = image[..., None] if image.ndim == 2 else image
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise StereocalibError(f"{what}: array of shape {image.shape} is not an image (expected H x W x 3)")
    a = np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a[..., :3]
    if bgr:
        a = a[..., ::-1]
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if np.issubdtype(a.dtype, np.floating) and np.isfinite(a).all() and a.min() >= 0.0 and a.max() <= 1.0:
        return np.round(a * 255.0).astype(np.uint8)
    raise StereocalibError(f"{what}: array of {a.dtype} must be uint8 or float in [0, 1]")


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
    check_size((w, h), what)
    if min(h, w) < MIN_SIDE:
        raise StereocalibError(f"{what}: image of {w}x{h} px is too small (need at least {MIN_SIDE} px a side)")


def equalised_principal_points(right: np.ndarray, doffs: float) -> np.ndarray:
    """The right image of a pair whose right principal point sits ``doffs`` px right of the left one (Middlebury's
    ``doffs`` = cx1 - cx0), shifted left by ``doffs`` px so both principal points coincide: every disparity
    becomes d + doffs and depth = fx * baseline / disparity holds (docs/design.md section 1.5).

    ``right``: (H, W, 3) uint8 RGB; sub-pixel bilinear shift, border replicated; ``doffs == 0`` returns it as is.
    A non-finite doffs, or one not smaller than the width, is a one-line StereocalibError.
    """
    doffs = float(doffs)
    if doffs == 0.0:
        return right
    width = right.shape[1]
    if not math.isfinite(doffs) or abs(doffs) >= width:
        raise StereocalibError(
            f"doffs={doffs:g} px: the right camera's principal-point offset must be finite and smaller than the "
            f"image width ({width} px)"
        )
    import cv2

    shift = np.array([[1.0, 0.0, -doffs], [0.0, 1.0, 0.0]])  # dst(u, v) = src(u + doffs, v)
    size = (width, right.shape[0])
    out = cv2.warpAffine(
        np.ascontiguousarray(right), shift, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return out.reshape(right.shape)


#: Sub-pixel steps per pixel of 16-bit disparity PNGs (KITTI, Cityscapes and our synthetic datasets alike).
DISPARITY_STEPS = 256.0


def decode_disparity(p: np.ndarray, offset: float) -> np.ndarray:
    """16-bit disparity PNG values -> disparity in px (float32): d = (p - offset) / 256, NaN where p = 0.

    ``offset`` is 0 for KITTI and 1 for the Cityscapes encoding (Cityscapes, Tsinghua-Daimler, our datasets).
    """
    p = np.asarray(p).astype(np.float32)
    return np.where(p > 0, (p - np.float32(offset)) / np.float32(DISPARITY_STEPS), np.float32(np.nan)).astype(
        np.float32
    )


def resize_rgb(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (size[1], size[0], 3) uint8, the network-input resize without PyTorch: Pillow's
    bilinear filter with its support widened when shrinking, the antialiasing :func:`resize` does (equal to it on
    uint8 images but for rare one-level rounding differences; tested)."""
    if rgb.shape[1] == size[0] and rgb.shape[0] == size[1]:
        return rgb
    image = Image.fromarray(np.ascontiguousarray(rgb))
    return np.asarray(image.resize(tuple(size), Image.Resampling.BILINEAR, reducing_gap=None))


def resize(image, size: tuple[int, int]):
    """A torch image (..., C, H, W) -> (..., C, size[1], size[0]) (bilinear, antialiased); uint8 stays uint8.
    Training's resize of float batches; inference uses :func:`resize_rgb`."""
    import torch.nn.functional as F

    if image.shape[-1] == size[0] and image.shape[-2] == size[1]:
        return image
    batch = image.reshape(-1, *image.shape[-3:])
    out = F.interpolate(batch, size=(size[1], size[0]), mode="bilinear", antialias=True, align_corners=False)
    return out.reshape(*image.shape[:-2], size[1], size[0])
