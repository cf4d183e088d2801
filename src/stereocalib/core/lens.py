"""Camera models of raw cameras, and the raw stereo rig: the one place for lens distortion (docs/design.md 1.8).

A :class:`Lens` maps the optical frame (x right, y down, z forward) to pixels (centres at integers, 1.3):
normalised coordinates x = X/Z, y = Y/Z are distorted to (xd, yd), then u = fx xd + u0, v = fy yd + v0.

- ``pinhole``: no distortion, xd = x.
- ``radtan`` (OpenCV's default model, COLMAP ``OPENCV`` / ``FULL_OPENCV``, ROS ``plumb_bob``, Kalibr ``radtan``):
  coefficients (k1, k2, p1, p2[, k3]) in OpenCV's D order; r² = x² + y²,
  xd = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²), yd likewise with p1 (r² + 2 y²) + 2 p2 x y.
- ``fisheye`` (OpenCV ``cv2.fisheye``, COLMAP ``OPENCV_FISHEYE``, Kalibr ``equidistant``): coefficients
  (k1, k2, k3, k4); θ = atan r, θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), (xd, yd) = (θd / r) (x, y).
  Only the front hemisphere (Z > 0) is modelled, as in OpenCV.

Undistortion inverts the distortion by Newton's method in float64 to 1e-10 (normalised units, about 1e-7 px);
a point that does not converge, or converges beyond the first fold of the distortion (where the map stops
being one-to-one), gives NaN.

A :class:`RawRig` is two lenses and the right camera's pose relative to the left in OpenCV's convention,
x_right = R x_left + T (optical frames, T in metres), the convention of ``cv2.stereoCalibrate`` and of the
OpenCV stereo files of ``stereocalib.io.opencv``. The rectified rig of :class:`~stereocalib.core.camera.StereoRig`
is the special case of one shared pinhole lens, R = I and T = (-baseline, 0, 0).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.errors import StereocalibError

MODELS = ("pinhole", "radtan", "fisheye")
#: Coefficient counts allowed per model (OpenCV D order).
COEFFICIENTS = {"pinhole": (0,), "radtan": (4, 5), "fisheye": (4,)}
#: COLMAP puts the top-left pixel's centre at (0.5, 0.5), we at (0, 0): cx = u0 + COLMAP_PIXEL_OFFSET.
COLMAP_PIXEL_OFFSET = 0.5
#: COLMAP model name -> (our model, number of COLMAP parameters). SIMPLE_* share one focal length; RADIAL models
#: are radtan without tangential terms; FULL_OPENCV's rational terms k4..k6 must be zero.
COLMAP_MODELS = {
    "SIMPLE_PINHOLE": ("pinhole", 3),
    "PINHOLE": ("pinhole", 4),
    "SIMPLE_RADIAL": ("radtan", 4),
    "RADIAL": ("radtan", 5),
    "OPENCV": ("radtan", 8),
    "FULL_OPENCV": ("radtan", 12),
    "OPENCV_FISHEYE": ("fisheye", 8),
}
#: Undistortion: Newton steps at most, and the convergence threshold in normalised units.
UNDISTORT_ITERATIONS = 50
UNDISTORT_TOLERANCE = 1e-10
#: Orthonormality tolerance of a rig's rotation matrix.
ROTATION_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Lens:
    """One raw camera: ``model`` (:data:`MODELS`), focal lengths fx, fy and principal point u0, v0 [px], and
    the distortion ``coefficients`` in OpenCV's D order (radtan (k1, k2, p1, p2[, k3]), fisheye (k1..k4))."""

    model: str
    fx: float
    fy: float
    u0: float
    v0: float
    coefficients: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            hint = " (a COLMAP name: use Lens.from_colmap)" if str(self.model).upper() in COLMAP_MODELS else ""
            raise StereocalibError(f"lens model {self.model!r}: choose one of {', '.join(MODELS)}{hint}")
        for name in ("fx", "fy", "u0", "v0"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or (name in ("fx", "fy") and value <= 0):
                what = "a positive focal length" if name in ("fx", "fy") else "a finite principal point"
                raise StereocalibError(f"lens {self.model}: {name} must be {what} in px, got {value}")
            object.__setattr__(self, name, value)
        coefficients = tuple(float(c) for c in np.asarray(self.coefficients, dtype=np.float64).reshape(-1))
        counts = COEFFICIENTS[self.model]
        if len(coefficients) not in counts:
            names = {"pinhole": "none", "radtan": "k1 k2 p1 p2 [k3]", "fisheye": "k1 k2 k3 k4"}[self.model]
            raise StereocalibError(
                f"lens {self.model}: takes {' or '.join(map(str, counts))} distortion coefficients ({names}, OpenCV D "
                f"order), got {len(coefficients)}"
            )
        if not all(math.isfinite(c) for c in coefficients):
            raise StereocalibError(f"lens {self.model}: distortion coefficients must be finite, got {coefficients}")
        object.__setattr__(self, "coefficients", coefficients)

    # --- OpenCV and COLMAP views ----------------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix [[fx, 0, u0], [0, fy, v0], [0, 0, 1]] (px)."""
        return np.array([[self.fx, 0.0, self.u0], [0.0, self.fy, self.v0], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        """OpenCV's distortion vector: radtan (k1, k2, p1, p2[, k3]), fisheye (k1, k2, k3, k4), pinhole 5 zeros."""
        return np.array(self.coefficients if self.coefficients else (0.0,) * 5)

    @classmethod
    def from_opencv(cls, K, D=None, model: str = "radtan") -> Lens:
        """The lens of an OpenCV camera matrix K (3x3, no skew) and distortion vector D (None: none).

        ``model`` "radtan" takes D of 4, 5, 8, 12 or 14 values (terms beyond k3 must be zero); "fisheye" 4;
        "pinhole" none or all zero."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or K[0, 1] != 0 or K[1, 0] != 0 or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
            raise StereocalibError(f"camera matrix {K.tolist()}: expected [[fx, 0, u0], [0, fy, v0], [0, 0, 1]]")
        d = np.zeros(0) if D is None else np.asarray(D, dtype=np.float64).reshape(-1)
        if model == "pinhole" or (model == "radtan" and len(d) > 5):
            keep = 0 if model == "pinhole" else 5
            if np.any(d[keep:] != 0):
                raise StereocalibError(
                    f"distortion {d.tolist()}: lens {model} takes "
                    + (
                        "no distortion"
                        if keep == 0
                        else "k1 k2 p1 p2 k3 only (rational and thin-prism terms must be 0)"
                    )
                )
            d = d[:keep]
        return cls(model, K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(d))

    @property
    def colmap_model(self) -> str:
        """The COLMAP camera model of this lens: PINHOLE, OPENCV (4 coefficients), FULL_OPENCV (5), OPENCV_FISHEYE."""
        if self.model == "pinhole":
            return "PINHOLE"
        if self.model == "fisheye":
            return "OPENCV_FISHEYE"
        return "OPENCV" if len(self.coefficients) == 4 else "FULL_OPENCV"

    @property
    def colmap_params(self) -> tuple[float, ...]:
        """COLMAP's parameters of :attr:`colmap_model` in its order: fx, fy, cx, cy, then the coefficients
        (FULL_OPENCV: k1 k2 p1 p2 k3 k4 k5 k6, the rational k4..k6 = 0); cx = u0 + 0.5 (COLMAP's pixel centres)."""
        extra = (0.0, 0.0, 0.0) if self.colmap_model == "FULL_OPENCV" else ()
        centre = (self.u0 + COLMAP_PIXEL_OFFSET, self.v0 + COLMAP_PIXEL_OFFSET)
        return (self.fx, self.fy, *centre, *self.coefficients, *extra)

    @classmethod
    def from_colmap(cls, model: str, params) -> Lens:
        """The lens of a COLMAP camera (``model`` a key of :data:`COLMAP_MODELS`, ``params`` in COLMAP's order)."""
        if model not in COLMAP_MODELS:
            raise StereocalibError(f"COLMAP camera model {model!r}: supported are {', '.join(COLMAP_MODELS)}")
        ours, count = COLMAP_MODELS[model]
        p = [float(x) for x in params]
        if len(p) != count:
            raise StereocalibError(f"COLMAP camera model {model}: takes {count} parameters, got {len(p)}")
        if model.startswith("SIMPLE_") or model == "RADIAL":
            fx = fy = p[0]
            cx, cy, rest = p[1], p[2], p[3:]
            rest = (rest + [0.0])[:2] + [0.0, 0.0] if ours == "radtan" else rest  # k1 [k2] -> k1 k2 p1 p2
        else:
            fx, fy, cx, cy, rest = p[0], p[1], p[2], p[3], p[4:]
        if model == "FULL_OPENCV":
            if any(rest[5:]):
                raise StereocalibError(f"COLMAP camera model FULL_OPENCV: rational terms k4 k5 k6 {rest[5:]} must be 0")
            rest = rest[:5]
        return cls(ours, fx, fy, cx - COLMAP_PIXEL_OFFSET, cy - COLMAP_PIXEL_OFFSET, tuple(rest))

    # --- image transforms (docs/design.md 1.3: the arithmetic is StereoRig's) ----------------------------------
    def _with_intrinsics(self, rig: StereoRig) -> Lens:
        return dataclasses.replace(self, fx=rig.fx, fy=rig.fy, u0=rig.u0, v0=rig.v0)

    def _as_rig(self) -> StereoRig:
        return StereoRig(fx=self.fx, fy=self.fy, u0=self.u0, v0=self.v0)

    def scaled(self, sx: float, sy: float | None = None) -> Lens:
        """The lens seen in an image resized by (sx, sy); the distortion acts on normalised coordinates and stays."""
        return self._with_intrinsics(self._as_rig().scaled(sx, sy))

    def resized(self, old_size: tuple[int, int], new_size: tuple[int, int]) -> Lens:
        """The lens for an image resized from (W, H) to (W', H')."""
        return self._with_intrinsics(self._as_rig().resized(old_size, new_size))

    def cropped(self, x0: float, y0: float) -> Lens:
        """The lens for a crop whose top-left pixel is (x0, y0) of the original image."""
        return self._with_intrinsics(self._as_rig().cropped(x0, y0))

    # --- distortion -------------------------------------------------------------------------------------------
    def _radtan(self) -> tuple[float, float, float, float, float]:
        k1, k2, p1, p2, *k3 = self.coefficients
        return k1, k2, p1, p2, (k3[0] if k3 else 0.0)

    def _radial(self, r2: np.ndarray) -> np.ndarray:
        """The radtan radial factor 1 + k1 r² + k2 r⁴ + k3 r⁶ at r² = ``r2``."""
        k1, k2, _, _, k3 = self._radtan()
        return 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))

    def distort(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Normalised undistorted (x, y) = (X/Z, Y/Z) -> distorted (xd, yd), float64 arrays (broadcast)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        if self.model == "pinhole":
            return x.copy(), y.copy()
        r2 = x * x + y * y
        if self.model == "radtan":
            _, _, p1, p2, _ = self._radtan()
            radial = self._radial(r2)
            return (
                x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            )
        r = np.sqrt(r2)
        theta_d = self._theta_d(np.arctan(r))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-12, theta_d / np.where(r > 1e-12, r, 1.0), 1.0)
        return x * scale, y * scale

    def _theta_d(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.coefficients
        t2 = theta * theta
        return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def undistort(self, xd, yd) -> tuple[np.ndarray, np.ndarray]:
        """Distorted normalised (xd, yd) -> undistorted (x, y) (module docstring); NaN where the distortion cannot
        be inverted (beyond the lens's one-to-one domain, :attr:`max_radius`)."""
        xd, yd = np.broadcast_arrays(np.asarray(xd, dtype=np.float64), np.asarray(yd, dtype=np.float64))
        if self.model == "pinhole":
            return xd.copy(), yd.copy()
        rd = np.hypot(xd, yd)
        with np.errstate(all="ignore"):
            if self.model == "fisheye":
                theta = _invert_increasing(self._theta_d, self._theta_d_slope, rd, math.atan(self.max_radius))
                scale = np.where(rd > 1e-12, np.tan(theta) / np.where(rd > 1e-12, rd, 1.0), 1.0)
                return xd * scale, yd * scale
            # The radial part first (a safe 1D root), then Newton on the full map from there (tangential terms).
            r = _invert_increasing(self._radial_r, self._radial_slope, rd, self.max_radius)
            scale = np.where(rd > 1e-12, r / np.where(rd > 1e-12, rd, 1.0), 1.0)
            x, y = xd * scale, yd * scale
            k1, k2, p1, p2, k3 = self._radtan()
            done = ~np.isfinite(x)
            for _ in range(UNDISTORT_ITERATIONS):
                ex, ey = self.distort(x, y)
                ex, ey = ex - xd, ey - yd
                r2 = x * x + y * y
                radial = self._radial(r2)
                dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d radial / d r²
                a = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x  # d xd / d x
                b = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y  # d xd / d y = d yd / d x
                d = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x  # d yd / d y
                det = a * d - b * b
                sx, sy = (d * ex - b * ey) / det, (a * ey - b * ex) / det
                x, y = np.where(done, x, x - sx), np.where(done, y, y - sy)
                done |= np.hypot(sx, sy) < UNDISTORT_TOLERANCE
                if done.all():
                    break
            ex, ey = self.distort(x, y)
            ok = done & (np.hypot(ex - xd, ey - yd) < 1e-9) & (det > 0) & (np.hypot(x, y) < self.max_radius)
        return np.where(ok, x, np.nan), np.where(ok, y, np.nan)

    def _radial_r(self, r: np.ndarray) -> np.ndarray:
        return r * self._radial(r * r)

    def _radial_slope(self, r: np.ndarray) -> np.ndarray:
        k1, k2, _, _, k3 = self._radtan()
        r2 = r * r
        return 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3))

    def _theta_d_slope(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.coefficients
        t2 = theta * theta
        return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))

    @property
    def max_radius(self) -> float:
        """The undistorted normalised radius sqrt(x² + y²) up to which the radial distortion increases from the
        centre (one-to-one): the first root of its slope; inf where it never folds (fisheye: also θ < 90 deg)."""
        if self.model == "pinhole":
            return math.inf
        if self.model == "radtan":
            k1, k2, _, _, k3 = self._radtan()
            slope = (7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0)  # d(r radial) / dr as a polynomial in s = r²
        else:
            k1, k2, k3, k4 = self.coefficients
            slope = (9.0 * k4, 7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0)  # d theta_d / d theta in s = theta²
        roots = np.roots(np.trim_zeros(np.array(slope), "f"))
        real = roots.real[(np.abs(roots.imag) < 1e-12) & (roots.real > 0)]
        s = float(real.min()) if len(real) else math.inf
        if self.model == "radtan":
            return math.sqrt(s)
        theta = min(math.sqrt(s), math.pi / 2)
        return math.inf if theta >= math.pi / 2 else math.tan(theta)

    # --- pixels -----------------------------------------------------------------------------------------------
    def project(self, points) -> np.ndarray:
        """Optical-frame points (N, 3) [any unit] -> pixels (N, 2) [px]; points with Z <= 0 give NaN."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(z > 0, 1.0 / np.where(z > 0, z, 1.0), np.nan)
        xd, yd = self.distort(p[:, 0] * inv, p[:, 1] * inv)
        return np.stack([self.fx * xd + self.u0, self.fy * yd + self.v0], axis=-1)

    def normalized(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (u, v) [px] -> undistorted normalised coordinates (X/Z, Y/Z); NaN outside the lens's domain."""
        u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
        return self.undistort((u - self.u0) / self.fx, (v - self.v0) / self.fy)

    def rays(self, u, v, unit: bool = False) -> np.ndarray:
        """Optical-frame directions (..., 3) of the rays through pixels (u, v): Z = 1 (so a point at depth Z is
        Z times the ray), or unit length with ``unit``; NaN outside the lens's domain."""
        x, y = self.normalized(u, v)
        ray = np.stack([x, y, np.ones_like(x)], axis=-1)
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True) if unit else ray


