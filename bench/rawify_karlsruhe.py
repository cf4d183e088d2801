"""Raw pairs with exact truth from the rectified Karlsruhe drive (issue 31, data with exact truth).

``../shared/data/real/karlsruhe_2010_03_09_drive_0023`` holds rectified, cropped frames and, in calib.txt, the raw
rig they came from (K1 D1 K2 D2 R T, the rectifying rotations R1 R2 and the cropped projections P1_roi P2_roi; see
its SOURCE.txt). Undoing the rectification gives raw frames: each raw pixel (u, v) of camera i looks along the ray
that cv2.undistortPoints(u, v, Ki, Di, R=Ri, P=Pi_roi) puts at a rectified pixel, and cv2.remap samples the
rectified frame there (Lanczos). calib.txt does not give the raw image size; the raw cameras here are the largest
rectangle of the raw image plane (the same size for both cameras) whose every pixel falls inside the rectified
frames, so no raw pixel lacks content; the crop shifts each camera's principal point (docs/design.md 1.3). The raw
frames are exact to the rectified frames' own resampling: the content between their pixels is interpolated twice.

Written (gitignored, never committed: real data stays outside the project) to ``bench/work/raw/karlsruhe/``:
``left/NNNNNN.png``, ``right/NNNNNN.png`` (grey, the original frame numbers), ``calib.yml`` (the truth: an OpenCV
stereo file of :func:`stereocalib.io.opencv.dumps_raw`, K1 D1 K2 D2 R T, x_right = R x_left + T, metres) and
``summary.json`` (the check below).

Check: the raw-ified pairs rectified again with cv2.stereoRectify from the truth (``RawRig.rectify_maps``, alpha 0)
align their rows: median |dv| of refined SIFT matches (:func:`stereocalib.refine.essential.row_offsets`), beside the
same measurement on the published rectified frames and the raw pairs' own vertical offsets (SIFT, not rectified).
stereoRectify picks another focal length than the published frames' (f = P1_roi[0, 0]), so its dv is also given in
the published frames' pixels (times f_published / f_rectified), and per checked pair the signed median dv of both:
what the real frames themselves hold (the published rectification is off by a pair-dependent -0.13..+0.19 px,
which no rectification from calib.txt can remove) shows in both alike.

Usage: python bench/rawify_karlsruhe.py [--source DIR] [--out bench/work/raw/karlsruhe] [--check-every 8]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from stereocalib.atomic import atomic_write_bytes, atomic_write_text
from stereocalib.core.lens import Lens, RawRig
from stereocalib.io import opencv
from stereocalib.refine.essential import match_features, row_offsets

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT.parent / "shared" / "data" / "real" / "karlsruhe_2010_03_09_drive_0023"
#: Raw image plane searched for the valid rectangle [px]: generously beyond the principal points (about 660, 265).
SEARCH = (-100, 1500, -100, 640)
#: Rectified pixels a raw pixel may map to: inside the frame by this margin [px] (Lanczos reads 4 px around).
MARGIN = 4.0


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """calib.txt: ``NAME: v v v ...`` lines -> arrays (3x3 K R, 3x4 P, vectors)."""
    shapes = {"K1": (3, 3), "K2": (3, 3), "R1": (3, 3), "R2": (3, 3), "R": (3, 3), "P1_roi": (3, 4), "P2_roi": (3, 4)}
    out = {}
    for line in path.read_text().splitlines():
        name, _, values = line.partition(":")
        try:
            numbers = np.array([float(x) for x in values.split()])
        except ValueError:
            continue  # calib_time
        out[name.strip()] = numbers.reshape(shapes[name.strip()]) if name.strip() in shapes else numbers
    return out


def rectified_position(calib: dict, camera: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Where the raw pixels (u, v) of camera 1 or 2 land in its rectified, cropped frame (N, 2) [px]."""
    K, D, R, P = calib[f"K{camera}"], calib[f"D{camera}"], calib[f"R{camera}"], calib[f"P{camera}_roi"]
    points = np.stack([u, v], -1).reshape(-1, 1, 2).astype(np.float64)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    return cv2.undistortPoints(points, K, D, R=R, P=P, criteria=criteria).reshape(-1, 2)


def valid_rectangle(valid: np.ndarray) -> tuple[int, int, int, int]:
    """A large axis-aligned rectangle (x0, y0, x1, y1 inclusive) of True pixels: the bounding box shrunk, one border
    line at a time (the one with the most False), until it holds no False."""
    ys, xs = np.nonzero(valid)
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    while True:
        box = valid[y0 : y1 + 1, x0 : x1 + 1]
        bad = {
            "top": (~box[0]).mean(),
            "bottom": (~box[-1]).mean(),
            "left": (~box[:, 0]).mean(),
            "right": (~box[:, -1]).mean(),
        }
        side = max(bad, key=bad.get)
        if bad[side] == 0:
            return int(x0), int(y0), int(x1), int(y1)
        if side == "top":
            y0 += 1
        elif side == "bottom":
            y1 -= 1
        elif side == "left":
            x0 += 1
        else:
            x1 -= 1


