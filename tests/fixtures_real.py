"""Builders of tiny real-dataset fixtures in tmp folders, in the exact published layouts.

File names, folder nesting and encodings are those of the published datasets; calibration texts carry the
numbers of real published files (each builder names its source). Images are small (except where a file's
``width``/``height`` fixes the size) and deterministic. Each builder returns what a test needs to check
the loader: the root and the expected values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

# KITTI raw 2011_09_26 calib_cam_to_cam.txt (the rectified lines; colour baseline 0.5327 m).
KITTI_RAW_CALIB = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_01: 1.242000e+03 3.750000e+02
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_02: 1.242000e+03 3.750000e+02
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_rect_03: 1.242000e+03 3.750000e+02
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""  # noqa: E501
KITTI_RAW = {
    "fx": 721.5377,
    "fy": 721.5377,
    "u0": 609.5593,
    "v0": 172.854,
    "baseline": (44.85728 + 339.5242) / 721.5377,
    "baseline_grey": 387.5744 / 721.5377,
}

# KITTI odometry sequence 00 calib.txt (2011_10_03 calibration).
KITTI_ODOMETRY_CALIB = """P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P1: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.861448000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00
P2: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 4.538225000000e+01 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 -1.130887000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 3.779761000000e-03
P3: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.372877000000e+02 0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 2.369057000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 4.915215000000e-03
"""  # noqa: E501
KITTI_ODOMETRY = {
    "fx": 718.856,
    "fy": 718.856,
    "u0": 607.1928,
    "v0": 185.2157,
    "baseline": (45.38225 + 337.2877) / 718.856,
    "baseline_grey": 386.1448 / 718.856,
}

# KITTI road benchmark calib (training/calib/um_*.txt style: P0..P3, R0_rect, Tr_cam_to_road), 2011_09_26 rig.
KITTI_ROAD_CALIB = """P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_cam_to_road: 9.999044710077e-01 -1.170165577363e-02 -7.360826724365e-03 1.911984983337e-02 1.160251828357e-02 9.998432738993e-01 -1.336987011872e-02 -1.562198078590e+00 7.516122576373e-03 1.328318612284e-02 9.998834806284e-01 2.752775890648e-01
"""  # noqa: E501

# Cityscapes camera/train/aachen/aachen_000000_000019_camera.json.
CITYSCAPES_CAMERA = {
    "extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1, "yaw": -0.0195, "z": 1.22},
    "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137},
}

# Tsinghua-Daimler camera values (the paper's dataset table; the benchmark has one rig). yaw/roll: see module
# docstring of stereocalib.datasets.tsinghua_daimler.
TDCB_CAMERA = {
    "extrinsic": {"baseline": 0.208, "pitch": 0.022, "x": 2.0, "y": 0.125, "z": 1.23},
    "intrinsic": {"fx": 2282.864, "fy": 2281.794, "u0": 1042.041, "v0": 529.888},
}

# MiddEval3 trainingQ/Motorcycle/calib.txt (Middlebury 2014 Motorcycle at quarter size).
MIDDLEBURY_Q_CALIB = """cam0=[999.421 0 294.182; 0 999.421 252.932; 0 0 1]
cam1=[999.421 0 326.96; 0 999.421 252.932; 0 0 1]
doffs=32.778
baseline=193.001
width=741
height=497
ndisp=70
"""
# Middlebury 2021 artroom2/calib.txt.
MIDDLEBURY_2021_CALIB = """cam0=[1734.04 0 -133.21; 0 1734.04 542.27; 0 0 1]
cam1=[1734.04 0 -133.21; 0 1734.04 542.27; 0 0 1]
doffs=0
baseline=529.50
width=1920
height=1080
ndisp=190
vmin=55
vmax=160
"""


def image(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A deterministic textured (h, w, 3) uint8 image that compresses well."""
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([(x * 5 + y * 3 + seed * 40) % 256, (x * 2 + seed * 17) % 256, (y * 7) % 256], axis=-1)
    return base.astype(np.uint8)


def write_png(path: Path, array: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)
    return path


