"""View synthesis: the right view of a rectified pair from the left image and its disparity.

The paper's real-data protocol needs a right image for datasets that publish one view plus a disparity map;
the authors subtracted pixels. Here the left image is forward-warped properly:

- Geometry: a left pixel (u, v) with disparity d [px] lands at (u - d, v) in the right image (rectified rig, right
  camera at y_cam = -baseline; docs/design.md section 1).
- Sub-pixel splatting: each image row is a 1-D mesh. Neighbouring left pixels u, u + 1 whose disparities differ by
  less than ``max_jump`` px are one surface; the segment between their targets u - d(u) and u + 1 - d(u + 1) is
  rasterised at every integer right column it covers, colour and disparity interpolated linearly. A constant
  disparity therefore gives exactly the linearly interpolated shift, and slanted surfaces leave no cracks. A valid
  pixel with no connected neighbour is splatted at the rounded column.
- Z-buffer: where several surfaces reach one right pixel, the nearer one (larger disparity) wins.
- Hole filling: right pixels nobody reached (disocclusions, the right border, invalid disparity) take the colour of
  the nearest reached pixel in the same row on the background side, i.e. of the two row neighbours the one with the
  smaller disparity (a border hole has one neighbour). Rows with no reached pixel copy the nearest filled row.

Not differentiable: torch inputs are computed through numpy and returned as tensors.
"""

from __future__ import annotations

import numpy as np
import torch

from stereocalib.errors import StereocalibError

#: Neighbouring pixels whose disparities differ by at least this many px are not one surface.
MAX_JUMP = 1.0


