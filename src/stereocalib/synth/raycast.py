"""Batched ray casting of a street world on the CPU: analytic ray-plane, ray-box (slabs), ray-sphere.

Rays of a pinhole camera start at its centre; they are cast in a world-aligned frame centred on the camera,
so the scene is shifted once per camera (float64 in numpy, then float32 tensors) and every ray origin is 0.
Ray directions carry a camera-frame x component of exactly 1, so the ray parameter t of a hit IS the depth
x_cam along the optical axis (what the disparity d = fx * b / x_cam needs), not the ray length.

Culling: every primitive is projected into the image (its box corners, clipped at the near plane), giving a
conservative pixel rectangle; rays are binned in TILE x TILE pixel tiles and each primitive is tested only
against the rays of the tiles its rectangle covers (one flat, vectorised list of (primitive, ray) pairs).
The nearest hit per ray comes from one ``scatter_reduce(amin)`` over int64 keys (float32 bits of t << 21 |
primitive id), which is exact and independent of evaluation order.

Primitive ids: 0 = sky (no hit within ``far``), 1 = the ground plane z = 0, 2 + i = box i, 2 + n_boxes + j =
sphere j of the :class:`~stereocalib.synth.world.Prims` given.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from stereocalib.synth.world import SIDEWALK, Prims

TILE = 4
NEAR = 1e-3
_ID_BITS = 21
_EDGES = np.array([(i, i | bit) for bit in (1, 2, 4) for i in range(8) if not i & bit])


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: world-from-camera rotation R (camera frame: x forward, y left, z up), centre C [m],
    intrinsics fx, fy, u0, v0 [px] (pixel centres at integers) and image size (width, height) [px]."""

    R: np.ndarray
    C: np.ndarray
    fx: float
    fy: float
    u0: float
    v0: float
    width: int
    height: int

    def directions(self, u: Tensor, v: Tensor) -> Tensor:
        """World-axis directions (N, 3) float32 of the rays through pixels (u, v); camera-x component 1."""
        d_cam = torch.stack([torch.ones_like(u), -(u - self.u0) / self.fx, -(v - self.v0) / self.fy], -1)
        return d_cam @ torch.as_tensor(self.R.T, dtype=torch.float32)


@dataclass
class Hits:
    """Nearest hits of N rays: depth t (= x_cam, inf for sky), primitive id, unit normal, world point."""

    t: Tensor
    prim: Tensor
    normal: Tensor
    point: Tensor
    dirs: Tensor
    rel: Tensor  # the hit point relative to the camera centre (world axes)


