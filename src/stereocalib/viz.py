"""Pictures of a calibration: an overlay on the left image, and a coloured point cloud (docs/design.md section 5).

:func:`overlay` draws, on the left image, the horizon line the calibration implies (where it crosses the image and
means something: not for a scene that is not a road view with the network's pitch), the ground-plane inliers of
the pair's own stereo geometry (green), a disparity inset (top right) and a box with each parameter +- 1-sigma
and the warnings. :func:`point_cloud` turns the pair's SGBM disparity into vehicle-frame points (m) with their
colours; :func:`write_ply` writes them as a binary little-endian PLY (Open3D, MeshLab and CloudCompare read it).
Drawing uses OpenCV only (part of the core install).
"""

from __future__ import annotations

import math
import os

import numpy as np

from stereocalib.atomic import atomic_open
from stereocalib.core.camera import StereoRig
from stereocalib.core.params import ANGLES, RIG_FIELDS, UNITS
from stereocalib.inference.calibration import Calibration

#: Colours (RGB) of the overlay.
HORIZON, GROUND, TEXT, WARNING = (255, 64, 64), (0, 220, 90), (255, 255, 255), (255, 200, 0)


def horizon_line(
    rig: StereoRig, width: int, height: int | None = None
) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """The image row of the ground plane's vanishing line at the left and right borders (px), or None if not in
    view: behind the camera, or, given the image ``height``, above or below every row (a camera looking down at a
    table sees its horizon far above the image).

    Points far ahead on the ground, (D, Y, 0) with D >> Y, project onto it; two of them give the line.
    """
    far = 1e5 * max(rig.tz, 1.0)
    u, v, _ = rig.vehicle_to_pixel(np.array([far, far]), np.array([far * 0.2, -far * 0.2]), np.zeros(2))
    if not np.all(np.isfinite(u)) or abs(u[1] - u[0]) < 1e-9:
        return None
    slope = (v[1] - v[0]) / (u[1] - u[0])
    v_left, v_right = v[0] + slope * (0 - u[0]), v[0] + slope * (width - 1 - u[0])
    if height is not None and (max(v_left, v_right) < -0.5 or min(v_left, v_right) > height - 0.5):
        return None
    return (0, int(round(v_left))), (width - 1, int(round(v_right)))


def horizon_meaningful(calibration: Calibration) -> bool:
    """Whether the calibration's horizon says something: not when the pair check found a scene that is not a
    forward road view (``diagnostics["checks"]["scene"]``) and the pitch is still the network's road-view guess."""
    scene = calibration.diagnostics.get("checks", {}).get("scene", "road")
    return scene == "road" or calibration.diagnostics.get("source", {}).get("pitch", "network") != "network"


def ground_evidence(left: np.ndarray, right: np.ndarray, rig: StereoRig) -> tuple[np.ndarray, np.ndarray | None]:
    """The pair's SGBM disparity (px, NaN invalid) and the ground-plane inlier mask (None without a reliable fit)."""
    from stereocalib.refine.ground import fit_ground
    from stereocalib.refine.stereo import compute_disparity, max_disparity_from_rig

    disparity = compute_disparity(left, right, max_disparity=max_disparity_from_rig(rig))
    ground = fit_ground(disparity, rig)
    return disparity, ground.inliers if ground.reliable else None


def _colour_disparity(disparity: np.ndarray) -> np.ndarray:
    import cv2

    valid = np.isfinite(disparity)
    top = float(np.percentile(disparity[valid], 99)) if valid.any() else 1.0
    scaled = np.where(valid, np.clip(disparity / max(top, 1e-6), 0, 1) * 255, 0).astype(np.uint8)
    coloured = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)[..., ::-1]
    coloured[~valid] = 0
    return coloured


