"""Compiled (numba) inner loops of the ray caster: rays against axis-aligned boxes and spheres.

The arithmetic is float32 throughout and written operation by operation as the tensor formulas it replaces
(slabs: t = (lo - o) / d per axis, nearest entry, farthest exit; spheres: the smaller root of the quadratic), so
a hit's depth is the same bits. Nearest hits are kept as int64 keys (float32 bits of the depth << ``ID_BITS`` |
primitive id, see :mod:`stereocalib.synth.raycast`), whose minimum does not depend on the order of the tests.

Primitive indices here are 0-based over the boxes, then the spheres (``p < n_boxes``: box ``p``, else sphere
``p - n_boxes``); keys carry ``p + 2`` (0 = sky and 1 = ground in the caller's ids).
"""

from __future__ import annotations

import numpy as np
from numba import njit

ID_BITS = 21
BIG = np.iinfo(np.int64).max
_F = np.float32
_TINY = _F(1e-12)
_ONE = _F(1.0)
_ZERO = _F(0.0)
_INF = _F(np.inf)
_NEG_INF = _F(-np.inf)


@njit(cache=True, nogil=True, inline="always")
def _inverse(x: np.float32) -> np.float32:
    """1 / x (float32), with |x| < 1e-12 taken as 1e-12 (no division by zero)."""
    return _ONE / (_TINY if abs(x) < _TINY else x)


@njit(cache=True, nogil=True, inline="always")
def _slab(lo, hi, p, o0, o1, o2, i0, i1, i2):
    """(entry, exit) ray parameters of the ray o + t d through box p of [lo, hi] (i = 1 / d per axis)."""
    t1, t2 = (lo[p, 0] - o0) * i0, (hi[p, 0] - o0) * i0
    tnear, tfar = min(t1, t2), max(t1, t2)
    t1, t2 = (lo[p, 1] - o1) * i1, (hi[p, 1] - o1) * i1
    tnear, tfar = max(tnear, min(t1, t2)), min(tfar, max(t1, t2))
    t1, t2 = (lo[p, 2] - o2) * i2, (hi[p, 2] - o2) * i2
    return max(tnear, min(t1, t2)), min(tfar, max(t1, t2))


@njit(cache=True, nogil=True, inline="always")
def _sphere(centre, radius, q, o0, o1, o2, d0, d1, d2):
    """(discriminant, nearer root t) of the ray o + t d against sphere q of (centre, radius)."""
    c0, c1, c2 = centre[q, 0] - o0, centre[q, 1] - o1, centre[q, 2] - o2
    r = radius[q]
    dd = d0 * d0 + d1 * d1 + d2 * d2
    b = d0 * c0 + d1 * c1 + d2 * c2
    disc = b * b - dd * ((c0 * c0 + c1 * c1 + c2 * c2) - r * r)
    return disc, _F((b - _F(np.sqrt(max(disc, _ZERO)))) / dd)


@njit(cache=True, nogil=True, inline="always")
def _hit(p, o0, o1, o2, d0, d1, d2, i0, i1, i2, lo, hi, centre, radius, n_boxes, near):
    """Ray parameter of the hit of primitive p by the ray o + t d (i = 1 / d), or -1 for none."""
    if p < n_boxes:
        tnear, tfar = _slab(lo, hi, p, o0, o1, o2, i0, i1, i2)
        return tnear if tnear <= tfar and tnear > near else _F(-1.0)
    disc, t = _sphere(centre, radius, p - n_boxes, o0, o1, o2, d0, d1, d2)
    return t if disc >= _ZERO and t > near else _F(-1.0)


@njit(cache=True, nogil=True, inline="always")
def _lower(key, r, p, t, fbuf, ibuf) -> None:
    """key[r] = min(key[r], key of a hit of primitive p at depth t) (t < 0: no hit)."""
    if t >= _ZERO:
        fbuf[0] = t
        k = (np.int64(ibuf[0]) << ID_BITS) | (p + 2)
        if k < key[r]:
            key[r] = k


