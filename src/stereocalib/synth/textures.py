"""Procedural textures: albedo (linear RGB) of every material at world points, anchored to the world.

Textures depend only on the world point, the face normal and the primitive's parameters, never on the
camera, so the left and right views of a point get the same albedo (what makes the rendered pair exact).
Noise is value noise over a fixed periodic lattice of random numbers (a table lookup: cheap, and the same
bits on every machine).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from stereocalib.synth.world import (
    BUILDING,
    CAR_BODY,
    CAR_CABIN,
    FOLIAGE,
    GROUND,
    PAINTED,
    SIDEWALK,
    TRUNK,
    Layout,
    TownStyle,
)

_N = 256
#: The noise lattice: fixed random values on a periodic 256 x 256 grid (the same on every machine), stored
#: with its first row and column repeated at the end so that a cell's four corners are idx, +1, +257, +258.
_GRID = np.random.default_rng(20240611).random((_N, _N))
_LATTICE = torch.as_tensor(np.pad(_GRID, ((0, 1), (0, 1)), mode="wrap").reshape(-1), dtype=torch.float32)


def _index(ix: Tensor, iy: Tensor, seed: int) -> Tensor:
    return ((iy + 59 * seed) & (_N - 1)) * (_N + 1) + ((ix + 101 * seed) & (_N - 1))


def cell_hash(x: Tensor, y: Tensor, seed: int) -> Tensor:
    """Uniform [0, 1) constant over each unit cell of (x, y) (periodic every 256 cells)."""
    return torch.take(_LATTICE, _index(torch.floor(x).to(torch.int64), torch.floor(y).to(torch.int64), seed))


def value_noise(x: Tensor, y: Tensor, seed: int) -> Tensor:
    """Smooth 2D value noise in [0, 1) with unit feature size (bilinear with smoothstep over the lattice)."""
    fx, fy = torch.floor(x), torch.floor(y)
    i = _index(fx.to(torch.int64), fy.to(torch.int64), seed)
    tx, ty = x - fx, y - fy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    a, b, c, d = (torch.take(_LATTICE, i + k) for k in (0, 1, _N + 1, _N + 2))
    return torch.lerp(torch.lerp(a, b, tx), torch.lerp(c, d, tx), ty)


def fbm(x: Tensor, y: Tensor, seed: int, octaves: int = 3) -> Tensor:
    """Fractal sum of value noise, roughly in [0, 1)."""
    total, amp, norm = torch.zeros_like(x), 1.0, 0.0
    for k in range(octaves):
        total = total + amp * value_noise(x * 2**k, y * 2**k, seed + 17 * k)
        norm += amp
        amp *= 0.5
    return total / norm


def _stripe(a: Tensor, half_width: float) -> Tensor:
    return a.abs() < half_width


def ground_albedo(p: Tensor, layout: Layout, style: TownStyle) -> Tensor:
    """Road (asphalt, lane markings, crosswalks) and off-road ground at points p (N, 3) on z = 0."""
    x, y = p[:, 0], p[:, 1]
    jx = torch.as_tensor(layout.junction_x, dtype=torch.float32)
    j = torch.searchsorted(jx, x.contiguous()).clamp(1, len(jx) - 1)
    j = torch.where((x - jx[j - 1]).abs() < (x - jx[j]).abs(), j - 1, j)
    dxj = x - jx[j]
    cross_len = torch.as_tensor(layout.cross_len, dtype=torch.float32)[j]
    on_main = y.abs() <= layout.road_half
    on_cross = (dxj.abs() <= layout.cross_half) & (y.abs() <= cross_len)
    road = on_main | on_cross
    in_junction = dxj.abs() < layout.cross_half + layout.sidewalk

    n1 = value_noise(x * 1.5, y * 1.5, 3)
    n2 = value_noise(x * 7.0, y * 7.0, 4)
    patch = value_noise(x * 0.12, y * 0.12, 5)
    asphalt = (0.055 + 0.03 * n1 + 0.02 * n2 + 0.025 * patch)[:, None] * torch.tensor([1.0, 1.0, 1.04])
    out = asphalt
    off = torch.nonzero(~road)[:, 0]
    if len(off):
        lot = torch.tensor(style.ground) * (0.6 + 0.6 * fbm(x[off] * 0.8, y[off] * 0.8, 6))[:, None]
        out[off] = lot

    lanes_half = layout.lanes * layout.lane_w / 2
    dash = torch.remainder(x, 9.0) < 3.0
    main = on_main & ~in_junction
    white = main & _stripe(y.abs() - lanes_half + 0.15, 0.07)
    if layout.double_yellow:
        yellow = main & _stripe(y.abs() - 0.13, 0.06)
    else:
        yellow = torch.zeros_like(main)
        white |= main & dash & _stripe(y, 0.06)
    if layout.lanes >= 4:
        white |= main & dash & _stripe(y.abs() - layout.lane_w, 0.06)
    zebra = (dxj.abs() > layout.cross_half + layout.sidewalk + 0.5) & (
        dxj.abs() < layout.cross_half + layout.sidewalk + 3.5
    )
    white |= on_main & zebra & (y.abs() < lanes_half) & (torch.remainder(y, 1.2) < 0.6)
    off_main = y.abs() > layout.road_half + layout.sidewalk
    white |= on_cross & off_main & _stripe(dxj, 0.06) & (torch.remainder(y, 9.0) < 3.0)
    wear = (0.75 + 0.25 * n2)[:, None]
    out = torch.where(white[:, None], torch.tensor([0.62, 0.62, 0.60]) * wear, out)
    return torch.where(yellow[:, None], torch.tensor([0.62, 0.42, 0.06]) * wear, out)


def _facade(p: Tensor, n: Tensor, color: Tensor, prm: Tensor, top: Tensor, seed: Tensor) -> Tensor:
    """Building walls: brick / plaster / concrete-glass grid with windows, a door or a shop front; roofs."""
    along_x = n[:, 1].abs() > 0.5
    s = torch.where(along_x, p[:, 0], p[:, 1])
    z = p[:, 2]
    style, fh, spacing, win_w, win_h, shop = (prm[:, k] for k in range(6))
    glass, door_s = prm[:, 6:9], prm[:, 9]
    floor = torch.floor(z / fh)
    fz = z / fh - floor
    col = s / spacing
    fc = col - torch.floor(col)
    n_big = value_noise(s * 0.6, z * 0.6, 7)
    # Wall material. Bricks are far below a pixel at these image sizes: per-brick colour variation, no
    # mortar lines (they would alias into moire).
    row = torch.floor(z / 0.075)
    brick_s = s / 0.22 + 0.5 * torch.remainder(row, 2)
    brick = color * (0.75 + 0.3 * cell_hash(brick_s, row, 8) + 0.2 * n_big)[:, None]
    plaster = color * (0.85 + 0.3 * n_big)[:, None]
    plaster = torch.where((fz < 0.05)[:, None] & (floor >= 1)[:, None], plaster * 0.8, plaster)
    wall = torch.where((style == 0)[:, None], brick, plaster)
    mullion = (style == 2) & ((fc < 0.04) | (fc > 0.96) | (fz < 0.06))
    wall = torch.where(mullion[:, None], color * 0.7, wall)
    # Windows (upper floors), with frames and per-window brightness.
    upper = (floor >= 1) & (z < top - 0.7)
    in_win = upper & ((fc - 0.5).abs() < win_w / 2) & (fz > 0.28) & (fz < 0.28 + win_h)
    frame = upper & ((fc - 0.5).abs() < win_w / 2 + 0.05) & (fz > 0.25) & (fz < 0.31 + win_h) & ~in_win
    lit = cell_hash(col + seed, floor, 9)
    pane = glass * (0.7 + 1.4 * lit * lit)[:, None] + 0.04 * (fz - 0.28)[:, None]
    grid_glass = (style == 2) & upper & ~mullion
    out = torch.where((in_win | grid_glass)[:, None], pane, wall)
    out = torch.where((frame & (style != 2))[:, None], torch.tensor([0.62, 0.61, 0.57]), out)
    # Ground floor: shop front or door, plinth.
    ground_fl = floor < 1
    shopfront = ground_fl & (shop > 0.5) & (z > 0.45) & (z < 0.8 * fh) & (fc > 0.08) & (fc < 0.92)
    sign = ground_fl & (shop > 0.5) & (z >= 0.8 * fh) & (z < 0.95 * fh)
    door = ground_fl & ((s - door_s).abs() < 0.6) & (z < 2.2)
    sign_col = torch.stack([cell_hash(seed, seed, 10 + k) for k in range(3)], 1) * 0.7
    out = torch.where(shopfront[:, None], glass * 1.6 + 0.03, out)
    out = torch.where(sign[:, None], sign_col, out)
    out = torch.where(door[:, None], torch.tensor([0.12, 0.07, 0.04]), out)
    out = torch.where((z < 0.35)[:, None], color * 0.55, out)
    roof = n[:, 2] > 0.5
    return torch.where(roof[:, None], torch.tensor([0.10, 0.10, 0.11]) * (0.8 + 0.4 * n_big)[:, None], out)


def albedo(
    mat: Tensor,
    p: Tensor,
    n: Tensor,
    color: Tensor,
    prm: Tensor,
    top: Tensor,
    pid: Tensor,
    layout: Layout,
    style: TownStyle,
) -> Tensor:
    """Albedo (N, 3) of hits with material ids ``mat``, world points p, normals n, primitive colour and
    parameters (per hit), primitive top height ``top`` and primitive id ``pid`` (per-object variation)."""
    order = torch.argsort(mat, stable=True)
    bounds = torch.cumsum(torch.bincount(mat, minlength=PAINTED + 1), 0).tolist()
    mat, p, n, color, prm, top, pid = (torch.index_select(x, 0, order) for x in (mat, p, n, color, prm, top, pid))
    parts = []
    for m, (a, b) in enumerate(zip([0, *bounds[:-1]], bounds)):
        if b > a:
            parts.append(_material(m, p[a:b], n[a:b], color[a:b], prm[a:b], top[a:b], pid[a:b], layout, style))
    out = torch.empty_like(color)
    out[order] = torch.cat(parts)
    return out


def _material(
    m: int, p: Tensor, n: Tensor, color: Tensor, prm: Tensor, top: Tensor, pid: Tensor, layout: Layout, style: TownStyle
) -> Tensor:
    """Albedo of hits that all have material ``m``."""
    if m == GROUND:
        return ground_albedo(p, layout, style)
    if m == SIDEWALK:
        x, y = p[:, 0], p[:, 1]
        tiles = ((torch.remainder(x, 0.6) < 0.04) | (torch.remainder(y, 0.6) < 0.04))[:, None]
        paving = color * (0.85 + 0.25 * value_noise(x * 3, y * 3, 11))[:, None]
        paving = torch.where(tiles, paving * 0.8, paving)
        return torch.where((n[:, 2] > 0.5)[:, None], paving, color * 1.2)
    if m == BUILDING:
        return _facade(p, n, color, prm, top, pid.to(torch.float32))
    if m == FOLIAGE:
        q = p * 2.2
        leaf = value_noise(q[:, 0] + 1.7 * q[:, 2], q[:, 1] - 1.3 * q[:, 2], 12)
        fine = value_noise(q[:, 0] * 3.1 - q[:, 2] * 2.0, q[:, 1] * 3.1 + q[:, 2] * 2.5, 13)
        return color * (0.35 + 0.9 * leaf * (0.6 + 0.6 * fine))[:, None]
    if m == TRUNK:
        return color * (0.7 + 0.5 * value_noise(p[:, 0] * 20 + p[:, 1] * 20, p[:, 2] * 2, 14))[:, None]
    if m == CAR_BODY:
        return torch.where((p[:, 2] < 0.45)[:, None], torch.tensor([0.04, 0.04, 0.04]), color)
    if m == CAR_CABIN:
        return torch.where((n[:, 2].abs() < 0.5)[:, None], torch.tensor([0.035, 0.045, 0.055]), color)
    return color  # sky (unused), poles, lamps, wheels, painted objects