def summary_lines(calibration: Calibration) -> list[str]:
    """One line per parameter (angles in degrees), the HFoV, then the warnings."""
    lines = []
    for name in RIG_FIELDS:
        value, sigma = getattr(calibration.rig, name), calibration.sigma.get(name, math.nan)
        scale, unit = (math.degrees(1.0), "deg") if name in ANGLES else (1.0, UNITS[name])
        if not math.isfinite(value):
            continue
        sigma_text = f" +- {sigma * scale:.3g}" if math.isfinite(sigma) else ""
        lines.append(f"{name:<8} {value * scale:10.3f}{sigma_text} {unit}")
    lines.append(f"{'hfov':<8} {calibration.hfov_deg:10.2f} deg")
    return lines


def overlay(left: np.ndarray, right: np.ndarray, calibration: Calibration) -> np.ndarray:
    """The left image (H, W, 3 uint8 RGB) with the horizon, ground inliers, a disparity inset and the numbers."""
    import cv2

    image = np.ascontiguousarray(left.copy())
    H, W = image.shape[:2]
    disparity, inliers = ground_evidence(left, right, calibration.rig)
    if inliers is not None:
        image[inliers] = (0.55 * image[inliers] + 0.45 * np.array(GROUND)).astype(np.uint8)
    line = horizon_line(calibration.rig, W, H) if horizon_meaningful(calibration) else None
    thickness = max(1, W // 400)
    if line is not None:
        cv2.line(image, line[0], line[1], HORIZON, thickness, cv2.LINE_AA)
    inset_w = max(W // 4, 16)
    inset_h = max(int(round(inset_w * H / W)), 8)
    inset = cv2.resize(_colour_disparity(disparity), (inset_w, inset_h), interpolation=cv2.INTER_NEAREST)
    image[:inset_h, W - inset_w :] = inset
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, max(0.3, W / 1800)
    step = int(22 * scale / 0.6)
    lines = [(t, TEXT) for t in summary_lines(calibration)] + [(f"! {w}", WARNING) for w in calibration.warnings]
    box_h = step * len(lines) + step // 2
    box_w = min(W, int(max(cv2.getTextSize(t, font, scale, 1)[0][0] for t, _ in lines) + step))
    shade = image[:box_h, :box_w].astype(np.float32) * 0.35
    image[:box_h, :box_w] = shade.astype(np.uint8)
    for i, (text, colour) in enumerate(lines):
        cv2.putText(image, text, (step // 3, step * (i + 1)), font, scale, colour, 1, cv2.LINE_AA)
    return image


def point_cloud(left: np.ndarray, right: np.ndarray, rig: StereoRig, max_depth: float = 60.0):
    """(N, 3) vehicle-frame points (m) and (N, 3) uint8 colours of the pair's valid disparities within max_depth."""
    disparity, _ = ground_evidence(left, right, rig)
    v, u = np.nonzero(np.isfinite(disparity) & (disparity > 0))
    d = disparity[v, u]
    points = np.stack(rig.pixel_to_vehicle(u.astype(np.float64), v.astype(np.float64), d.astype(np.float64)), -1)
    depth = rig.fx * rig.baseline / d
    keep = np.isfinite(points).all(1) & (depth <= max_depth)
    return points[keep].astype(np.float32), left[v[keep], u[keep]].astype(np.uint8)


def write_ply(path: str | os.PathLike, points: np.ndarray, colours: np.ndarray) -> None:
    """A binary little-endian PLY of float32 x, y, z and uchar red, green, blue, written atomically."""
    vertex = np.empty(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                          ("red", "u1"), ("green", "u1"), ("blue", "u1")])  # fmt: skip
    vertex["x"], vertex["y"], vertex["z"] = points[:, 0], points[:, 1], points[:, 2]
    vertex["red"], vertex["green"], vertex["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment stereocalib: vehicle frame (x forward, y left, z up), metres\n"
        f"element vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with atomic_open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(vertex.tobytes())


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Points and colours of a PLY written by :func:`write_ply` (for tests and round trips)."""
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    count = int(next(line.split()[2] for line in data[:end].decode().splitlines() if line.startswith("element")))
    vertex = np.frombuffer(data[end:], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                              ("red", "u1"), ("green", "u1"), ("blue", "u1")], count=count)  # fmt: skip
    return np.stack([vertex["x"], vertex["y"], vertex["z"]], 1), np.stack(
        [vertex["red"], vertex["green"], vertex["blue"]], 1
    )
