"""Write docs/gallery.png: a dozen rendered pairs (left | right) from each preset and each town, labelled.

Run: ``python docs/make_gallery.py [--seed S] [--out docs/gallery.png]`` (about a minute on one core).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from stereocalib.synth.presets import get_preset
from stereocalib.synth.render import RenderedSample, render_samples

PER_TOWN = 12


def _indices(preset: str, town: int) -> list[int]:
    """A dozen samples of one town, from different episodes, frames spread along the drives."""
    pr = get_preset(preset)
    episodes = [e for e in range(200) if pr.town_of(e) == town][: 2 * PER_TOWN : 2]
    return [e * pr.frames_per_episode + (7 * k + 3) % pr.frames_per_episode for k, e in enumerate(episodes)]


def _caption(s: RenderedSample) -> str:
    r = s.rig
    return (
        f"ep {s.episode} fr {s.frame}  HFoV {math.degrees(r.hfov(s.left.shape[1])):.0f}  b {r.baseline:.2f}"
        f"  tz {r.tz:.2f}  pitch {math.degrees(r.pitch):.1f}"
    )


def _block(title: str, samples: list[RenderedSample], cols: int) -> Image.Image:
    h, w = samples[0].left.shape[:2]
    cell_w, cell_h, top = 2 * w + 6, h + 14, 20
    rows = -(-len(samples) // cols)
    img = Image.new("RGB", (cols * cell_w, top + rows * cell_h), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    draw.text((4, 4), title, fill=(0, 0, 0))
    for k, s in enumerate(samples):
        x, y = (k % cols) * cell_w, top + (k // cols) * cell_h
        img.paste(Image.fromarray(np.concatenate([s.left, np.full((h, 2, 3), 255, np.uint8), s.right], 1)), (x, y))
        draw.text((x + 2, y + h), _caption(s), fill=(40, 40, 40))
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("gallery.png"))
    args = ap.parse_args()
    blocks = []
    for preset, cols in (("driving", 3), ("cvgl", 6)):
        for town in get_preset(preset).towns:
            samples = render_samples(preset, args.seed, _indices(preset, town))
            blocks.append(
                _block(
                    f"preset {preset}, town {town} (left | right; angles in degrees, lengths in metres)", samples, cols
                )
            )
    width = max(b.width for b in blocks)
    out = Image.new("RGB", (width, sum(b.height for b in blocks)), (255, 255, 255))
    y = 0
    for b in blocks:
        out.paste(b, (0, y))
        y += b.height
    out.save(args.out, optimize=True)
    print(f"wrote {args.out} ({out.width}x{out.height})")


if __name__ == "__main__":
    main()
