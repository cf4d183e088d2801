"""`StereoRig`: one rectified stereo rig's calibration in the project's frames (docs/design.md section 1).

Pixel convention: pixel centres sit at integer coordinates (column u = 0 is the centre of the first
column), so an image of width W spans u in [-0.5, W - 0.5]. Resizing by sx maps u -> (u + 0.5) sx - 0.5.
Unknown values are NaN (e.g. KITTI gives no mount pitch); NaN propagates through every method.
This class is plain numpy float64; :mod:`stereocalib.core.geometry` holds the batched torch versions.

Mirroring (:meth:`StereoRig.mirrored`). Flipping both images left-right and swapping them is again a rectified
pair: what the mirror image of the rig sees in the mirror image of the world (vehicle frame reflected by
M = diag(1, -1, 1)). The new left camera is the mirror of the old *right* camera, so for images W px wide:
fx, fy, v0, baseline, pitch are unchanged; u0 -> W - 1 - u0; R' = M R M (yaw -> -yaw, roll -> -roll); the
position t' = M t + b R' (0, 1, 0) (with yaw = roll = 0: ty -> b - ty). A left-image pixel (u, v) with disparity
d moves to (W - 1 - u + d, v) with the same d; its 3D point (X, Y, Z) becomes (X, -Y, Z).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from stereocalib.core.params import RIG_FIELDS

NAN = float("nan")


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Our camera frame (x forward, y left, z up) -> the optical frame of OpenCV, KITTI, ROS (x right, y down, z forward).
OPTICAL_FROM_CAMERA = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def euler_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """(pitch, yaw, roll) in rad of a rotation R = Rz(yaw) Ry(pitch) Rx(roll) (the inverse of StereoRig.rotation)."""
    pitch = -math.asin(float(np.clip(R[2, 0], -1.0, 1.0)))
    return pitch, math.atan2(float(R[1, 0]), float(R[0, 0])), math.atan2(float(R[2, 1]), float(R[2, 2]))


def hfov(fx, width):
    """Horizontal field of view 2 atan(W / 2 fx) in radians (fx, W in px; numpy arrays or floats).

    fx <= 0 has no field of view: NaN. The torch version is :func:`stereocalib.core.geometry.fx_to_hfov`.
    """
    fx, width = np.asarray(fx, dtype=np.float64), np.asarray(width, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(fx > 0, 2.0 * np.arctan(width / (2.0 * np.where(fx > 0, fx, 1.0))), np.nan)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class StereoRig:
    """Rectified stereo rig: left-camera intrinsics (px), baseline (m) and mount pose in the vehicle frame.

    fx, fy, u0, v0 in pixels at the image's own resolution; baseline, tx, ty, tz in metres (tz = height of
    the left camera above the ground); pitch, yaw, roll in radians, positive pitch tilts the optical axis
    down. The right camera sits at y_cam = -baseline in the left camera's frame.
    """

    fx: float = NAN
    fy: float = NAN
    u0: float = NAN
    v0: float = NAN
    baseline: float = NAN
    tx: float = NAN
    ty: float = NAN
    tz: float = NAN
    pitch: float = NAN
    yaw: float = NAN
    roll: float = NAN
    #: What a calibration file held beyond the rig (image size, unknown JSON keys), read-only; see stereocalib.io.
    extra: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in RIG_FIELDS:
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "extra", MappingProxyType(dict(self.extra)))

    # --- plain data --------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, float]:
        """The section-1 fields as a dict (NaN where unknown)."""
        return {name: getattr(self, name) for name in RIG_FIELDS}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> StereoRig:
        """Build from a mapping with any subset of the section-1 field names (missing -> NaN)."""
        return cls(**{k: float(values[k]) for k in RIG_FIELDS if k in values and values[k] is not None})

    def replace(self, **changes: float) -> StereoRig:
        return dataclasses.replace(self, **changes)

    def known(self) -> dict[str, bool]:
        """Which fields are known (finite)."""
        return {k: math.isfinite(v) for k, v in self.to_dict().items()}

    # --- geometry ----------------------------------------------------------------------------------------
    def rotation(self) -> np.ndarray:
        """Vehicle-from-camera rotation R = Rz(yaw) Ry(pitch) Rx(roll) (3x3); unknown yaw/roll count as 0."""
        yaw = 0.0 if math.isnan(self.yaw) else self.yaw
        roll = 0.0 if math.isnan(self.roll) else self.roll
        return _rz(yaw) @ _ry(self.pitch) @ _rx(roll)

    def translation(self) -> np.ndarray:
        return np.array([self.tx, self.ty, self.tz])

    def intrinsic_matrix(self) -> np.ndarray:
        """K = [[fx, 0, u0], [0, fy, v0], [0, 0, 1]] in the usual right-down-forward optical frame."""
        return np.array([[self.fx, 0.0, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])

    def pixel_to_camera(self, u, v, d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v) [px] and disparity d [px] -> (x_cam, y_cam, z_cam) [m]; d <= 0 gives NaN."""
        u, v, d = (np.asarray(a, dtype=np.float64) for a in (u, v, d))
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(d > 0, self.fx * self.baseline / np.where(d > 0, d, 1.0), np.nan)
        # Optical frame (right, down, forward) -> camera frame (forward, left, up).
        ray = np.stack([(u - self.u0) / self.fx, (v - self.v0) / self.fy, np.ones_like(u)], axis=-1)
        optical = ray * depth[..., None]
        return optical[..., 2], -optical[..., 0], -optical[..., 1]

    def pixel_to_vehicle(self, u, v, d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, d) in pixels -> (X, Y, Z) in metres, vehicle frame; d <= 0 gives NaN."""
        cam = np.stack(self.pixel_to_camera(u, v, d), axis=-1)
        world = cam @ self.rotation().T + self.translation()
        return world[..., 0], world[..., 1], world[..., 2]

    def vehicle_to_camera(self, X, Y, Z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.stack([np.asarray(a, dtype=np.float64) for a in (X, Y, Z)], axis=-1) - self.translation()
        cam = p @ self.rotation()
        return cam[..., 0], cam[..., 1], cam[..., 2]

    def vehicle_to_pixel(self, X, Y, Z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, Y, Z) in metres, vehicle frame -> (u, v) in px and disparity d in px (points behind: NaN)."""
        x, y, z = self.vehicle_to_camera(X, Y, Z)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(x > 0, 1.0 / np.where(x > 0, x, 1.0), np.nan)
        return self.u0 - self.fx * y * inv, self.v0 - self.fy * z * inv, self.fx * self.baseline * inv

    def ground_disparity(self, u, v):
        """Disparity (px) at pixels (u, v) of the ground plane Z = 0 seen by the rig; NaN above the horizon.

        The ray x_cam (1, -(u - u0) / fx, -(v - v0) / fy) meets the ground where tz + x_cam (R[2] . ray) = 0, so
        x_cam = -tz / (R[2] . ray) and d = fx baseline / x_cam. Arrays broadcast; a scalar in gives a float.
        """
        u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
        r = self.rotation()[2]
        along = r[0] - r[1] * (u - self.u0) / self.fx - r[2] * (v - self.v0) / self.fy
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(along != 0, -self.tz / np.where(along != 0, along, 1.0), np.nan)
            out = np.where(depth > 0, self.fx * self.baseline / np.where(depth > 0, depth, 1.0), np.nan)
        return float(out) if out.ndim == 0 else out

    def hfov(self, width: float) -> float:
        """Horizontal field of view 2 atan(W / 2 fx), radians (see :func:`hfov`)."""
        return hfov(self.fx, width)

    def vfov(self, height: float) -> float:
        """Vertical field of view 2 atan(H / 2 fy), radians."""
        return hfov(self.fy, height)

    # --- image transforms --------------------------------------------------------------------------------
    def scaled(self, sx: float, sy: float | None = None) -> StereoRig:
        """The rig seen in an image resized by (sx, sy) (new size = old size * s); disparity scales by sx."""
        sy = sx if sy is None else sy
        return self.replace(
            fx=self.fx * sx, fy=self.fy * sy, u0=(self.u0 + 0.5) * sx - 0.5, v0=(self.v0 + 0.5) * sy - 0.5
        )

    def resized(self, old_size: tuple[int, int], new_size: tuple[int, int]) -> StereoRig:
        """The rig for an image resized from (W, H) to (W', H')."""
        return self.scaled(new_size[0] / old_size[0], new_size[1] / old_size[1])

    def cropped(self, x0: float, y0: float) -> StereoRig:
        """The rig for a crop whose top-left pixel is (x0, y0) of the original image."""
        return self.replace(u0=self.u0 - x0, v0=self.v0 - y0)

    def mirrored(self, width: int) -> StereoRig:
        """The rig of the mirrored-and-swapped pair of images ``width`` px wide (module docstring)."""
        mirrored = self.replace(u0=width - 1 - self.u0, yaw=-self.yaw, roll=-self.roll)
        y_axis = mirrored.rotation()[:, 1]  # the new left camera's y_cam (left) axis in the vehicle frame
        t = np.array([self.tx, -self.ty, self.tz]) + self.baseline * y_axis
        return mirrored.replace(tx=float(t[0]), ty=float(t[1]), tz=float(t[2]))
