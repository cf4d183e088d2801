"""Rectification of a raw rig's images with its calibration (issue 31; docs/design.md section 6): OpenCV's
stereoRectify (fisheye: cv2.fisheye.stereoRectify) with zero disparity at infinity, both views remapped, and the
rectified rig as a :class:`~stereocalib.core.camera.StereoRig` that every rectified-pair command reads."""

from __future__ import annotations

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.core.lens import RawRig
from stereocalib.errors import StereocalibError


class Rectifier:
    """The rectification of ``rig`` (``alpha``: 0 keeps only valid pixels, 1 keeps every raw pixel; OpenCV's
    meaning): :meth:`pair` remaps a raw pair, :attr:`rectified` is the rectified rig (fx = fy, u0, v0 from P1,
    baseline = -P2[0, 3] / P2[0, 0] in T's unit, disparity offset 0)."""

    def __init__(self, rig: RawRig, alpha: float = 0.0) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise StereocalibError(f"rectification alpha {alpha}: must be between 0 and 1")
        self.rig = rig
        rect = rig.stereo_rectify(alpha)
        self.maps = rig.rectify_maps(alpha)
        P1, P2 = rect["P1"], rect["P2"]
        self.rectified = StereoRig(
            fx=float(P1[0, 0]), fy=float(P1[1, 1]), u0=float(P1[0, 2]), v0=float(P1[1, 2]),
            baseline=float(-P2[0, 3] / P2[0, 0]), extra={"image_width": rig.width, "image_height": rig.height},
        )  # fmt: skip
        self.rotations = rect["R1"], rect["R2"]

    def pair(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A raw pair (H, W[, C] arrays of the rig's size) rectified (bilinear)."""
        import cv2

        out = []
        for image, (map_x, map_y), what in zip((left, right), self.maps, ("left image", "right image")):
            self.rig.check_image_size((image.shape[1], image.shape[0]), what)
            out.append(cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
        return out[0], out[1]
