"""Batched, differentiable camera geometry in PyTorch (docs/design.md section 1; paper Eq. 4a-5c generalised).

Frames: camera x_cam along the optical axis (depth), y_cam left, z_cam up; vehicle x forward, y left, z up;
metres. Pixels: u right, v down, pixel centres at integer coordinates. Angles in radians, positive pitch tilts
the optical axis down. Every function broadcasts over any leading batch shape and works in float32 and
float64. The vehicle-from-camera rotation is R = Rz(yaw) Ry(pitch) Rx(roll).

Division by disparity is guarded: by default a disparity <= 0 raises ``ValueError``; with ``min_disparity``
given (training losses) it is clamped to that value so no inf or NaN reaches the optimiser.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

Number = float | Tensor


def _t(x: Number, like: Tensor) -> Tensor:
    return x if isinstance(x, Tensor) else torch.as_tensor(x, dtype=like.dtype, device=like.device)


def rotation_matrix(pitch: Tensor, yaw: Number = 0.0, roll: Number = 0.0) -> Tensor:
    """Vehicle-from-camera rotation R = Rz(yaw) Ry(pitch) Rx(roll), shape (..., 3, 3)."""
    yaw, roll = _t(yaw, pitch), _t(roll, pitch)
    pitch, yaw, roll = torch.broadcast_tensors(pitch, yaw, roll)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    cr, sr = torch.cos(roll), torch.sin(roll)
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def guard_disparity(d: Tensor, min_disparity: float | None = None) -> Tensor:
    """Return ``d`` safe to divide by: clamped to ``min_disparity`` if given, else checked to be > 0."""
    if min_disparity is not None:
        return d.clamp(min=min_disparity)
    if bool((d <= 0).any()):
        raise ValueError(
            "disparity must be > 0 to back-project (got a value <= 0); mask invalid pixels first or pass min_disparity"
        )
    return d


def pixel_to_camera(
    u: Tensor,
    v: Tensor,
    d: Tensor,
    fx: Number,
    fy: Number,
    u0: Number,
    v0: Number,
    baseline: Number,
    *,
    min_disparity: float | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Paper Eq. 4a-4c: pixel (u, v) [px] with disparity d [px] -> (x_cam, y_cam, z_cam) [m]."""
    d = guard_disparity(d, min_disparity)
    x_cam = fx * baseline / d
    y_cam = -(x_cam / fx) * (u - u0)
    z_cam = (x_cam / fy) * (v0 - v)
    return x_cam, y_cam, z_cam