def _project_rects(corners: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel bounding rectangles (K, 4) = (umin, umax, vmin, vmax) of convex solids given by their 8 corners
    (K, 8, 3) relative to the camera centre, clipped at the near plane (NaN rows: entirely behind), and the
    smallest depth x_cam of each clipped solid (K,) (a lower bound of the depth of any of its hits)."""
    c = corners @ cam.R  # camera frame
    x = c[..., 0]
    a, b = c[:, _EDGES[:, 0]], c[:, _EDGES[:, 1]]
    xa, xb = a[..., 0], b[..., 0]
    cross = (xa - NEAR) * (xb - NEAR) < 0
    w = np.where(cross, (NEAR - xa) / np.where(cross, xb - xa, 1.0), 0.0)
    e = a + w[..., None] * (b - a)
    pts = np.concatenate([c, e], axis=1)
    ok = np.concatenate([x >= NEAR, cross], axis=1)
    depth = np.where(ok, pts[..., 0], 1.0)
    u = np.where(ok, cam.u0 - cam.fx * pts[..., 1] / depth, np.nan)
    v = np.where(ok, cam.v0 - cam.fy * pts[..., 2] / depth, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: solids entirely behind the camera
        rects = np.stack([np.nanmin(u, 1), np.nanmax(u, 1), np.nanmin(v, 1), np.nanmax(v, 1)], 1)
        zmin = np.nanmin(np.where(ok, pts[..., 0], np.nan), 1)
    return rects, zmin


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    bits = np.arange(8)
    sel = np.stack([(bits >> k) & 1 for k in range(3)], 1).astype(bool)  # (8, 3)
    return np.where(sel[None], hi[:, None, :], lo[:, None, :])


def _tile_pairs(tile_rect: np.ndarray, ids: np.ndarray, ntx: int) -> tuple[np.ndarray, np.ndarray]:
    """(primitive id, tile) pairs: ``ids[k]`` with each tile of its inclusive rectangle ``tile_rect[k]`` =
    (tx0, tx1, ty0, ty1) in a grid ``ntx`` tiles wide."""
    w, h = tile_rect[:, 1] - tile_rect[:, 0] + 1, tile_rect[:, 3] - tile_rect[:, 2] + 1
    n = np.maximum(w, 0) * np.maximum(h, 0)
    owner = np.repeat(np.arange(len(tile_rect)), n)
    local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    tiles = (tile_rect[owner, 2] + local // w[owner]) * ntx + tile_rect[owner, 0] + local % w[owner]
    return ids[owner], tiles


class _Bins:
    """Rays sorted by tile, so that the rays of any tile are one slice of ``order``."""

    def __init__(self, tile: Tensor, n_tiles: int) -> None:
        self.tile = tile
        self.order = torch.argsort(tile, stable=True)
        self.counts = torch.bincount(tile, minlength=n_tiles)
        self.starts = torch.cumsum(self.counts, 0) - self.counts

    def expand(self, prim: np.ndarray, tiles: np.ndarray) -> tuple[Tensor, Tensor]:
        """(primitive id, ray index) pairs: each (primitive, tile) pair with every ray of that tile."""
        tiles_t = torch.from_numpy(tiles)
        c = take(self.counts, tiles_t)
        prim_r = torch.from_numpy(prim).repeat_interleave(c)
        first = (take(self.starts, tiles_t) - (torch.cumsum(c, 0) - c)).repeat_interleave(c)
        return prim_r, take(self.order, first + torch.arange(len(prim_r)))


_BIG = torch.iinfo(torch.int64).max


def take(x: Tensor, index: Tensor) -> Tensor:
    """x[index] along dim 0 (``index_select``: much faster than advanced indexing on the CPU)."""
    return torch.index_select(x, 0, index)


#: Depth tiers [m] of the base pass: nearer solids are cast first, then a farther solid is tested in a tile
#: only if some ray of that tile has nothing nearer than the solid's nearest depth.
TIERS = (0.0, 10.0, 25.0, 60.0, 150.0, math.inf)


class View:
    """A frame's primitives as seen from one camera: shifted, culled and binned, ready to :meth:`cast`."""

    def __init__(self, prims: Prims, cam: Camera, far: float) -> None:
        self.cam, self.far = cam, far
        self.n_boxes = len(prims.boxes)
        self._casts_shadow = np.concatenate([prims.box_mat != SIDEWALK, np.ones(len(prims.spheres), bool)])
        lo = prims.boxes[:, :3] - cam.C
        hi = prims.boxes[:, 3:] - cam.C
        centre = prims.spheres[:, :3] - cam.C
        radius = prims.spheres[:, 3:]
        all_lo = np.concatenate([lo, centre - radius])
        all_hi = np.concatenate([hi, centre + radius])
        self._solids = (all_lo, all_hi)
        near_pt = np.clip(0.0, all_lo, all_hi)
        rects, zmin = _project_rects(_box_corners(all_lo, all_hi), cam)
        W, H = cam.width, cam.height
        # Pixels whose centre can lie in the rectangle: ceil(umin) .. floor(umax).
        eps = 1e-3
        px = np.stack([np.ceil(rects[:, 0] - eps), np.floor(rects[:, 1] + eps)], 1)
        py = np.stack([np.ceil(rects[:, 2] - eps), np.floor(rects[:, 3] + eps)], 1)
        with np.errstate(invalid="ignore"):
            visible = (
                (np.linalg.norm(near_pt, axis=1) < far)
                & (px[:, 1] >= 0)
                & (px[:, 0] <= W - 1)
                & (py[:, 1] >= 0)
                & (py[:, 0] <= H - 1)
                & (px[:, 0] <= px[:, 1])
                & (py[:, 0] <= py[:, 1])
            )
        self.ids = np.flatnonzero(visible)
        self.zmin = zmin
        self.ntx, self.nty = -(-W // TILE), -(-H // TILE)
        px = np.clip(px[self.ids], 0, W - 1).astype(np.int64) // TILE
        py = np.clip(py[self.ids], 0, H - 1).astype(np.int64) // TILE
        self.tile_rect = np.concatenate([px, py], 1)  # (K, 4) tx0, tx1, ty0, ty1 inclusive
        f32 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
        self.lo, self.hi = f32(lo), f32(hi)
        self.centre, self.radius = f32(centre), f32(radius[:, 0])
        self.ground_z = float(-cam.C[2])

    def _ground_keys(self, d: Tensor) -> Tensor:
        t_ground = self.ground_z / d[:, 2]
        ground = (d[:, 2] < 0) & (t_ground > 0)
        return torch.where(
            ground,
            (t_ground.view(torch.int32).to(torch.int64) << _ID_BITS) | 1,
            torch.full((len(d),), _BIG, dtype=torch.int64),
        )

    def _nearest(self, key: Tensor, d: Tensor, prim: Tensor, ray: Tensor) -> None:
        """Lower ``key`` (per ray) with the hits of the (primitive id, ray) pairs, sorted boxes first."""
        n_box = int((prim < self.n_boxes).sum())
        for sl, fn in ((slice(0, n_box), self._hit_boxes), (slice(n_box, None), self._hit_spheres)):
            p, r = prim[sl], ray[sl]
            if len(p):
                t, ok = fn(p, take(d, r))
                k = (t.view(torch.int32).to(torch.int64) << _ID_BITS) | (p + 2)
                key.scatter_reduce_(0, r, torch.where(ok, k, _BIG), reduce="amin")

    def cast(self, u: Tensor, v: Tensor) -> Hits:
        """Cast the rays through the pixel centres (u, v) (integer-valued float32, N)."""
        d = self.cam.directions(u, v)
        key = self._ground_keys(d)
        tile = (v.to(torch.int64) // TILE) * self.ntx + u.to(torch.int64) // TILE
        n_tiles = self.ntx * self.nty
        bins = _Bins(tile, n_tiles)
        zmin = self.zmin[self.ids]
        for lo_z, hi_z in zip(TIERS[:-1], TIERS[1:]):
            sel = (zmin >= lo_z) & (zmin < hi_z)
            if not sel.any():
                continue
            prim, tiles = _tile_pairs(self.tile_rect[sel], self.ids[sel], self.ntx)
            if lo_z > 0:
                depth = torch.where(key == _BIG, torch.inf, (key >> _ID_BITS).to(torch.int32).view(torch.float32))
                tile_far = torch.full((n_tiles,), -1.0).scatter_reduce_(0, tile, depth, reduce="amax").numpy()
                keep = self.zmin[prim] < tile_far[tiles]
                prim, tiles = prim[keep], tiles[keep]
            self._nearest(key, d, *bins.expand(prim, tiles))
        return self._hits(key, d)

    def cast_candidates(self, u: Tensor, v: Tensor, cand: Tensor) -> Hits:
        """Cast rays through (u, v) against the ground and only the primitive ids ``cand`` (N, K) of each ray
        (ids < 2, i.e. sky and ground, are ignored): anti-aliasing rays near pixels already resolved."""
        d = self.cam.directions(u, v)
        key = self._ground_keys(d)
        flat = cand.reshape(-1)
        sel = torch.cat(
            [
                torch.nonzero((flat >= 2) & (flat < 2 + self.n_boxes))[:, 0],
                torch.nonzero(flat >= 2 + self.n_boxes)[:, 0],
            ]
        )  # boxes first, as _nearest wants
        self._nearest(key, d, take(flat, sel) - 2, torch.div(sel, cand.shape[1], rounding_mode="floor"))
        return self._hits(key, d)

    def _hits(self, key: Tensor, d: Tensor) -> Hits:
        hit = key != _BIG
        t = torch.where(hit, (key >> _ID_BITS).to(torch.int32).view(torch.float32), torch.inf)
        pid = torch.where(hit, key & ((1 << _ID_BITS) - 1), 0)
        length = t * d.norm(dim=1)
        sky = ~hit | (length > self.far)
        t = torch.where(sky, torch.inf, t)
        pid = torch.where(sky, 0, pid)
        point_rel = torch.where(sky[:, None], 0.0, t[:, None] * d)
        normal = self._normals(pid, point_rel, d)
        point = point_rel + torch.as_tensor(self.cam.C, dtype=torch.float32)
        return Hits(t=t, prim=pid, normal=normal, point=point, dirs=d, rel=point_rel)

    def _hit_boxes(self, p: Tensor, d: Tensor) -> tuple[Tensor, Tensor]:
        inv = 1.0 / torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
        return self._slabs(p, d, inv, 0.0)

    def _slabs(self, p: Tensor, d: Tensor, inv: Tensor, origin) -> tuple[Tensor, Tensor]:
        t1, t2 = (take(self.lo, p) - origin) * inv, (take(self.hi, p) - origin) * inv
        tnear = torch.minimum(t1, t2).amax(1)
        tfar = torch.maximum(t1, t2).amin(1)
        return tnear, (tnear <= tfar) & (tnear > NEAR)

    def _hit_spheres(self, p: Tensor, d: Tensor, origin=0.0) -> tuple[Tensor, Tensor]:
        q = p - self.n_boxes
        c, r = take(self.centre, q) - origin, take(self.radius, q)
        dd = (d * d).sum(1)
        b = (d * c).sum(1)
        disc = b * b - dd * ((c * c).sum(1) - r * r)
        t = (b - disc.clamp(min=0).sqrt()) / dd
        return t, (disc >= 0) & (t > NEAR)

    def _normals(self, pid: Tensor, point: Tensor, d: Tensor) -> Tensor:
        normal = torch.zeros_like(point)
        normal[:, 2] = 1.0
        box = (pid >= 2) & (pid < 2 + self.n_boxes)
        i = torch.nonzero(box)[:, 0]
        if len(i):
            b = pid[i] - 2
            lo, hi, pt = take(self.lo, b), take(self.hi, b), take(point, i)
            # The face hit is the one the point lies on: smallest distance to a slab plane, relative to size.
            dist = torch.minimum((pt - lo).abs(), (hi - pt).abs()) / (hi - lo).clamp(min=1e-3)
            axis = dist.argmin(1)
            sign = torch.where(
                (pt - lo).abs().gather(1, axis[:, None])[:, 0] < (hi - pt).abs().gather(1, axis[:, None])[:, 0],
                -1.0,
                1.0,
            )
            nb = torch.zeros_like(pt)
            nb.scatter_(1, axis[:, None], sign[:, None])
            normal[i] = nb
        sph = pid >= 2 + self.n_boxes
        j = torch.nonzero(sph)[:, 0]
        if len(j):
            q = pid[j] - 2 - self.n_boxes
            normal[j] = (take(point, j) - take(self.centre, q)) / take(self.radius, q)[:, None]
        return normal

    def sunlit(
        self,
        rel: Tensor,
        normal: Tensor,
        prim: Tensor,
        depth: Tensor,
        sun_dir: np.ndarray,
        cells: int = 96,
        within: float = 80.0,
    ) -> Tensor:
        """1.0 where the sun reaches a hit point (shadow ray towards ``sun_dir`` blocked by nothing), else 0.

        Hits are given by their points relative to this view's camera centre ``rel`` (N, 3), normals,
        primitive ids and depths; only hits nearer than ``within`` metres get a shadow ray (farther ones are
        lit: shadows there are a few pixels, under haze).

        Culling as for camera rays, in an orthographic view along the sun: points and solids are projected
        on the plane normal to the sun, binned in a ``cells`` x ``cells`` grid over the points' extent.
        """
        L = sun_dir / np.linalg.norm(sun_dir)
        lit = (depth >= within).to(torch.float32)
        facing = (prim > 0) & (depth < within) & ((normal @ torch.as_tensor(L, dtype=torch.float32)) > 0)
        i = torch.nonzero(facing)[:, 0]
        if len(i) == 0:
            return lit
        e1 = np.cross(L, [0.0, 0.0, 1.0]) if abs(L[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        basis = np.stack([e1, np.cross(L, e1)], 1)  # (3, 2)
        origin = rel[i] + 1e-3 * normal[i]
        ab = origin @ torch.as_tensor(basis, dtype=torch.float32)
        lo_ab, hi_ab = ab.amin(0).numpy().astype(np.float64), ab.amax(0).numpy().astype(np.float64)
        cell = np.maximum((hi_ab - lo_ab) / cells, 0.05)
        cab = (
            torch.floor((ab - torch.as_tensor(lo_ab, dtype=torch.float32)) / torch.as_tensor(cell, dtype=torch.float32))
            .to(torch.int64)
            .clamp(0, cells - 1)
        )
        tile = cab[:, 1] * cells + cab[:, 0]
        solids = _box_corners(*self._solids) @ basis  # (K, 8, 2)
        rect = np.concatenate(
            [
                solids[..., 0].min(1, keepdims=True),
                solids[..., 0].max(1, keepdims=True),
                solids[..., 1].min(1, keepdims=True),
                solids[..., 1].max(1, keepdims=True),
            ],
            1,
        )
        ca = np.floor((rect[:, :2] - lo_ab[0]) / cell[0]).astype(np.int64)
        cb = np.floor((rect[:, 2:] - lo_ab[1]) / cell[1]).astype(np.int64)
        keep = (ca[:, 1] >= 0) & (ca[:, 0] < cells) & (cb[:, 1] >= 0) & (cb[:, 0] < cells)
        # Only solids that reach above the lowest point can shade anything; kerbs' shadows are left out.
        keep &= (self._solids[1][:, 2] > float(origin[:, 2].min())) & self._casts_shadow
        ids = np.flatnonzero(keep)
        tile_rect = np.clip(np.concatenate([ca[ids], cb[ids]], 1), 0, cells - 1)
        prim, ray = _Bins(tile, cells * cells).expand(*_tile_pairs(tile_rect, ids, cells))
        d = torch.as_tensor(L, dtype=torch.float32).expand(len(prim), 3)
        o = take(origin, ray)
        blocked = torch.zeros(len(i), dtype=torch.bool)
        nb = int((prim < self.n_boxes).sum())
        if nb:
            inv = 1.0 / torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
            _, ok = self._slabs(prim[:nb], d[:nb], inv[:nb], o[:nb])
            blocked[ray[:nb][ok]] = True
        if nb < len(prim):
            _, ok = self._hit_spheres(prim[nb:], d[nb:], o[nb:])
            blocked[ray[nb:][ok]] = True
        lit[i] = (~blocked).to(torch.float32)
        return lit
