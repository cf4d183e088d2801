"""Batched ray casting of a street world on the CPU: analytic ray-plane, ray-box (slabs), ray-sphere.

Rays of a camera start at its centre, in the directions its :class:`~stereocalib.core.lens.Lens` gives each pixel
(exact distortion); they are cast in a world-aligned frame centred on the camera, so the scene is shifted once
per camera (float64 in numpy, then float32 tensors) and every ray origin is 0. Ray directions carry a camera-frame
x component of exactly 1, so the ray parameter t of a hit IS the depth x_cam along the optical axis (what the
disparity d = fx * b / x_cam needs), not the ray length.

Culling: every primitive is projected into the normalised image plane (its box corners, clipped at the near
plane), giving a conservative rectangle; rays are binned in tiles (a pinhole: TILE x TILE pixels; through a
distorting lens: a grid of the rays' angles atan(x), atan(y), which keeps rectangles rectangles) and each primitive
is tested only against the rays of the tiles its rectangle covers (one flat, vectorised list of (primitive, ray)
pairs).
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

from stereocalib.core.camera import OPTICAL_FROM_CAMERA
from stereocalib.core.lens import Lens
from stereocalib.synth import kernels
from stereocalib.synth.world import SIDEWALK, Prims

TILE = 4
NEAR = 1e-3
_NEAR32 = np.float32(NEAR)
_ID_BITS = kernels.ID_BITS
_EDGES = np.array([(i, i | bit) for bit in (1, 2, 4) for i in range(8) if not i & bit])


@dataclass(frozen=True)
class Camera:
    """A camera of the ray caster: world-from-camera rotation R (camera frame: x forward, y left, z up), centre
    C [m], its :class:`~stereocalib.core.lens.Lens` (pixel centres at integers) and image size (width, height) [px]."""

    R: np.ndarray
    C: np.ndarray
    lens: Lens
    width: int
    height: int

    def directions(self, u: Tensor, v: Tensor) -> Tensor:
        """World-axis directions (N, 3) float32 of the rays through pixels (u, v); camera-x component 1.

        A pinhole lens computes them in float32 as (1, -(u - u0) / fx, -(v - v0) / fy), the same bits as the
        renders made before lenses; any other lens through :meth:`Lens.rays` (float64, exact distortion)."""
        lens = self.lens
        if lens.model == "pinhole":
            d_cam = torch.stack([torch.ones_like(u), -(u - lens.u0) / lens.fx, -(v - lens.v0) / lens.fy], -1)
        else:
            ray = lens.rays(u.numpy(), v.numpy())  # optical frame, z = 1
            if not np.isfinite(ray).all():
                raise ValueError(f"pixels outside the one-to-one domain of {lens}")
            d_cam = torch.from_numpy((ray @ OPTICAL_FROM_CAMERA).astype(np.float32))  # optical -> camera frame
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
    """Bounding rectangles (K, 4) = (xmin, xmax, ymin, ymax) in the normalised image plane (optical x/z, y/z) of
    convex solids given by their 8 corners (K, 8, 3) relative to the camera centre, clipped at the near plane
    (NaN rows: entirely behind), and the smallest depth x_cam of each clipped solid (K,) (a lower bound of the
    depth of any of its hits). A pinhole projection of a convex solid is the hull of its corners' projections."""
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
    xn = np.where(ok, -pts[..., 1] / depth, np.nan)
    yn = np.where(ok, -pts[..., 2] / depth, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: solids entirely behind the camera
        rects = np.stack([np.nanmin(xn, 1), np.nanmax(xn, 1), np.nanmin(yn, 1), np.nanmax(yn, 1)], 1)
        zmin = np.nanmin(np.where(ok, pts[..., 0], np.nan), 1)
    return rects, zmin


class _PixelTiles:
    """Tiles of TILE x TILE pixel centres, for a pinhole camera: a solid's normalised rectangle maps to pixels
    by u = u0 + fx x, v = v0 + fy y."""

    def __init__(self, cam: Camera) -> None:
        self.cam = cam
        self.ntx, self.nty = -(-cam.width // TILE), -(-cam.height // TILE)

    def rects(self, rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(visible (K,), tile rectangles (K, 4) = tx0, tx1, ty0, ty1 inclusive) of normalised rectangles."""
        lens, W, H = self.cam.lens, self.cam.width, self.cam.height
        eps = 1e-3  # px: pixels whose centre can lie in the rectangle, ceil(umin) .. floor(umax)
        px = np.stack(
            [np.ceil(lens.u0 + lens.fx * rects[:, 0] - eps), np.floor(lens.u0 + lens.fx * rects[:, 1] + eps)], 1
        )
        py = np.stack(
            [np.ceil(lens.v0 + lens.fy * rects[:, 2] - eps), np.floor(lens.v0 + lens.fy * rects[:, 3] + eps)], 1
        )
        with np.errstate(invalid="ignore"):
            visible = (px[:, 1] >= 0) & (px[:, 0] <= W - 1) & (py[:, 1] >= 0) & (py[:, 0] <= H - 1)
            visible &= (px[:, 0] <= px[:, 1]) & (py[:, 0] <= py[:, 1])
        px = np.clip(np.nan_to_num(px), 0, W - 1).astype(np.int64) // TILE
        py = np.clip(np.nan_to_num(py), 0, H - 1).astype(np.int64) // TILE
        return visible, np.concatenate([px, py], 1)

    def rays(self, u: Tensor, v: Tensor, d: Tensor) -> Tensor:
        """Tile index (N,) of the rays through the pixel centres (u, v)."""
        return (v.to(torch.int64) // TILE) * self.ntx + u.to(torch.int64) // TILE


class _AngleTiles:
    """Tiles for a camera with distortion: a grid over the rays' horizontal and vertical angles atan(x), atan(y)
    (x, y the normalised optical coordinates), as many tiles as pixel tiles. The map from the normalised plane
    is monotone in each axis separately, so a solid's rectangle there stays a rectangle of angles: the culling
    is as exact as for a pinhole, whatever the distortion. The grid spans the rays of the image border, which
    bound every pixel's ray (the lens is one-to-one over the image)."""

    EPS = 1e-5  # rad: float32 directions differ from the float64 rectangles by ~1e-7

    def __init__(self, cam: Camera) -> None:
        self.cam = cam
        W, H = cam.width, cam.height
        self.ntx, self.nty = -(-W // TILE), -(-H // TILE)
        u = np.concatenate([np.arange(W), np.arange(W), np.zeros(H), np.full(H, W - 1)]).astype(np.float64)
        v = np.concatenate([np.zeros(W), np.full(W, H - 1), np.arange(H), np.arange(H)]).astype(np.float64)
        ray = cam.lens.rays(u, v)
        a, b = np.arctan(ray[:, 0]), np.arctan(ray[:, 1])
        self.lo = np.array([a.min(), b.min()]) - self.EPS
        self.cell = (np.array([a.max(), b.max()]) + self.EPS - self.lo) / np.array([self.ntx, self.nty])

    def _index(self, angle: np.ndarray, axis: int) -> np.ndarray:
        return np.floor((angle - self.lo[axis]) / self.cell[axis])

    def rects(self, rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(visible (K,), tile rectangles (K, 4) = tx0, tx1, ty0, ty1 inclusive) of normalised rectangles."""
        angles = np.arctan(rects)
        tx = np.stack([self._index(angles[:, 0] - self.EPS, 0), self._index(angles[:, 1] + self.EPS, 0)], 1)
        ty = np.stack([self._index(angles[:, 2] - self.EPS, 1), self._index(angles[:, 3] + self.EPS, 1)], 1)
        with np.errstate(invalid="ignore"):
            visible = (tx[:, 1] >= 0) & (tx[:, 0] <= self.ntx - 1) & (ty[:, 1] >= 0) & (ty[:, 0] <= self.nty - 1)
        tx = np.clip(np.nan_to_num(tx), 0, self.ntx - 1).astype(np.int64)
        ty = np.clip(np.nan_to_num(ty), 0, self.nty - 1).astype(np.int64)
        return visible, np.concatenate([tx, ty], 1)

    def rays(self, u: Tensor, v: Tensor, d: Tensor) -> Tensor:
        """Tile index (N,) of the rays of world directions d (N, 3) (camera-x component 1)."""
        d_cam = d.numpy().astype(np.float64) @ self.cam.R  # x forward = 1, y left, z up
        tx = np.clip(self._index(np.arctan(-d_cam[:, 1] / d_cam[:, 0]), 0), 0, self.ntx - 1).astype(np.int64)
        ty = np.clip(self._index(np.arctan(-d_cam[:, 2] / d_cam[:, 0]), 1), 0, self.nty - 1).astype(np.int64)
        return torch.from_numpy(ty * self.ntx + tx)


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    bits = np.arange(8)
    sel = np.stack([(bits >> k) & 1 for k in range(3)], 1).astype(bool)  # (8, 3)
    return np.where(sel[None], hi[:, None, :], lo[:, None, :])


_BIG = kernels.BIG


#: Depth tiers [m] of the base pass: nearer solids are cast first, then a farther solid is tested in a tile
#: only if some ray of that tile has nothing nearer than the solid's nearest depth.
TIERS = np.array([0.0, 10.0, 25.0, 60.0, 150.0, math.inf])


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
        self.tiles = _PixelTiles(cam) if cam.lens.model == "pinhole" else _AngleTiles(cam)
        self.ntx, self.nty = self.tiles.ntx, self.tiles.nty
        visible, tile_rect = self.tiles.rects(rects)
        self.ids = np.flatnonzero(visible & (np.linalg.norm(near_pt, axis=1) < far))
        self.zmin = zmin
        self.tile_rect = np.ascontiguousarray(tile_rect[self.ids])  # (K, 4) tx0, tx1, ty0, ty1 inclusive
        f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
        self._arrays = (f32(lo), f32(hi), f32(centre), f32(radius[:, 0]))  # the solids, as the kernels take them
        self.ground_z = float(-cam.C[2])

    def _ground_keys(self, d: Tensor) -> Tensor:
        t_ground = self.ground_z / d[:, 2]
        ground = (d[:, 2] < 0) & (t_ground > 0)
        return torch.where(
            ground,
            (t_ground.view(torch.int32).to(torch.int64) << _ID_BITS) | 1,
            torch.full((len(d),), _BIG, dtype=torch.int64),
        )

    def cast(self, u: Tensor, v: Tensor) -> Hits:
        """Cast the rays through the pixel centres (u, v) (integer-valued float32, N)."""
        d = self.cam.directions(u, v)
        key = self._ground_keys(d)
        tile = self.tiles.rays(u, v, d)
        kernels.nearest_tiled(
            key.numpy(),
            d.numpy(),
            tile.numpy(),
            self.ntx * self.nty,
            self.ntx,
            self.ids,
            self.tile_rect,
            self.zmin,
            TIERS,
            *self._arrays,
            self.n_boxes,
            _NEAR32,
        )
        return self._hits(key, d)

    def cast_candidates(self, u: Tensor, v: Tensor, cand: Tensor) -> Hits:
        """Cast rays through (u, v) against the ground and only the primitive ids ``cand`` (N, K) of each ray
        (ids < 2, i.e. sky and ground, are ignored): anti-aliasing rays near pixels already resolved."""
        d = self.cam.directions(u, v)
        key = self._ground_keys(d)
        kernels.nearest_candidates(
            key.numpy(), d.numpy(), cand.contiguous().numpy(), *self._arrays, self.n_boxes, _NEAR32
        )
        return self._hits(key, d)

    def _hits(self, key: Tensor, d: Tensor) -> Hits:
        t, pid, normal, rel = (
            torch.from_numpy(a)
            for a in kernels.resolve(key.numpy(), d.numpy(), np.float32(self.far), *self._arrays, self.n_boxes)
        )
        point = rel + torch.as_tensor(self.cam.C, dtype=torch.float32)
        return Hits(t=t, prim=pid, normal=normal, point=point, dirs=d, rel=rel)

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
        blocked = kernels.blocked_tiled(
            origin.contiguous().numpy(),
            L.astype(np.float32),
            tile.numpy(),
            cells * cells,
            cells,
            ids,
            tile_rect,
            *self._arrays,
            self.n_boxes,
            _NEAR32,
        )
        blocked = torch.from_numpy(blocked)
        lit[i] = (~blocked).to(torch.float32)
        return lit
