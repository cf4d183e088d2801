"""Procedural textures and shading of ray hits, compiled with numba (one pass over the rays, float64 arithmetic).

Textures depend only on the world point, the face normal and the primitive's parameters, never on the
camera, so the left and right views of a point get the same albedo (what makes the rendered pair exact).
Noise is value noise over a fixed periodic lattice of random numbers (a table lookup: cheap, and the same
bits on every machine).

Shading (:func:`shade`): albedo x (sky ambient by the normal's up component + sun by the cosine law, times the
shadow term), lamps glow, haze by distance towards the horizon colour; rays that hit nothing get the sky
(horizon-to-zenith gradient, sun disc and glow, value-noise clouds).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from stereocalib.synth.world import (
    BUILDING,
    CAR_BODY,
    CAR_CABIN,
    FOLIAGE,
    GROUND,
    LAMP,
    SIDEWALK,
    TRUNK,
    Environment,
    Layout,
    TownStyle,
)

_N = 256
#: The noise lattice: fixed random values on a periodic 256 x 256 grid (the same on every machine), stored
#: with its first row and column repeated at the end so that a cell's four corners are idx, +1, +257, +258.
_GRID = np.random.default_rng(20240611).random((_N, _N))
_LATTICE = np.pad(_GRID, ((0, 1), (0, 1)), mode="wrap").reshape(-1).astype(np.float32)


@njit(cache=True, nogil=True, inline="always")
def _index(ix: int, iy: int, seed: int) -> int:
    return ((iy + 59 * seed) & (_N - 1)) * (_N + 1) + ((ix + 101 * seed) & (_N - 1))


@njit(cache=True, nogil=True, inline="always")
def cell_hash(x: float, y: float, seed: int) -> float:
    """Uniform [0, 1) constant over each unit cell of (x, y) (periodic every 256 cells)."""
    return np.float64(_LATTICE[_index(np.int64(np.floor(x)), np.int64(np.floor(y)), seed)])


@njit(cache=True, nogil=True, inline="always")
def _mod(a: float, b: float) -> float:
    """a modulo b with the sign of b (as torch.remainder: a - floor(a / b) * b; numba's % is much slower)."""
    return a - np.floor(a / b) * b


@njit(cache=True, nogil=True, inline="always")
def _lerp(a: float, b: float, w: float) -> float:
    return a + w * (b - a)


@njit(cache=True, nogil=True, inline="always")
def value_noise(x: float, y: float, seed: int) -> float:
    """Smooth 2D value noise in [0, 1) with unit feature size (bilinear with smoothstep over the lattice)."""
    fx, fy = np.floor(x), np.floor(y)
    i = _index(np.int64(fx), np.int64(fy), seed)
    tx, ty = x - fx, y - fy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    a, b, c, d = _LATTICE[i], _LATTICE[i + 1], _LATTICE[i + _N + 1], _LATTICE[i + _N + 2]
    return _lerp(_lerp(a, b, tx), _lerp(c, d, tx), ty)


@njit(cache=True, nogil=True)
def fbm(x: float, y: float, seed: int, octaves: int) -> float:
    """Fractal sum of value noise, roughly in [0, 1)."""
    total, amp, norm = 0.0, 1.0, 0.0
    for k in range(octaves):
        total += amp * value_noise(x * 2.0**k, y * 2.0**k, seed + 17 * k)
        norm += amp
        amp *= 0.5
    return total / norm


@njit(cache=True, nogil=True, inline="always")
def _ground(x, y, junction_x, cross_len, street, lot):
    """Road (asphalt, lane markings, crosswalks) and off-road ground at (x, y) on z = 0.

    ``street`` = (road_half, cross_half, sidewalk, lanes, lane_w, double_yellow) of the layout [m];
    ``lot`` the town's off-road albedo (3,)."""
    road_half, cross_half, sidewalk, lanes, lane_w, double_yellow = (
        street[0],
        street[1],
        street[2],
        street[3],
        street[4],
        street[5],
    )
    j = min(max(np.searchsorted(junction_x, x), 1), len(junction_x) - 1)
    if abs(x - junction_x[j - 1]) < abs(x - junction_x[j]):
        j -= 1
    dxj, ay = abs(x - junction_x[j]), abs(y)
    on_main = ay <= road_half
    on_cross = dxj <= cross_half and ay <= cross_len[j]
    in_junction = dxj < cross_half + sidewalk
    n2 = value_noise(x * 7.0, y * 7.0, 4)
    if on_main or on_cross:
        v = 0.055 + 0.03 * value_noise(x * 1.5, y * 1.5, 3) + 0.02 * n2 + 0.025 * value_noise(x * 0.12, y * 0.12, 5)
        r, g, b = v, v, v * 1.04
    else:
        v = 0.6 + 0.6 * fbm(x * 0.8, y * 0.8, 6, 3)
        r, g, b = lot[0] * v, lot[1] * v, lot[2] * v
    lanes_half = lanes * lane_w / 2
    dash = _mod(x, 9.0) < 3.0
    main = on_main and not in_junction
    white = main and abs(ay - lanes_half + 0.15) < 0.07
    yellow = double_yellow > 0.5 and main and abs(ay - 0.13) < 0.06
    if double_yellow < 0.5:
        white = white or (main and dash and ay < 0.06)
    if lanes >= 4:
        white = white or (main and dash and abs(ay - lane_w) < 0.06)
    zebra = cross_half + sidewalk + 0.5 < dxj < cross_half + sidewalk + 3.5
    white = white or (on_main and zebra and ay < lanes_half and _mod(y, 1.2) < 0.6)
    off_main = ay > road_half + sidewalk
    white = white or (on_cross and off_main and dxj < 0.06 and _mod(y, 9.0) < 3.0)
    wear = 0.75 + 0.25 * n2
    if yellow:
        return 0.62 * wear, 0.42 * wear, 0.06 * wear
    if white:
        return 0.62 * wear, 0.62 * wear, 0.60 * wear
    return r, g, b


@njit(cache=True, nogil=True, inline="always")
def _facade(p0, p1, z, n1, n2, color, prm, top, q):
    """Building walls: brick / plaster / concrete-glass grid with windows, a door or a shop front; roofs.

    ``prm`` (10,) = style (0 brick, 1 plaster, 2 grid), floor height, window spacing, width and height (of the
    spacing and floor), shop flag, glass colour (3), door position along the wall [m]; all of row ``q`` of the
    tables ``color`` and ``prm``, whose index also varies the lit windows and the sign colours."""
    s = p0 if abs(n1) > 0.5 else p1
    seed = float(q)
    style, fh, spacing, win_w, win_h, shop, door_s = (
        prm[q, 0],
        prm[q, 1],
        prm[q, 2],
        prm[q, 3],
        prm[q, 4],
        prm[q, 5],
        prm[q, 9],
    )
    n_big = value_noise(s * 0.6, z * 0.6, 7)
    if n2 > 0.5:  # roof
        v = 0.8 + 0.4 * n_big
        return 0.10 * v, 0.10 * v, 0.11 * v
    if z < 0.35:  # plinth
        return color[q, 0] * 0.55, color[q, 1] * 0.55, color[q, 2] * 0.55
    floor = np.floor(z / fh)
    fz = z / fh - floor
    col = s / spacing
    fc = col - np.floor(col)
    if floor < 1:  # ground floor: door, shop sign, shop front, else wall
        if abs(s - door_s) < 0.6 and z < 2.2:
            return 0.12, 0.07, 0.04
        if shop > 0.5 and 0.8 * fh <= z < 0.95 * fh:
            return cell_hash(seed, seed, 10) * 0.7, cell_hash(seed, seed, 11) * 0.7, cell_hash(seed, seed, 12) * 0.7
        if shop > 0.5 and 0.45 < z < 0.8 * fh and 0.08 < fc < 0.92:
            return prm[q, 6] * 1.6 + 0.03, prm[q, 7] * 1.6 + 0.03, prm[q, 8] * 1.6 + 0.03
    mullion = style == 2 and (fc < 0.04 or fc > 0.96 or fz < 0.06)
    upper = floor >= 1 and z < top[q] - 0.7
    half = abs(fc - 0.5)
    in_win = upper and half < win_w / 2 and 0.28 < fz < 0.28 + win_h
    if in_win or (style == 2 and upper and not mullion):
        lit = cell_hash(col + seed, floor, 9)
        v, w = 0.7 + 1.4 * lit * lit, 0.04 * (fz - 0.28)
        return prm[q, 6] * v + w, prm[q, 7] * v + w, prm[q, 8] * v + w
    if style != 2 and upper and half < win_w / 2 + 0.05 and 0.25 < fz < 0.31 + win_h:
        return 0.62, 0.61, 0.57  # window frame
    if mullion:
        v = 0.7
    elif style == 0:
        # Bricks are far below a pixel at these image sizes: per-brick colour variation, no mortar lines
        # (they would alias into moire).
        row = np.floor(z / 0.075)
        v = 0.75 + 0.3 * cell_hash(s / 0.22 + 0.5 * _mod(row, 2.0), row, 8) + 0.2 * n_big
    else:
        v = 0.85 + 0.3 * n_big
        if fz < 0.05 and floor >= 1:
            v *= 0.8
    return color[q, 0] * v, color[q, 1] * v, color[q, 2] * v


@njit(cache=True, nogil=True, inline="always")
def _albedo(m, p0, p1, p2, n1, n2, q, color, prm, top, junction_x, cross_len, street, lot):
    """Albedo (r, g, b) of a hit of material ``m`` at world point p with normal n (y and z components) on
    primitive ``q`` (its row of the tables ``color``, ``prm``, ``top``)."""
    if m == GROUND:
        return _ground(p0, p1, junction_x, cross_len, street, lot)
    if m == BUILDING:
        return _facade(p0, p1, p2, n1, n2, color, prm, top, q)
    v = 1.0
    if m == SIDEWALK:
        if n2 <= 0.5:  # kerb faces
            v = 1.2
        else:
            v = 0.85 + 0.25 * value_noise(p0 * 3, p1 * 3, 11)
            if _mod(p0, 0.6) < 0.04 or _mod(p1, 0.6) < 0.04:  # joints between the paving tiles
                v *= 0.8
    elif m == FOLIAGE:
        q0, q1, q2 = p0 * 2.2, p1 * 2.2, p2 * 2.2
        leaf = value_noise(q0 + 1.7 * q2, q1 - 1.3 * q2, 12)
        fine = value_noise(q0 * 3.1 - q2 * 2.0, q1 * 3.1 + q2 * 2.5, 13)
        v = 0.35 + 0.9 * leaf * (0.6 + 0.6 * fine)
    elif m == TRUNK:
        v = 0.7 + 0.5 * value_noise(p0 * 20 + p1 * 20, p2 * 2, 14)
    elif m == CAR_BODY and p2 < 0.45:
        return 0.04, 0.04, 0.04  # tyres and sills
    elif m == CAR_CABIN and abs(n2) < 0.5:
        return 0.035, 0.045, 0.055  # windows
    # (v = 1: poles, lamps, wheels, painted objects, car roofs and bodies)
    return color[q, 0] * v, color[q, 1] * v, color[q, 2] * v


@njit(cache=True, nogil=True, inline="always")
def _sky(d0, d1, d2, light):
    """Sky colour (r, g, b) towards direction d; ``light`` as in :func:`shade`."""
    norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    d0, d1, d2 = d0 / norm, d1 / norm, d2 / norm
    e = max(d2, 0.0)
    cos_sun = max(d0 * light[0] + d1 * light[1] + d2 * light[2], 0.0)
    c16 = cos_sun * cos_sun
    c16 *= c16
    c16 *= c16
    c16 *= c16
    c256 = c16 * c16
    c256 *= c256
    c256 *= c256
    c256 *= c256
    glow = 0.25 * c16 + 0.4 * c256 + (3.0 if cos_sun > 0.9996 else 0.0)
    cloud = fbm(d0 / (e + 0.08) * 0.9 + 3.0, d1 / (e + 0.08) * 0.9, 21, 4)
    cover = min(max((cloud - 1.0 + light[16]) / 0.25, 0.0), 1.0) * (0.85 if e > 0 else 0.0)
    out = np.empty(3)
    for c in range(3):
        base = _lerp(light[12 + c], light[9 + c], np.sqrt(e)) + light[3 + c] * glow
        white = (light[6 + c] * 1.4 + 0.25 * light[3 + c]) * (0.75 + 0.25 * cloud)
        out[c] = _lerp(base, white, cover)
    return out[0], out[1], out[2]


@njit(cache=True, nogil=True)
def shade(pid, point, normal, t, dirs, shadow, mat, color, param, top, junction_x, cross_len, street, lot, light):
    """Linear RGB (N, 3) float32 of N ray hits.

    Per hit: primitive id ``pid`` (0 = sky), world point, unit normal, depth t, ray direction ``dirs`` (its length
    scales depth to distance), sun visibility ``shadow`` in [0, 1]. Per primitive id: material ``mat``, colour,
    parameters ``param`` and top height ``top``. ``junction_x``, ``cross_len``, ``street``, ``lot``: the street
    layout (see :func:`_ground`). ``light`` (17,) = sun direction (towards the sun), sun, ambient, zenith and
    horizon colours, haze distance [m], cloud cover."""
    out = np.empty((len(pid), 3), np.float32)
    for r in range(len(pid)):
        d0, d1, d2 = np.float64(dirs[r, 0]), np.float64(dirs[r, 1]), np.float64(dirs[r, 2])
        if pid[r] == 0:
            out[r, 0], out[r, 1], out[r, 2] = _sky(d0, d1, d2, light)
            continue
        q, n0, n1, n2 = pid[r], normal[r, 0], normal[r, 1], normal[r, 2]
        m = mat[q]
        alb = _albedo(
            m, point[r, 0], point[r, 1], point[r, 2], n1, n2, q, color, param, top, junction_x, cross_len, street, lot
        )
        ndl = max(n0 * light[0] + n1 * light[1] + n2 * light[2], 0.0) * shadow[r]
        sky_light = 0.55 + 0.45 * n2
        glow = 0.6 if m == LAMP else 0.0
        fog = np.exp(-t[r] * np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) / light[15])
        for c in range(3):
            lit = alb[c] * (light[6 + c] * sky_light + light[3 + c] * ndl) + glow
            out[r, c] = lit * fog + light[12 + c] * (1 - fog)
    return out


def street_arrays(layout: Layout, style: TownStyle) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The layout and town arguments of :func:`shade`: (junction_x, cross_len, street, lot) as float64 arrays."""
    street = np.array(
        [
            layout.road_half,
            layout.cross_half,
            layout.sidewalk,
            layout.lanes,
            layout.lane_w,
            float(layout.double_yellow),
        ]
    )
    f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    return f64(layout.junction_x), f64(layout.cross_len), street, f64(style.ground)


def light_array(env: Environment) -> np.ndarray:
    """The ``light`` argument of :func:`shade` (17,) from an episode's environment."""
    return np.concatenate(
        [env.sun_dir, env.sun_rgb, env.ambient_rgb, env.zenith_rgb, env.horizon_rgb, [env.haze_m, env.clouds]]
    ).astype(np.float64)