def write_pfm(path: Path, data: np.ndarray, little_endian: bool = True) -> Path:
    """A grey PFM: header 'Pf', 'W H', scale (negative = little-endian), rows bottom to top."""
    data = np.asarray(data, dtype="<f4" if little_endian else ">f4")
    h, w = data.shape
    header = f"Pf\n{w} {h}\n{-1.0 if little_endian else 1.0}\n".encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(header + data[::-1].tobytes())
    return path


def disparity_pattern(h: int, w: int) -> np.ndarray:
    """Disparity [px] growing down the image (a ground plane), a multiple of 1/256, with invalid (NaN) top rows."""
    d = np.tile((1.0 + np.arange(h) * 0.5)[:, None], (1, w))
    d[: max(1, h // 4)] = np.nan
    return d.astype(np.float32)


def encode_png16(d: np.ndarray, offset: int) -> np.ndarray:
    """Disparity -> uint16 p = d * 256 + offset, 0 where invalid (Cityscapes offset 1, KITTI 0)."""
    return np.where(np.isfinite(d), np.round(np.nan_to_num(d) * 256) + offset, 0).astype(np.uint16)


def make_cvgl(root: Path, size: int = 112) -> dict:
    """Town1 with two episodes, Town2 with one; fov 150 and 50 give the paper's extreme fx 15.005, 120.092."""
    episodes = {
        ("Town1", "episode_000"): {
            "fov": 150,
            "x": -168.0,
            "y": -5.0,
            "z": -1.6,
            "pitch": -45.0,
            "yaw": 2.0,
            "roll": -1.0,
        },
        ("Town1", "episode_001"): {"fov": 50, "x": 0.0, "y": 5.0, "z": 0.4, "pitch": 15.0, "yaw": 0.0, "roll": 0.0},
        ("Town2", "episode_000"): {"fov": 90, "x": -84.0, "y": 0.5, "z": -0.5, "pitch": -12.0, "yaw": 0.0, "roll": 0.0},
    }
    for (town, ep), params in episodes.items():
        folder = root / town / ep
        for i in range(2):
            write_png(folder / f"LeftRGB_{i:05d}.png", image(size, size, i))
            write_png(folder / f"RightRGB_{i:05d}.png", image(size, size, i + 1))
        (folder / "params.txt").write_text("".join(f"{k}: {v}\n" for k, v in params.items()))
    return {"root": root, "episodes": episodes, "size": size}


def make_cityscapes(root: Path, split: str = "train", city: str = "aachen", h: int = 16, w: int = 32) -> dict:
    """Two frames of one city with left, right, disparity and camera files."""
    stems = [f"{city}_000000_000019", f"{city}_000001_000019"]
    d = disparity_pattern(h, w)
    for i, stem in enumerate(stems):
        write_png(root / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png", image(h, w, i))
        write_png(root / "rightImg8bit" / split / city / f"{stem}_rightImg8bit.png", image(h, w, i + 1))
        write_png(root / "disparity" / split / city / f"{stem}_disparity.png", encode_png16(d, offset=1))
        camera = root / "camera" / split / city / f"{stem}_camera.json"
        camera.parent.mkdir(parents=True, exist_ok=True)
        camera.write_text(json.dumps(CITYSCAPES_CAMERA, indent=4))
    return {"root": root, "stems": stems, "disparity": d, "camera": CITYSCAPES_CAMERA}


def make_tsinghua_daimler(root: Path, split: str = "test", h: int = 16, w: int = 32) -> dict:
    """Two frames: leftImg8bit, disparity and camera under <split>/tsinghuaDaimlerDataset (no right images)."""
    group = "tsinghuaDaimlerDataset"
    stems = [f"{group}_2015-03-24_041424_000028651", f"{group}_2015-03-24_041424_000028661"]
    d = disparity_pattern(h, w)
    for i, stem in enumerate(stems):
        write_png(root / "leftImg8bit" / split / group / f"{stem}_leftImg8bit.png", image(h, w, i))
        write_png(root / "disparity" / split / group / f"{stem}_disparity.png", encode_png16(d, offset=1))
        camera = root / "camera" / split / group / f"{stem}_camera.json"
        camera.parent.mkdir(parents=True, exist_ok=True)
        camera.write_text(json.dumps(TDCB_CAMERA, indent=4))
    return {"root": root, "stems": stems, "disparity": d, "camera": TDCB_CAMERA}


def make_kitti_raw(root: Path, h: int = 8, w: int = 24, frames: int = 2) -> dict:
    date, drive = "2011_09_26", "2011_09_26_drive_0001_sync"
    (root / date).mkdir(parents=True, exist_ok=True)
    (root / date / "calib_cam_to_cam.txt").write_text(KITTI_RAW_CALIB)
    for cam in ("image_00", "image_01", "image_02", "image_03"):
        for i in range(frames):
            write_png(root / date / drive / cam / "data" / f"{i:010d}.png", image(h, w, i + int(cam[-1])))
    return {"root": root, "date": root / date, "drive": root / date / drive, **KITTI_RAW}


def make_kitti_2015(root: Path, h: int = 8, w: int = 24) -> dict:
    """training: scenes 000000, 000001 (frames _10 and _11) with disp_occ_0; testing: scene 000000, no disparity."""
    d = disparity_pattern(h, w)
    for split, scenes in (("training", 2), ("testing", 1)):
        for s in range(scenes):
            for t in (10, 11):
                write_png(root / split / "image_2" / f"{s:06d}_{t}.png", image(h, w, s + t))
                write_png(root / split / "image_3" / f"{s:06d}_{t}.png", image(h, w, s + t + 1))
            if split == "training":
                write_png(root / split / "disp_occ_0" / f"{s:06d}_10.png", encode_png16(d, offset=0))
            calib = root / split / "calib_cam_to_cam" / f"{s:06d}.txt"
            calib.parent.mkdir(parents=True, exist_ok=True)
            calib.write_text(KITTI_RAW_CALIB)
    return {"root": root, "disparity": d, **KITTI_RAW}


def make_kitti_odometry(
    root: Path, h: int = 8, w: int = 24, frames: int = 3, calib: str = KITTI_ODOMETRY_CALIB
) -> dict:
    seq = root / "sequences" / "00"
    seq.mkdir(parents=True, exist_ok=True)
    (seq / "calib.txt").write_text(calib)
    (seq / "times.txt").write_text("".join(f"{0.103 * i:e}\n" for i in range(frames)))
    for cam in ("image_0", "image_1", "image_2", "image_3"):
        for i in range(frames):
            write_png(seq / cam / f"{i:06d}.png", image(h, w, i + int(cam[-1])))
    return {"root": root, "sequence": seq, **KITTI_ODOMETRY}


def make_middlebury_q(root: Path) -> dict:
    """MiddEval3 ``trainingQ/Motorcycle``: im0, im1, calib.txt, disp0GT.pfm (little-endian), 741x497."""
    scene = root / "trainingQ" / "Motorcycle"
    h, w = 497, 741
    write_png(scene / "im0.png", image(h, w, 0))
    write_png(scene / "im1.png", image(h, w, 1))
    (scene / "calib.txt").write_text(MIDDLEBURY_Q_CALIB)
    raw = np.tile(np.linspace(10.0, 60.0, w, dtype=np.float32), (h, 1))
    raw[:5] = np.inf
    write_pfm(scene / "disp0GT.pfm", raw, little_endian=True)
    return {
        "root": root / "trainingQ",
        "scene": scene,
        "raw": raw,
        "fx": 999.421,
        "u0": 294.182,
        "v0": 252.932,
        "doffs": 32.778,
        "baseline": 0.193001,
    }


def make_middlebury_2021(root: Path) -> dict:
    """Middlebury 2021 ``artroom2``: im0, im1, calib.txt, disp0.pfm (big-endian), 1920x1080."""
    scene = root / "artroom2"
    h, w = 1080, 1920
    write_png(scene / "im0.png", image(h, w, 0))
    write_png(scene / "im1.png", image(h, w, 1))
    (scene / "calib.txt").write_text(MIDDLEBURY_2021_CALIB)
    raw = np.tile(np.linspace(55.0, 160.0, h, dtype=np.float32)[:, None], (1, w))
    raw[:, :3] = np.inf
    write_pfm(scene / "disp0.pfm", raw, little_endian=False)
    return {"root": scene, "raw": raw, "fx": 1734.04, "u0": -133.21, "v0": 542.27, "doffs": 0.0, "baseline": 0.5295}
