"""The Tsinghua-Daimler Cyclist Benchmark (TDCB, Li et al., IV 2016): Cityscapes-style folders, left only.

Layout, from the benchmark's devkit (``tsinghuaDaimlerScripts``: ``createTars.sh`` packs ``camera/``,
``leftImg8bit/``, ``disparity/`` and ``labelData/`` per split; ``camera.py`` and ``depth.py`` read them)::

    <root>/leftImg8bit/<split>/tsinghuaDaimlerDataset/tsinghuaDaimlerDataset_<date>_<time>_<frame>_leftImg8bit.png
    <root>/disparity/<split>/tsinghuaDaimlerDataset/..._disparity.png   uint16, d = (p - 1) / 256 (depth.py)
    <root>/camera/<split>/tsinghuaDaimlerDataset/..._camera.json        Cityscapes-style camera JSON

Splits: train, valid, test, NonVRU. The camera JSON has the Cityscapes fields in the same frames
(``camera.py``: x_cam = fx b / d, y_cam = -(x_cam / fx)(u - u0), z_cam = (x_cam / fy)(v0 - v), vehicle
point with pitch and x, y, z). The benchmark publishes no right images, so, as in the paper, the right view
is synthesised from the left image and its disparity (``synth_right`` defaults to True unless a
``rightImg8bit/`` folder exists).

Assumed, not confirmed from a real file: the camera JSON may omit ``yaw`` and ``roll`` (the devkit reads any
subset of keys and the paper's table lists neither); they are then unknown (NaN). Every other field is
required. The paper's table gives fx 2282.864, fy 2281.794, u0 1042.041, v0 529.888, baseline 0.208 m,
x 2.0, y 0.125, z 1.23 m, pitch 0.022 rad.
"""

from __future__ import annotations

from pathlib import Path

from stereocalib.core.camera import StereoRig
from stereocalib.datasets.cityscapes import Cityscapes
from stereocalib.io import cityscapes

#: Extrinsic fields the devkit tolerates missing; read as unknown.
OPTIONAL = ("yaw", "roll")


class TsinghuaDaimler(Cityscapes):
    """Tsinghua-Daimler Cyclist Benchmark; ``split`` in train, valid, test, NonVRU (None: every split present)."""

    kind = "tsinghua-daimler"
    splits = ("train", "valid", "test", "NonVRU")
    layout = "leftImg8bit/<split>/tsinghuaDaimlerDataset/*_leftImg8bit.png with disparity/ and camera/ beside it"
    packages = {"camera": "tdcb_camera_<split>.tar.gz", "leftImg8bit": "tdcb_leftImg8bit_<split>.tar.gz"}

    def __init__(self, root: str | Path, split: str | None = None, synth_right: bool | None = None) -> None:
        if synth_right is None:
            synth_right = not (Path(root).expanduser() / "rightImg8bit").is_dir()
        super().__init__(root, split=split, synth_right=synth_right)

    def _parse_calib(self, path: Path) -> StereoRig:
        data = cityscapes.load_json(path, "; re-extract the camera files")
        extrinsic = data.get("extrinsic") if isinstance(data, dict) else None
        if isinstance(extrinsic, dict):
            data["extrinsic"] = {**{k: None for k in OPTIONAL}, **extrinsic}
        return cityscapes.from_dict(data, str(path))