@njit(cache=True, nogil=True)
def _bin(tile: np.ndarray, n_tiles: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays sorted by tile (counting sort): (order, starts) with the rays of tile k at order[starts[k]:starts[k+1]]."""
    starts = np.zeros(n_tiles + 1, np.int64)
    for t in tile:
        starts[t + 1] += 1
    for k in range(n_tiles):
        starts[k + 1] += starts[k]
    fill = starts[:-1].copy()
    order = np.empty(len(tile), np.int64)
    for r in range(len(tile)):
        order[fill[tile[r]]] = r
        fill[tile[r]] += 1
    return order, starts


@njit(cache=True, nogil=True)
def nearest_tiled(key, d, tile, n_tiles, ntx, ids, rects, zmin, tiers, lo, hi, centre, radius, n_boxes, near):
    """Camera rays from the origin with directions d (N, 3), binned in image tiles (``tile`` (N,) = tile index,
    ``ntx`` tiles a row): lower ``key`` (N,) with the hits of primitives ``ids`` (K,), each tested against the rays
    of the tiles of its inclusive rectangle ``rects`` (K, 4) = (tx0, tx1, ty0, ty1).

    Depth tiers: primitives are taken by their smallest depth ``zmin`` in ``tiers`` (ascending bounds); from the
    second tier on, a primitive is skipped in a tile where every ray already has a hit nearer than its zmin
    (the tiles' farthest hit is taken once at the start of each tier)."""
    order, starts = _bin(tile, n_tiles)
    fbuf = np.empty(1, np.float32)
    ibuf = fbuf.view(np.int32)
    inv = np.empty((len(d), 3), np.float32)
    for r in range(len(d)):
        for a in range(3):
            inv[r, a] = _inverse(d[r, a])
    tile_far = np.full(n_tiles, -1.0, np.float32)
    for tier in range(len(tiers) - 1):
        lo_z, hi_z = tiers[tier], tiers[tier + 1]
        if lo_z > 0:
            tile_far[:] = -1.0
            for r in range(len(d)):
                if key[r] == BIG:
                    depth = _INF
                else:
                    ibuf[0] = np.int32(key[r] >> ID_BITS)
                    depth = fbuf[0]
                if depth > tile_far[tile[r]]:
                    tile_far[tile[r]] = depth
        for k in range(len(ids)):
            p = ids[k]
            z = zmin[p]
            if not (z >= lo_z and z < hi_z):
                continue
            for ty in range(rects[k, 2], rects[k, 3] + 1):
                for tx in range(rects[k, 0], rects[k, 1] + 1):
                    c = ty * ntx + tx
                    if lo_z > 0 and not (z < tile_far[c]):
                        continue
                    for j in range(starts[c], starts[c + 1]):
                        r = order[j]
                        d0, d1, d2, i0, i1, i2 = d[r, 0], d[r, 1], d[r, 2], inv[r, 0], inv[r, 1], inv[r, 2]
                        t = _hit(p, _ZERO, _ZERO, _ZERO, d0, d1, d2, i0, i1, i2, lo, hi, centre, radius, n_boxes, near)
                        _lower(key, r, p, t, fbuf, ibuf)


@njit(cache=True, nogil=True)
def nearest_candidates(key, d, cand, lo, hi, centre, radius, n_boxes, near):
    """Camera rays from the origin with directions d (N, 3): lower ``key`` (N,) with the hits of each ray's own
    candidate ids ``cand`` (N, K) in the caller's numbering (2 + primitive index; ids < 2 are skipped)."""
    fbuf = np.empty(1, np.float32)
    ibuf = fbuf.view(np.int32)
    for r in range(len(d)):
        d0, d1, d2 = d[r, 0], d[r, 1], d[r, 2]
        i0, i1, i2 = _inverse(d0), _inverse(d1), _inverse(d2)
        for j in range(cand.shape[1]):
            p = cand[r, j] - 2
            if p >= 0:
                t = _hit(p, _ZERO, _ZERO, _ZERO, d0, d1, d2, i0, i1, i2, lo, hi, centre, radius, n_boxes, near)
                _lower(key, r, p, t, fbuf, ibuf)


@njit(cache=True, nogil=True)
def blocked_tiled(origin, direction, tile, n_tiles, ntx, ids, rects, lo, hi, centre, radius, n_boxes, near):
    """Shadow rays from ``origin`` (N, 3) along one ``direction`` (3,), binned in ``tile`` (N,): True where a
    primitive of ``ids`` (tested in the tiles of its rectangle ``rects``, as in :func:`nearest_tiled`) is hit
    at a ray parameter beyond ``near``."""
    order, starts = _bin(tile, n_tiles)
    d0, d1, d2 = direction[0], direction[1], direction[2]
    i0, i1, i2 = _inverse(d0), _inverse(d1), _inverse(d2)
    blocked = np.zeros(len(origin), np.bool_)
    for k in range(len(ids)):
        p = ids[k]
        for ty in range(rects[k, 2], rects[k, 3] + 1):
            for tx in range(rects[k, 0], rects[k, 1] + 1):
                c = ty * ntx + tx
                for j in range(starts[c], starts[c + 1]):
                    r = order[j]
                    if not blocked[r]:
                        o0, o1, o2 = origin[r, 0], origin[r, 1], origin[r, 2]
                        blocked[r] = (
                            _hit(p, o0, o1, o2, d0, d1, d2, i0, i1, i2, lo, hi, centre, radius, n_boxes, near) >= _ZERO
                        )
    return blocked


@njit(cache=True, nogil=True)
def resolve(key, d, far, lo, hi, centre, radius, n_boxes):
    """Nearest-hit keys (N,) of rays from the origin with directions d (N, 3) -> (depth t (N,), caller's primitive
    id (N,), unit normal (N, 3), hit point (N, 3)); a ray whose hit is farther than ``far`` along the ray (or that
    has none) is sky: t = inf, id 0, point 0, normal +z (as for the ground)."""
    n = len(key)
    t = np.empty(n, np.float32)
    pid = np.zeros(n, np.int64)
    normal = np.zeros((n, 3), np.float32)
    point = np.zeros((n, 3), np.float32)
    fbuf = np.empty(1, np.float32)
    ibuf = fbuf.view(np.int32)
    mask = (np.int64(1) << ID_BITS) - 1
    for r in range(n):
        normal[r, 2] = _ONE
        t[r] = _INF
        if key[r] == BIG:
            continue
        ibuf[0] = np.int32(key[r] >> ID_BITS)
        tr = fbuf[0]
        d0, d1, d2 = d[r, 0], d[r, 1], d[r, 2]
        if tr * _F(np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)) > far:
            continue
        t[r] = tr
        pid[r] = key[r] & mask
        x0, x1, x2 = tr * d0, tr * d1, tr * d2
        point[r, 0], point[r, 1], point[r, 2] = x0, x1, x2
        p = pid[r] - 2
        if p < 0:
            continue
        if p < n_boxes:
            # The face hit is the one the point lies on: smallest distance to a slab plane, relative to size.
            best, axis, sign = _INF, 0, _ONE
            for a in range(3):
                x = point[r, a]
                below, above = abs(x - lo[p, a]), abs(hi[p, a] - x)
                rel = min(below, above) / max(hi[p, a] - lo[p, a], _F(1e-3))
                if rel < best:
                    best, axis, sign = rel, a, -_ONE if below < above else _ONE
            normal[r, 2] = _ZERO
            normal[r, axis] = sign
        else:
            q = p - n_boxes
            normal[r, 0] = (x0 - centre[q, 0]) / radius[q]
            normal[r, 1] = (x1 - centre[q, 1]) / radius[q]
            normal[r, 2] = (x2 - centre[q, 2]) / radius[q]
    return t, pid, normal, point
