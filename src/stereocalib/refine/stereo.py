"""Dense disparity of a rectified pair with OpenCV StereoSGBM, left-right checked; invalid pixels are NaN.

Disparity d [px] is the left image's: the left pixel (u, v) matches the right pixel (u - d, v). Parameters are
scaled to the image: numDisparities from a disparity-range guess (or the prior fx * baseline / min_depth),
blockSize from the width, P1/P2 = 8/32 * channels * blockSize^2. Small images are matched 2x upsampled and
the disparity is mapped back to the caller's pixels (pixel centres at integer coordinates, so the 2x2 block
of upsampled pixels 2u, 2u + 1 is centred on the original pixel u). The left-right consistency check matches
the mirrored pair (mirrored right image as left) to get the right image's disparity.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stereocalib.core.camera import StereoRig

#: Images narrower than this are matched 2x upsampled when ``upsample`` is None (px).
UPSAMPLE_BELOW_WIDTH = 640


def as_uint8(image) -> np.ndarray:
    """An image as uint8 HxW or HxWx3: accepts uint8 arrays, float arrays in [0, 1] and torch (C, H, W)."""
    if hasattr(image, "detach"):  # torch tensor in the sample-dict layout (C, H, W), float in [0, 1]
        image = image.detach().cpu().numpy()
        if image.ndim == 3:
            image = np.moveaxis(image, 0, -1)
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[-1] == 1:
        image = image[..., 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[-1] != 3):
        raise ValueError(f"expected an HxW or HxWx3 image, got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.clip(np.rint(np.nan_to_num(image.astype(np.float64)) * 255.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(image)


def max_disparity_from_rig(rig: StereoRig, min_depth: float = 3.0) -> float:
    """Largest disparity expected in the scene: fx * baseline / min_depth (px; min_depth in m)."""
    return rig.fx * rig.baseline / min_depth


def block_size_for(width: int) -> int:
    """SGBM block size for a matching width (px): odd, about width / 160, within [3, 9]."""
    b = int(round(width / 160.0))
    b = b if b % 2 == 1 else b + 1
    return int(min(9, max(3, b)))


def num_disparities_for(max_disparity: float, width: int) -> int:
    """numDisparities: max_disparity rounded up to a multiple of 16, at least 16, below the image width."""
    n = 16 * max(1, math.ceil(max_disparity / 16.0))
    return int(min(n, 16 * max(1, (width - 1) // 32)))


def _sgbm(left: np.ndarray, right: np.ndarray, num_disparities: int, block_size: int) -> np.ndarray:
    channels = 1 if left.ndim == 2 else left.shape[-1]
    area = block_size * block_size
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disparities,
        blockSize=block_size,
        P1=8 * channels * area,
        P2=32 * channels * area,
        disp12MaxDiff=-1,  # our own left-right check below
        preFilterCap=31,
        uniquenessRatio=10,
        speckleWindowSize=max(50, left.shape[0] * left.shape[1] // 2000),
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = matcher.compute(left, right).astype(np.float32) / 16.0
    return np.where(raw > 0, raw, np.nan).astype(np.float32)


def left_right_check(disp_left: np.ndarray, disp_right: np.ndarray, tolerance: float = 1.0) -> np.ndarray:
    """NaN out left disparities whose right-image match (u - d) disagrees by more than ``tolerance`` px."""
    H, W = disp_left.shape
    u = np.arange(W, dtype=np.float32)[None, :]
    ur = np.rint(u - np.nan_to_num(disp_left, nan=-1e6)).astype(np.int64)
    inside = (ur >= 0) & (ur < W) & np.isfinite(disp_left)
    rows = np.broadcast_to(np.arange(H)[:, None], (H, W))
    back = np.full_like(disp_left, np.nan)
    back[inside] = disp_right[rows[inside], ur[inside]]
    ok = inside & (np.abs(back - disp_left) <= tolerance)
    return np.where(ok, disp_left, np.nan).astype(np.float32)


def _texture_mask(image: np.ndarray, block_size: int, min_texture: float) -> np.ndarray:
    """Pixels whose grey-level standard deviation over a block exceeds ``min_texture`` (grey levels)."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    g = grey.astype(np.float32)
    k = (block_size, block_size)
    mean = cv2.blur(g, k)
    var = cv2.blur(g * g, k) - mean * mean
    return np.sqrt(np.maximum(var, 0.0)) > min_texture


def _downsample_disparity(disp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """2x-upsampled disparity -> the original pixels: mean of each 2x2 block's valid values, halved."""
    H, W = shape
    blocks = disp[: 2 * H, : 2 * W].reshape(H, 2, W, 2)
    count = np.isfinite(blocks).sum(axis=(1, 3))
    total = np.nansum(blocks, axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count
    return np.where(count >= 2, 0.5 * mean, np.nan).astype(np.float32)


def compute_disparity(
    left,
    right,
    *,
    max_disparity: float | None = None,
    block_size: int | None = None,
    upsample: bool | None = None,
    lr_check: bool = True,
    lr_tolerance: float = 1.0,
    min_texture: float = 2.0,
) -> np.ndarray:
    """Dense left disparity (px, float32 HxW, NaN where invalid) of a rectified pair.

    max_disparity: the largest disparity to search, in the caller's pixels (default a quarter of the width;
    see :func:`max_disparity_from_rig`). upsample: match at 2x (default when narrower than 640 px).
    lr_tolerance: allowed left-right disagreement in matching pixels. min_texture: pixels whose local grey
    standard deviation is at most this (grey levels, 0-255) are invalid, so flat regions give no matches.
    """
    left, right = as_uint8(left), as_uint8(right)
    if left.shape != right.shape:
        raise ValueError(f"left and right images differ in shape: {left.shape} vs {right.shape}")
    H, W = left.shape[:2]
    if upsample is None:
        upsample = W < UPSAMPLE_BELOW_WIDTH
    scale = 2 if upsample else 1
    if scale == 2:
        left_m = cv2.resize(left, (2 * W, 2 * H), interpolation=cv2.INTER_CUBIC)
        right_m = cv2.resize(right, (2 * W, 2 * H), interpolation=cv2.INTER_CUBIC)
    else:
        left_m, right_m = left, right
    Wm = left_m.shape[1]
    block = block_size or block_size_for(Wm)
    if max_disparity is None:
        max_disparity = W / 4.0
    num = num_disparities_for(max_disparity * scale, Wm)
    if Wm <= num + block:  # too narrow to search any disparity range
        return np.full((H, W), np.nan, dtype=np.float32)

    disp = _sgbm(left_m, right_m, num, block)
    if lr_check:
        disp_right = _sgbm(right_m[:, ::-1].copy(), left_m[:, ::-1].copy(), num, block)[:, ::-1]
        disp = left_right_check(disp, disp_right, lr_tolerance)
    if scale == 2:
        disp = _downsample_disparity(disp, (H, W))
    textured = _texture_mask(left, max(3, block // scale | 1), min_texture)
    return np.where(textured, disp, np.nan).astype(np.float32)