def _as_hwc(image: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    """(H, W, C) float64 view of an (H, W), (H, W, C) or (C, H, W) image, and the layout it came in."""
    if image.shape == shape:
        return image[..., None].astype(np.float64), "hw"
    if image.ndim == 3 and image.shape[:2] == shape:
        return image.astype(np.float64), "hwc"
    if image.ndim == 3 and image.shape[1:] == shape:
        return np.moveaxis(image, 0, -1).astype(np.float64), "chw"
    raise StereocalibError(f"synthesize_right: image of shape {tuple(image.shape)} does not match disparity {shape}")


def _splat(colour: np.ndarray, disp: np.ndarray, max_jump: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward-warp with z-buffer: (right colour (H, W, C), right disparity (H, W), reached mask (H, W))."""
    H, W, C = colour.shape
    valid = np.isfinite(disp) & (disp > 0)
    d = np.where(valid, disp, 0.0)
    rows, xs, ds, cs = [], [], [], []

    # Connected segments (u, u + 1) of one surface, rasterised at the (at most two) integer columns they cover.
    linked = valid[:, :-1] & valid[:, 1:] & (np.abs(d[:, 1:] - d[:, :-1]) < max_jump)
    r, u = np.nonzero(linked)
    a = u - d[r, u]
    b = u + 1 - d[r, u + 1]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    first = np.ceil(lo)
    span = np.where(b != a, b - a, 1.0)
    for x in (first, first + 1):
        ok = x <= hi
        t = ((x - a) / span)[ok]
        rr, uu = r[ok], u[ok]
        rows.append(rr)
        xs.append(x[ok])
        ds.append((1 - t) * d[rr, uu] + t * d[rr, uu + 1])
        cs.append((1 - t)[:, None] * colour[rr, uu] + t[:, None] * colour[rr, uu + 1])

    # Isolated valid pixels (no connected neighbour on either side): rounded splat.
    has_link = np.zeros_like(valid)
    has_link[:, :-1] |= linked
    has_link[:, 1:] |= linked
    r, u = np.nonzero(valid & ~has_link)
    rows.append(r)
    xs.append(np.round(u - d[r, u]))
    ds.append(d[r, u])
    cs.append(colour[r, u])

    row = np.concatenate(rows)
    x = np.concatenate(xs)
    dd = np.concatenate(ds)
    cc = np.concatenate(cs).reshape(-1, C)
    inside = (x >= 0) & (x <= W - 1)
    key = row[inside] * W + x[inside].astype(np.int64)
    dd, cc = dd[inside], cc[inside]
    # Z-buffer: sort by target pixel, then nearest first (largest disparity); keep the first of each pixel.
    order = np.lexsort((-dd, key))
    key, dd, cc = key[order], dd[order], cc[order]
    keep = np.ones(len(key), dtype=bool)
    keep[1:] = key[1:] != key[:-1]
    out_c = np.zeros((H * W, C))
    out_d = np.zeros(H * W)
    reached = np.zeros(H * W, dtype=bool)
    out_c[key[keep]] = cc[keep]
    out_d[key[keep]] = dd[keep]
    reached[key[keep]] = True
    return out_c.reshape(H, W, C), out_d.reshape(H, W), reached.reshape(H, W)


def _nearest_index(mask: np.ndarray, reverse: bool) -> np.ndarray:
    """Per row, the column of the nearest True at or left of each pixel (or right of it if ``reverse``); -1 none."""
    H, W = mask.shape
    cols = np.broadcast_to(np.arange(W), (H, W))
    if reverse:
        idx = np.where(mask[:, ::-1], cols, -1)
        idx = np.maximum.accumulate(idx, axis=1)
        return np.where(idx >= 0, W - 1 - idx, -1)[:, ::-1]
    return np.maximum.accumulate(np.where(mask, cols, -1), axis=1)


def _fill_holes(colour: np.ndarray, disp: np.ndarray, reached: np.ndarray) -> np.ndarray:
    """Fill unreached pixels from the background-side row neighbour; empty rows copy the nearest filled row."""
    H, W, _ = colour.shape
    left = _nearest_index(reached, reverse=False)
    right = _nearest_index(reached, reverse=True)
    r = np.broadcast_to(np.arange(H)[:, None], (H, W))
    d_left = np.where(left >= 0, disp[r, np.maximum(left, 0)], np.inf)
    d_right = np.where(right >= 0, disp[r, np.maximum(right, 0)], np.inf)
    source = np.where(d_left <= d_right, left, right)
    filled = colour.copy()
    holes = ~reached & (source >= 0)
    filled[holes] = colour[r[holes], source[holes]]
    row_ok = reached.any(axis=1)
    if not row_ok.all() and row_ok.any():
        above = _nearest_index(row_ok[None, :], reverse=False)[0]
        below = _nearest_index(row_ok[None, :], reverse=True)[0]
        rows = np.arange(H)
        dist_above = np.where(above >= 0, rows - above, H)
        dist_below = np.where(below >= 0, below - rows, H)
        filled = filled[np.where(dist_above <= dist_below, above, below)]
    return filled


def synthesize_right(
    left: np.ndarray | torch.Tensor, disparity: np.ndarray | torch.Tensor, max_jump: float = MAX_JUMP
) -> tuple[np.ndarray | torch.Tensor, np.ndarray | torch.Tensor]:
    """The right view of a rectified pair: ``left`` forward-warped by ``disparity``, holes filled.

    ``left``: image (H, W, C), (C, H, W) or (H, W), numpy or torch, any dtype (uint8 results are rounded).
    ``disparity``: (H, W) in px of the left image; NaN, 0 or negative = invalid (not warped).
    Returns ``(right, valid_mask)`` in the input's type, layout and dtype: ``valid_mask`` (H, W, bool) is True where
    a left pixel landed, False where the value was hole-filled. With no valid disparity at all the right view is a
    copy of the left and the mask is all False.
    """
    is_torch = isinstance(left, torch.Tensor)
    device, dtype = (left.device, left.dtype) if is_torch else (None, left.dtype)
    image = left.detach().cpu().numpy() if is_torch else np.asarray(left)
    disp = disparity.detach().cpu().numpy() if isinstance(disparity, torch.Tensor) else np.asarray(disparity)
    disp = disp.astype(np.float64)
    if disp.ndim != 2:
        raise StereocalibError(f"synthesize_right: disparity must be (H, W), got shape {tuple(disp.shape)}")
    colour, layout = _as_hwc(image, disp.shape)

    warped, warped_d, reached = _splat(colour, disp, max_jump)
    right = _fill_holes(warped, warped_d, reached) if reached.any() else colour.copy()

    if np.issubdtype(image.dtype, np.integer):
        info = np.iinfo(image.dtype)
        right = np.clip(np.round(right), info.min, info.max)
    right = right.astype(image.dtype)
    right = {"hw": right[..., 0], "hwc": right, "chw": np.moveaxis(right, -1, 0)}[layout]
    right = np.ascontiguousarray(right)
    if is_torch:
        return torch.from_numpy(right).to(device=device, dtype=dtype), torch.from_numpy(reached).to(device)
    return right, reached
