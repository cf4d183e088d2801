"""KITTI: raw drives, stereo 2015 and odometry, read with :func:`stereocalib.io.kitti.read`.

Layouts (as unpacked from cvlibs.net)::

    raw:       <root>/<date>/calib_cam_to_cam.txt              P_rect_00 .. P_rect_03
               <root>/<date>/<date>_drive_<nnnn>_sync/image_02/data/<frame>.png   (left; image_03 right)
    2015:      <root>/training/image_2/<nnnnnn>_10.png, image_3/, disp_occ_0/ (uint16, d = p / 256, 0 invalid),
               <root>/training/calib_cam_to_cam/<nnnnnn>.txt   (from data_scene_flow_calib.zip)
    odometry:  <root>/sequences/<nn>/calib.txt                 P0 .. P3
               <root>/sequences/<nn>/image_2/<frame>.png       (left; image_3 right)

The rig: fx, fy, u0, v0 and baseline from the rectified projections of the colour pair (cameras 2, 3; the
grey pair 0, 1 with ``cameras=(0, 1)`` for raw and odometry). KITTI's files give no mount pose, so tx, ty, tz,
pitch, yaw, roll are NaN, unless an odometry-style calib file also holds the road benchmark's
``Tr_cam_to_road`` (with ``R0_rect``): then height tz, pitch and roll come from it (:func:`road_mount`).
The raw root may also be one date folder or one drive folder; the odometry root may be ``sequences/`` or
one sequence folder. KITTI 2015 yields the ``_10`` frames (those with ground truth);
``split`` is ``training`` or ``testing`` (no disparity), None for both.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from stereocalib.core.camera import StereoRig
from stereocalib.datasets.base import Frame, StereoDataset, index_files, pair_files, read_disparity_png, require_dir
from stereocalib.errors import StereocalibError
from stereocalib.io import kitti, parse_numbers, read_text

CAMERA_PAIRS = ((2, 3), (0, 1))

#: KITTI's rectified optical frame (x right, y down, z forward; also the road frame's axes) -> our camera and
#: vehicle frames (x forward, y left, z up).
_FLU_FROM_RDF = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def road_mount(fields: dict[str, list[str]], camera: int, source: str) -> dict[str, float]:
    """Height tz [m], pitch and roll [rad] of rectified camera ``camera`` from the road benchmark's calib.

    ``Tr_cam_to_road`` (3x4) maps camera-0 coordinates (unrectified, x right, y down, z forward) to the road
    frame, whose road surface is y = 0 with y pointing down; a rectified point X_rect maps to the road
    through R0_rect^T. The camera's centre is -K^-1 P[:, 3] in the rectified frame. Yaw and the horizontal
    position are relative to the fitted road frame, not to a vehicle, so they stay unknown.
    """
    tr = np.array(parse_numbers(fields["Tr_cam_to_road"], source, "Tr_cam_to_road", 12)).reshape(3, 4)
    if "R0_rect" not in fields:
        raise StereocalibError(f"{source}: has Tr_cam_to_road but no R0_rect (a road benchmark calib has both)")
    r0 = np.array(parse_numbers(fields["R0_rect"], source, "R0_rect", 9)).reshape(3, 3)
    p = np.array(parse_numbers(fields[f"P{camera}"], source, f"P{camera}", 12)).reshape(3, 4)
    road_from_rect = tr[:, :3] @ r0.T
    centre = road_from_rect @ -np.linalg.solve(p[:, :3], p[:, 3]) + tr[:, 3]
    r = _FLU_FROM_RDF @ road_from_rect @ _FLU_FROM_RDF.T  # vehicle-from-camera, R = Rz Ry(pitch) Rx(roll)
    return {"tz": float(-centre[1]), "pitch": float(np.arcsin(-r[2, 0])), "roll": float(np.arctan2(r[2, 1], r[2, 2]))}


class _KittiDataset(StereoDataset):
    """Shared: the camera pair option and calibration through :mod:`stereocalib.io.kitti`."""

    def __init__(
        self,
        root: str | Path,
        split: str | None = None,
        synth_right: bool = False,
        cameras: tuple[int, int] = (2, 3),
    ) -> None:
        cameras = tuple(cameras)
        if cameras not in CAMERA_PAIRS:
            raise StereocalibError(f"{self.kind}: cameras must be (2, 3) (colour) or (0, 1) (grey), got {cameras}")
        self.cameras = cameras
        super().__init__(root, split=split, synth_right=synth_right)

    def _parse_calib(self, path: Path) -> StereoRig:
        if not path.is_file():
            raise StereocalibError(f"{path}: missing KITTI calibration file; restore it from the calib download")
        rig = kitti.read(path, cameras=self.cameras)
        fields = kitti.parse_fields(read_text(path), str(path))
        if "Tr_cam_to_road" in fields and f"P{self.cameras[0]}" in fields:
            rig = rig.replace(**road_mount(fields, self.cameras[0], str(path)))
        return rig

    def _pairs(self, left_dir: Path, right_dir: Path, suffix: str = ".png") -> list[tuple[str, Path, Path]]:
        require_dir(left_dir, f"left images of camera {self.cameras[0]}")
        require_dir(right_dir, f"right images of camera {self.cameras[1]}")
        return pair_files(index_files(left_dir, suffix), index_files(right_dir, suffix), left_dir, right_dir)


class KittiRaw(_KittiDataset):
    """KITTI raw synced+rectified drives (no disparity, no splits)."""

    kind = "kitti-raw"
    layout = "<date>/calib_cam_to_cam.txt and <date>/<date>_drive_*_sync/image_02/data/*.png"

    def _drives(self) -> list[tuple[Path, Path]]:
        """(date folder, drive folder) of every drive under root."""
        if (self.root.parent / "calib_cam_to_cam.txt").is_file() and self.root.name.endswith("_sync"):
            return [(self.root.parent, self.root)]
        dates = (
            [self.root]
            if (self.root / "calib_cam_to_cam.txt").is_file()
            else sorted(p for p in self.root.iterdir() if (p / "calib_cam_to_cam.txt").is_file())
        )
        return [(date, drive) for date in dates for drive in sorted(date.glob("*_drive_*_sync")) if drive.is_dir()]

    def _index(self) -> Iterable[Frame]:
        left, right = (f"image_{c:02d}" for c in self.cameras)
        for date, drive in self._drives():
            calib = date / "calib_cam_to_cam.txt"
            self.calibration(calib)
            for key, lp, rp in self._pairs(drive / left / "data", drive / right / "data"):
                yield Frame(
                    id=f"{drive.name}/{key}",
                    left=lp,
                    right=rp,
                    disparity=None,
                    calib=calib,
                    meta={"date": date.name, "drive": drive.name, "episode": drive.name},
                )


class Kitti2015(_KittiDataset):
    """KITTI stereo 2015 (``_10`` frames); ``split`` = training (with disp_occ_0) or testing."""

    kind = "kitti-2015"
    splits = ("training", "testing")
    layout = "training/image_2/*_10.png, image_3/, disp_occ_0/ and calib_cam_to_cam/"

    def __init__(self, root: str | Path, split: str | None = None, synth_right: bool = False) -> None:
        super().__init__(root, split=split, synth_right=synth_right, cameras=(2, 3))

    def _index(self) -> Iterable[Frame]:
        if (self.root / "image_2").is_dir():
            folders = [self.root]  # root is one split folder
        else:
            names = [self.split] if self.split is not None else [s for s in self.splits if (self.root / s).is_dir()]
            folders = [require_dir(self.root / s, f"KITTI 2015 split {s}") for s in names]
        for folder in folders:
            calib_dir = require_dir(
                folder / "calib_cam_to_cam", "KITTI 2015 calibration; unpack data_scene_flow_calib.zip here"
            )
            disp_dir = folder / "disp_occ_0"
            disps = index_files(disp_dir, ".png") if disp_dir.is_dir() else None
            for key, lp, rp in self._pairs(folder / "image_2", folder / "image_3", "_10.png"):
                calib = calib_dir / f"{key}.txt"
                self.calibration(calib)
                disp = None
                if disps is not None:
                    disp = disps.get(f"{key}_10")
                    if disp is None:
                        raise StereocalibError(f"{disp_dir / (key + '_10.png')}: missing disparity; restore it")
                yield Frame(
                    id=f"{folder.name}/{key}_10",
                    left=lp,
                    right=rp,
                    disparity=disp,
                    calib=calib,
                    meta={"split": folder.name, "scene": key},
                )

    def _read_disparity(self, path: Path) -> np.ndarray:
        return read_disparity_png(path, offset=0.0)


class KittiOdometry(_KittiDataset):
    """KITTI odometry sequences (no disparity, no splits)."""

    kind = "kitti-odometry"
    layout = "sequences/<nn>/calib.txt with image_2/ and image_3/ (or one sequence folder)"

    def _sequences(self) -> list[Path]:
        if (self.root / "calib.txt").is_file():
            return [self.root]
        top = self.root / "sequences" if (self.root / "sequences").is_dir() else self.root
        return sorted(p for p in top.iterdir() if (p / "calib.txt").is_file())

    def _index(self) -> Iterable[Frame]:
        left, right = (f"image_{c}" for c in self.cameras)
        for seq in self._sequences():
            calib = seq / "calib.txt"
            self.calibration(calib)
            for key, lp, rp in self._pairs(seq / left, seq / right):
                yield Frame(
                    id=f"{seq.name}/{key}",
                    left=lp,
                    right=rp,
                    disparity=None,
                    calib=calib,
                    meta={"sequence": seq.name, "episode": seq.name},
                )
