"""Pairing the frames of a stereo sequence: left and right files matched by name.

Names match after removing the side from the file stem: ``000012.png`` in both folders (KITTI),
``aachen_000000_000019_leftImg8bit.png`` with ``..._rightImg8bit.png`` (Cityscapes), ``im0``/``im1``
(Middlebury) or ``L``/``R``, ``left``/``right`` tokens. A folder may also be given as a glob pattern.
"""

from __future__ import annotations

import glob
import os
import re
from pathlib import Path

from stereocalib.errors import StereocalibError

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp"})


def _key(stem: str, side: str) -> str:
    """The stem with its side token (left/right, L/R, im0/im1) removed; lower-cased."""
    tokens = {"left": ("left", "l", "im0"), "right": ("right", "r", "im1")}[side]
    s = stem.lower()
    for t in sorted(tokens, key=len, reverse=True):
        pattern = re.compile(rf"(^|[_\-.]){re.escape(t)}(?=$|[_\-.]|img8bit)|{re.escape(t)}(?=img8bit)")
        s2 = pattern.sub(lambda m: m.group(1) if m.group(1) else "", s, count=1)
        if s2 != s:
            return s2
    return s


def list_images(spec: str | os.PathLike) -> list[Path]:
    """Image files of a folder (sorted) or of a glob pattern; errors if none."""
    text = str(spec)
    if any(c in text for c in "*?["):
        files = [Path(p) for p in sorted(glob.glob(text))]
    else:
        folder = Path(spec)
        if not folder.is_dir():
            raise StereocalibError(f"{folder}: no such folder")
        files = sorted(folder.iterdir())
    files = [f for f in files if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise StereocalibError(f"{text}: no image files found (expected .png, .jpg, ...)")
    return files


def match_pairs(left: str | os.PathLike, right: str | os.PathLike) -> list[tuple[str, Path, Path]]:
    """(name, left_path, right_path) for every frame, sorted by name; any unmatched name is an error."""
    lefts = {_key(p.stem, "left"): p for p in list_images(left)}
    rights = {_key(p.stem, "right"): p for p in list_images(right)}
    only_left, only_right = sorted(lefts.keys() - rights.keys()), sorted(rights.keys() - lefts.keys())
    if only_left or only_right:
        parts = []
        if only_left:
            parts.append(f"{len(only_left)} left frame(s) without a right one (e.g. {lefts[only_left[0]].name})")
        if only_right:
            parts.append(f"{len(only_right)} right frame(s) without a left one (e.g. {rights[only_right[0]].name})")
        raise StereocalibError("unmatched names in the sequence: " + "; ".join(parts))
    return [(k, lefts[k], rights[k]) for k in sorted(lefts)]