def camera_to_vehicle(
    x_cam: Tensor,
    y_cam: Tensor,
    z_cam: Tensor,
    tx: Number,
    ty: Number,
    tz: Number,
    pitch: Tensor,
    yaw: Number = 0.0,
    roll: Number = 0.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """Paper Eq. 5a-5c generalised with yaw and roll: [X Y Z] = R [x_cam y_cam z_cam] + [tx ty tz] (m)."""
    R = rotation_matrix(_t(pitch, x_cam), yaw, roll)
    p = torch.stack(torch.broadcast_tensors(x_cam, y_cam, z_cam), dim=-1)
    q = (R @ p.unsqueeze(-1)).squeeze(-1)
    return q[..., 0] + tx, q[..., 1] + ty, q[..., 2] + tz


def vehicle_to_camera(
    X: Tensor,
    Y: Tensor,
    Z: Tensor,
    tx: Number,
    ty: Number,
    tz: Number,
    pitch: Tensor,
    yaw: Number = 0.0,
    roll: Number = 0.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """Inverse of :func:`camera_to_vehicle`: [x y z]_cam = R^T ([X Y Z] - t)."""
    R = rotation_matrix(_t(pitch, X), yaw, roll)
    p = torch.stack(torch.broadcast_tensors(X - tx, Y - ty, Z - tz), dim=-1)
    q = (R.transpose(-1, -2) @ p.unsqueeze(-1)).squeeze(-1)
    return q[..., 0], q[..., 1], q[..., 2]


def camera_to_pixel(
    x_cam: Tensor,
    y_cam: Tensor,
    z_cam: Tensor,
    fx: Number,
    fy: Number,
    u0: Number,
    v0: Number,
    baseline: Number,
) -> tuple[Tensor, Tensor, Tensor]:
    """Pinhole projection: u = u0 - fx y/x, v = v0 - fy z/x, d = fx b / x (px). Points need x_cam > 0."""
    u = u0 - fx * y_cam / x_cam
    v = v0 - fy * z_cam / x_cam
    d = fx * baseline / x_cam
    return u, v, d


def pixel_to_vehicle(
    u: Tensor,
    v: Tensor,
    d: Tensor,
    fx: Number,
    fy: Number,
    u0: Number,
    v0: Number,
    baseline: Number,
    tx: Number,
    ty: Number,
    tz: Number,
    pitch: Tensor,
    yaw: Number = 0.0,
    roll: Number = 0.0,
    *,
    min_disparity: float | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Pixel and disparity -> vehicle-frame point (X, Y, Z) in metres (paper Eq. 4a-5c)."""
    cam = pixel_to_camera(u, v, d, fx, fy, u0, v0, baseline, min_disparity=min_disparity)
    return camera_to_vehicle(*cam, tx, ty, tz, pitch, yaw, roll)


def vehicle_to_pixel(
    X: Tensor,
    Y: Tensor,
    Z: Tensor,
    fx: Number,
    fy: Number,
    u0: Number,
    v0: Number,
    baseline: Number,
    tx: Number,
    ty: Number,
    tz: Number,
    pitch: Tensor,
    yaw: Number = 0.0,
    roll: Number = 0.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """Vehicle-frame point (m) -> pixel (u, v) and rectified disparity d (px)."""
    cam = vehicle_to_camera(X, Y, Z, tx, ty, tz, pitch, yaw, roll)
    return camera_to_pixel(*cam, fx, fy, u0, v0, baseline)


def pixel_grid(height: int, width: int, *, dtype=torch.float32, device=None) -> tuple[Tensor, Tensor]:
    """Pixel-centre coordinates (u, v), each (H, W): u = column index, v = row index."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return u, v


def disparity_to_points(
    disparity: Tensor,
    fx: Number,
    fy: Number,
    u0: Number,
    v0: Number,
    baseline: Number,
    tx: Number | None = None,
    ty: Number = 0.0,
    tz: Number = 0.0,
    pitch: Number = 0.0,
    yaw: Number = 0.0,
    roll: Number = 0.0,
) -> tuple[Tensor, Tensor]:
    """Disparity map (..., H, W) [px] -> points (..., H, W, 3) [m] and a validity mask (..., H, W).

    Camera frame when ``tx`` is None, else the vehicle frame. Pixels with disparity <= 0 or non-finite are
    invalid: their points are NaN. Per-sample parameters of shape (...) broadcast over H and W.
    """
    H, W = disparity.shape[-2:]
    u, v = pixel_grid(H, W, dtype=disparity.dtype, device=disparity.device)

    def per_pixel(x: Number) -> Number:
        return x[..., None, None] if isinstance(x, Tensor) and x.dim() > 0 else x

    valid = torch.isfinite(disparity) & (disparity > 0)
    d = torch.where(valid, disparity, torch.ones_like(disparity))
    cam = pixel_to_camera(u, v, d, *(per_pixel(p) for p in (fx, fy, u0, v0, baseline)))
    if tx is not None:
        pose = [per_pixel(_t(p, disparity)) for p in (tx, ty, tz, pitch, yaw, roll)]
        cam = camera_to_vehicle(*cam, *pose)
    pts = torch.stack(torch.broadcast_tensors(*cam), dim=-1)
    pts = torch.where(valid[..., None], pts, torch.full_like(pts, float("nan")))
    return pts, valid


def fx_to_hfov(fx: Tensor, width: Number) -> Tensor:
    """Horizontal field of view H = 2 atan(W / (2 fx)), radians."""
    return 2.0 * torch.atan(width / (2.0 * fx))


def hfov_to_fx(hfov: Tensor, width: Number) -> Tensor:
    """Focal length (px) for a horizontal field of view (rad) at image width W (px)."""
    return width / (2.0 * torch.tan(hfov / 2.0))


def deg(x: Tensor | float) -> Tensor | float:
    """Radians -> degrees (for the edges only: tables and CLI text)."""
    return x * (180.0 / math.pi)