def raw_cameras(calib: dict, frame_size: tuple[int, int]) -> tuple[RawRig, list[tuple[int, int]]]:
    """The raw rig (both cameras cropped to one size) and each camera's crop origin in the raw image plane."""
    W, H = frame_size
    u, v = np.meshgrid(np.arange(SEARCH[0], SEARCH[1]), np.arange(SEARCH[2], SEARCH[3]))
    boxes = []
    for camera in (1, 2):
        p = rectified_position(calib, camera, u.ravel(), v.ravel()).reshape(*u.shape, 2)
        inside = (
            (p[..., 0] >= MARGIN)
            & (p[..., 0] <= W - 1 - MARGIN)
            & (p[..., 1] >= MARGIN)
            & (p[..., 1] <= H - 1 - MARGIN)
        )
        boxes.append(valid_rectangle(inside))
    width = min(x1 - x0 + 1 for x0, _, x1, _ in boxes)
    height = min(y1 - y0 + 1 for _, y0, _, y1 in boxes)
    origins, lenses = [], []
    for camera, (x0, y0, x1, y1) in zip((1, 2), boxes):
        ox = SEARCH[0] + x0 + (x1 - x0 + 1 - width) // 2  # centred in the camera's own valid rectangle
        oy = SEARCH[2] + y0 + (y1 - y0 + 1 - height) // 2
        lenses.append(Lens.from_opencv(calib[f"K{camera}"], calib[f"D{camera}"], "radtan").cropped(ox, oy))
        origins.append((ox, oy))
    return RawRig(lenses[0], lenses[1], calib["R"], calib["T"], width, height), origins


def composite_rows(calib: dict, rig: RawRig, origins, rectify, step: int = 8) -> float:
    """Geometry alone, no images: a pixel of the truth's rectification -> the raw pixel it reads (the
    rectify map) -> the published rectified pixel that raw pixel was sampled from (cv2.undistortPoints with
    calib.txt, as the raw-ification). Both cameras' rectified rows must land on one published row; the largest
    |v_left - v_right| [published px] over a grid of rectified pixels seen by both cameras."""
    rows = []
    for camera, (map_x, map_y), (ox, oy) in zip((1, 2), rectify, origins):
        u, v = map_x[::step, ::step], map_y[::step, ::step]  # raw pixels (crop coordinates)
        inside = (u >= 0) & (u <= rig.width - 1) & (v >= 0) & (v <= rig.height - 1)
        published = rectified_position(calib, camera, u.ravel() + ox, v.ravel() + oy)[:, 1].reshape(u.shape)
        rows.append(np.where(inside, published, np.nan))
    return round(float(np.nanmax(np.abs(rows[0] - rows[1]))), 6)


def png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=Path, default=SOURCE)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "work" / "raw" / "karlsruhe")
    parser.add_argument("--check-every", type=int, default=8, help="check the rows of every N-th pair (default 8)")
    args = parser.parse_args()
    start = time.perf_counter()
    calib = read_calib(args.source / "calib.txt")
    names = sorted(p.name for p in (args.source / "image_0").glob("*.png"))
    first = cv2.imread(str(args.source / "image_0" / names[0]), cv2.IMREAD_GRAYSCALE)
    frame_size = (first.shape[1], first.shape[0])
    rig, origins = raw_cameras(calib, frame_size)
    maps = []
    for camera, (ox, oy) in zip((1, 2), origins):
        u, v = np.meshgrid(np.arange(rig.width) + ox, np.arange(rig.height) + oy)
        p = rectified_position(calib, camera, u.ravel(), v.ravel()).reshape(rig.height, rig.width, 2)
        maps.append((p[..., 0].astype(np.float32), p[..., 1].astype(np.float32)))
    for side in ("left", "right"):
        (args.out / side).mkdir(parents=True, exist_ok=True)
    rectify = rig.rectify_maps()
    offsets = {
        "raw-ified, rectified with the truth": [],
        "published rectified frames": [],
        "raw-ified, not rectified": [],
    }
    for k, name in enumerate(names):
        rectified = [
            cv2.imread(str(args.source / folder / name), cv2.IMREAD_GRAYSCALE) for folder in ("image_0", "image_1")
        ]
        raw = [cv2.remap(img, mx, my, cv2.INTER_LANCZOS4) for img, (mx, my) in zip(rectified, maps)]
        for side, img in zip(("left", "right"), raw):
            atomic_write_bytes(args.out / side / name, png(img))
        if k % args.check_every:
            continue
        again = [cv2.remap(img, mx, my, cv2.INTER_LANCZOS4) for img, (mx, my) in zip(raw, rectify)]
        offsets["raw-ified, rectified with the truth"].append(row_offsets(*again))
        offsets["published rectified frames"].append(row_offsets(*rectified))
        pts_left, pts_right = match_features(*raw, ratio=0.7)
        offsets["raw-ified, not rectified"].append(pts_right[:, 1] - pts_left[:, 1])
    opencv.write_raw(rig, args.out / "calib.yml")
    geometry = composite_rows(calib, rig, origins, rectify)
    to_published = calib["P1_roi"][0, 0] / rig.stereo_rectify()["P1"][0, 0]
    again, published = offsets["raw-ified, rectified with the truth"], offsets["published rectified frames"]
    summary = {
        "source": str(args.source),
        "pairs": len(names),
        "raw_size": [rig.width, rig.height],
        "crop_origins_px": [list(map(int, o)) for o in origins],
        "composite_rows_max_px": geometry,
        "checked_pairs": len(offsets["published rectified frames"]),
        "median_abs_dv_px": {
            key: round(float(np.median(np.abs(np.concatenate(values)))), 4) for key, values in offsets.items()
        },
        "median_abs_dv_published_px": {
            "raw-ified, rectified with the truth": round(
                float(np.median(np.abs(np.concatenate(again)))) * to_published, 4
            ),
            "published rectified frames": round(float(np.median(np.abs(np.concatenate(published)))), 4),
        },
        "signed_median_dv_published_px_per_pair": {
            "raw-ified, rectified with the truth": [round(float(np.median(d)) * to_published, 3) for d in again],
            "published rectified frames": [round(float(np.median(d)), 3) for d in published],
        },
        "matches": {key: int(sum(len(v) for v in values)) for key, values in offsets.items()},
        "seconds": round(time.perf_counter() - start, 1),
    }
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
