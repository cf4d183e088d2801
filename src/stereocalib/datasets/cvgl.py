"""The CVGL Camera Calibration dataset (the paper's CARLA data): ``Town{1,2}/episode*/``.

Layout: ``<root>/Town1/episode_xxx/LeftRGB_xxxxx.png``, ``RightRGB_xxxxx.png`` and one ``params.txt`` per
episode with ``key: value`` lines ``fov``, ``x``, ``y``, ``z``, ``pitch``, ``yaw``, ``roll`` (fov and angles
in degrees). ``root`` may also be one town folder (holding ``episode*`` folders). Splits: the towns.

Labels use CVGL semantics (docs/design.md section 1): x, y, z, pitch, yaw, roll are the right camera's offset
from the left one, not a mount pose in a vehicle frame. They are mapped exactly as the paper does:
fx = fy = W / (2 tan(fov / 2)), u0 = W / 2, v0 = H / 2 (= W / 2 on CVGL's square images), baseline = tx = x,
ty = y, tz = z in the file's units, pitch, yaw, roll converted from degrees to radians. No disparity.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from stereocalib.core.camera import StereoRig
from stereocalib.datasets.base import Frame, StereoDataset, index_files, pair_files
from stereocalib.errors import StereocalibError

PARAMS = ("fov", "x", "y", "z", "pitch", "yaw", "roll")


def read_params(path: Path) -> dict[str, float]:
    """``params.txt`` -> {fov, x, y, z, pitch, yaw, roll} as written (degrees for fov and angles)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StereocalibError(f"{path}: missing CVGL params.txt for this episode; restore it") from None
    except (OSError, UnicodeDecodeError) as e:
        raise StereocalibError(f"{path}: cannot read CVGL params.txt ({e})") from None
    values: dict[str, float] = {}
    for n, line in enumerate(text.splitlines(), 1):
        key, sep, value = line.partition(":")
        key = key.strip().lower()
        if not sep or key not in PARAMS:
            continue
        try:
            values[key] = float(value)
        except ValueError:
            raise StereocalibError(f"{path}: line {n}: '{key}' is not a number ({value.strip()!r})") from None
    missing = [k for k in PARAMS if k not in values]
    if missing:
        raise StereocalibError(f"{path}: missing {', '.join(missing)} (CVGL params.txt needs {', '.join(PARAMS)})")
    if not 0.0 < values["fov"] < 180.0:
        raise StereocalibError(f"{path}: fov {values['fov']} is not a field of view in degrees (0, 180)")
    return values


def cvgl_rig(params: dict[str, float], width: int, height: int) -> StereoRig:
    """The paper's mapping of CVGL labels (module docstring) for an image of ``width`` x ``height`` px."""
    f = width / (2.0 * math.tan(math.radians(params["fov"]) / 2.0))
    return StereoRig(
        fx=f,
        fy=f,
        u0=width / 2.0,
        v0=height / 2.0,
        baseline=params["x"],
        tx=params["x"],
        ty=params["y"],
        tz=params["z"],
        pitch=math.radians(params["pitch"]),
        yaw=math.radians(params["yaw"]),
        roll=math.radians(params["roll"]),
    )


class CVGL(StereoDataset):
    """CVGL Camera Calibration dataset; ``split`` = ``Town1`` or ``Town2`` (None: every town under root)."""

    kind = "cvgl"
    splits = ("Town1", "Town2")
    layout = "Town1/episode_*/LeftRGB_*.png, RightRGB_*.png and params.txt"

    def _index(self) -> Iterable[Frame]:
        towns = sorted(p for p in self.root.glob("Town*") if p.is_dir())
        if self.split is not None:
            towns = [t for t in towns if t.name == self.split]
            if not towns:
                raise StereocalibError(f"{self.root / self.split}: missing folder (CVGL town {self.split})")
        if not towns and any(self.root.glob("episode*")):
            towns = [self.root]  # root is one town folder
        for town in towns:
            for episode in sorted(p for p in town.glob("episode*") if p.is_dir()):
                params = episode / "params.txt"
                self.calibration(params)  # a broken params.txt fails now, not mid-epoch
                pairs = pair_files(
                    index_files(episode, ".png", "LeftRGB_"),
                    index_files(episode, ".png", "RightRGB_"),
                    episode,
                    episode,
                )
                for key, left, right in pairs:
                    yield Frame(
                        id=f"{town.name}/{episode.name}/{key}",
                        left=left,
                        right=right,
                        disparity=None,
                        calib=params,
                        meta={"town": town.name, "episode": episode.name, "split": town.name},
                    )

    def _parse_calib(self, path: Path) -> dict[str, float]:
        return read_params(path)

    def _rig(self, calib: dict[str, float], frame: Frame, size: tuple[int, int]) -> StereoRig:
        return cvgl_rig(calib, *size)