def _invert_increasing(f, slope, target: np.ndarray, bound: float) -> np.ndarray:
    """The root x in [0, bound) of f(x) = target for f increasing from f(0) = 0 (Newton steps kept inside a
    shrinking bracket, else bisection), to UNDISTORT_TOLERANCE; NaN where f stays below target on [0, bound)."""
    lo = np.zeros_like(target)
    if math.isinf(bound):  # f grows without bound: double until past the target
        hi = np.maximum(target, 1.0)
        for _ in range(64):
            short = f(hi) < target
            if not short.any():
                break
            hi = np.where(short, 2.0 * hi, hi)
    else:
        hi = np.full_like(target, bound)
    x = np.clip(target, lo, hi)
    done = np.zeros(target.shape, bool)
    for _ in range(4 * UNDISTORT_ITERATIONS):
        error = f(x) - target
        lo, hi = np.where(error < 0, x, lo), np.where(error > 0, x, hi)
        step = x - error / slope(x)
        step = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
        step = np.where(done | (error == 0), x, step)
        done |= np.abs(step - x) < UNDISTORT_TOLERANCE
        x = step
        if done.all():
            break
    return np.where(done & (np.abs(f(x) - target) < 1e-9) & (x < bound), x, np.nan)


@dataclass(frozen=True, eq=False)
class RawRig:
    """Two raw cameras of ``width`` x ``height`` px and the right camera's pose: x_right = R x_left + T (optical
    frames, T in metres; OpenCV's convention). Both lenses must be of one model (one cv2 rectification)."""

    left: Lens
    right: Lens
    R: np.ndarray
    T: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64)
        T = np.array(self.T, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise StereocalibError(f"rig rotation R must be a finite 3x3 matrix, got shape {R.shape}")
        if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
            raise StereocalibError("rig rotation R is not a rotation matrix (R^T R = I, det R = +1)")
        if T.shape != (3,) or not np.all(np.isfinite(T)):
            raise StereocalibError(f"rig translation T must be 3 finite values in metres, got {T.tolist()}")
        if self.left.model != self.right.model:
            raise StereocalibError(
                f"rig lenses {self.left.model} (left) and {self.right.model} (right): both cameras need one model"
            )
        for name in ("width", "height"):
            if int(getattr(self, name)) < 1:
                raise StereocalibError(f"rig {name} must be a positive number of px, got {getattr(self, name)}")
            object.__setattr__(self, name, int(getattr(self, name)))
        R.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "T", T)

    def check_image_size(self, size: tuple[int, int], what: str) -> None:
        """A one-line error unless an image of ``size`` (W, H) [px] is of the rig's size."""
        if tuple(size) != (self.width, self.height):
            raise StereocalibError(
                f"{what} is {size[0]}x{size[1]} px but the calibration is for {self.width}x{self.height}: a "
                "calibration of another camera mode or a resized image"
            )

    @property
    def model(self) -> str:
        """The lens model both cameras share."""
        return self.left.model

    @property
    def baseline(self) -> float:
        """Distance between the optical centres |T| [m]."""
        return float(np.linalg.norm(self.T))

    def stereo_rectify(self, alpha: float = 0.0) -> dict[str, np.ndarray]:
        """cv2.stereoRectify (cv2.fisheye.stereoRectify for fisheye lenses, ``alpha`` as its ``balance``) with
        CALIB_ZERO_DISPARITY: the rectifying rotations R1, R2 (3x3), projections P1, P2 (3x4) and Q (4x4), for
        rectified images of the raw size."""
        import cv2

        size = (self.width, self.height)
        args = (self.left.K, self.left.D, self.right.K, self.right.D, size, self.R, self.T.reshape(3, 1))
        if self.model == "fisheye":
            R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
                *args, flags=cv2.CALIB_ZERO_DISPARITY, newImageSize=size, balance=alpha
            )
        else:
            R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(*args, flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
        return {"R1": R1, "R2": R2, "P1": P1, "P2": P2, "Q": Q}

    def rectify_maps(self, alpha: float = 0.0) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """cv2.remap maps (map_x, map_y), float32 (H, W), of the left and the right camera for the rectification
        of :meth:`stereo_rectify`: rectified = cv2.remap(raw, map_x, map_y, interpolation)."""
        import cv2

        rect = self.stereo_rectify(alpha)
        size = (self.width, self.height)
        init = cv2.fisheye.initUndistortRectifyMap if self.model == "fisheye" else cv2.initUndistortRectifyMap
        return tuple(
            tuple(init(lens.K, lens.D, rect[r], rect[p], size, cv2.CV_32FC1))
            for lens, r, p in ((self.left, "R1", "P1"), (self.right, "R2", "P2"))
        )
