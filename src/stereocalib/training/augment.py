"""Training augmentations that cross the synthetic-to-real gap: what real cameras and lenses do to the same scene.

Both run on the images at their label resolution, before the resize to the network input, and draw every random
number from the sample's generator (so a training run stays reproducible).

- :func:`photometric`: the camera and sensor, labels unchanged. Grayscale (both images, as a monochrome rig like
  KITTI's gray cameras), exposure (shared gain and a small per-camera difference), white balance, gamma,
  vignetting (radial fall-off about the image centre, the same in both cameras), Gaussian blur (defocus, motion),
  signal-dependent sensor noise, JPEG compression.
- :func:`hide`: the upper or the lower part of both images (30-70 % of the height, the same rows in both) replaced
  by each image's mean colour there, labels unchanged. The network then has to find the camera in what is left:
  the renderer's street canyons let it read the field of view from the upper half alone, a cue that real images
  do not share (README, ``bench/fov_cues.py``).
- :func:`zoom`: a centred crop of 60-100 % of the image's side (same aspect, a few percent of jitter), which is a
  narrower field of view of the same scene: fx and fy stay in pixels, the principal point moves by the crop
  offset and the label resolution becomes the window's. Centred, because the estimator crops the centre of a
  real image to the model's aspect ratio and real principal points lie near the centre (an off-centre crop would
  teach principal points that do not occur and blur v0 with pitch). A reference pixel that falls outside the
  window is redrawn from the valid pixels of the disparity map inside it (any pixel with a true disparity serves
  the camera projection loss); without one the point labels become unknown (NaN, masked by the losses).
"""

from __future__ import annotations

import io
import math

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from stereocalib.core.camera import StereoRig

#: ITU-R BT.601 luma weights (what a colour-to-gray conversion of a camera pipeline typically uses).
_LUMA = torch.tensor([0.299, 0.587, 0.114]).view(3, 1, 1)
ZOOM_RANGE = (0.6, 1.0)  # window side / image side
ZOOM_JITTER = 0.03  # centre offset, fraction of the window side
HIDE_RANGE = (0.3, 0.7)  # hidden rows / image height


def _uniform(g: torch.Generator | None, lo: float, hi: float) -> float:
    return lo + (hi - lo) * float(torch.rand((), generator=g))


def _normal(g: torch.Generator | None, std: float) -> float:
    return std * float(torch.randn((), generator=g))


def _chance(g: torch.Generator | None, p: float) -> bool:
    return bool(torch.rand((), generator=g) < p)


def _blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (3, H, W) with standard deviation ``sigma`` px (reflected borders)."""
    r = max(1, math.ceil(2.5 * sigma))
    x = torch.arange(-r, r + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    out = F.pad(img[None], (r, r, r, r), mode="reflect")
    out = F.conv2d(out, k.view(1, 1, 1, -1).expand(3, 1, 1, -1), groups=3)
    return F.conv2d(out, k.view(1, 1, -1, 1).expand(3, 1, -1, 1), groups=3)[0]


def _jpeg(img: torch.Tensor, quality: int) -> torch.Tensor:
    """JPEG round trip of a (3, H, W) image in [0, 1] at ``quality`` (PIL, 4:2:0)."""
    array = (img.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="JPEG", quality=quality)
    back = np.asarray(Image.open(io.BytesIO(buffer.getvalue())).convert("RGB"))
    return torch.from_numpy(back.copy()).permute(2, 0, 1).to(torch.float32) / 255


def photometric(
    left: torch.Tensor, right: torch.Tensor, g: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Randomise the camera and sensor of a pair of (3, H, W) float images in [0, 1]; labels do not change."""
    H, W = left.shape[-2:]
    gray = _chance(g, 0.15)
    gain = math.exp(_normal(g, 0.25))
    balance = torch.tensor([math.exp(_normal(g, 0.06)) for _ in range(3)]).view(3, 1, 1)
    gamma = math.exp(_normal(g, 0.15))
    vignette = _uniform(g, 0.0, 0.5) if _chance(g, 0.5) else 0.0
    blur = _uniform(g, 0.3, 1.2) if _chance(g, 0.3) else 0.0
    noise = _uniform(g, 0.0, 0.02)
    quality = int(_uniform(g, 30, 95)) if _chance(g, 0.3) else 0
    v, u = torch.meshgrid(torch.linspace(-1, 1, H), torch.linspace(-1, 1, W), indexing="ij")
    falloff = 1 - vignette * (u**2 + (v * H / W) ** 2) / (1 + (H / W) ** 2)
    out = []
    for img in (left, right):
        x = img.to(torch.float32)
        if gray:
            x = (x * _LUMA).sum(0, keepdim=True).expand(3, -1, -1)
        x = x * (gain * math.exp(_normal(g, 0.05))) * (1.0 if gray else balance) * falloff
        x = x.clamp(0, 1) ** gamma
        if blur:
            x = _blur(x, blur)
        x = x + torch.randn(x.shape, generator=g) * noise * (0.5 + x).sqrt()
        if gray:
            x = x[:1].expand(3, -1, -1)
        x = x.clamp(0, 1)
        out.append(_jpeg(x, quality) if quality else x)
    return out[0], out[1]


def hide(
    left: torch.Tensor, right: torch.Tensor, g: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Flatten the upper or the lower part (see the module docstring) of a pair of (3, H, W) images."""
    H = left.shape[-2]
    upper = _chance(g, 0.5)
    rows = max(1, round(_uniform(g, *HIDE_RANGE) * H))
    band = slice(0, rows) if upper else slice(H - rows, H)
    out = []
    for img in (left, right):
        x = img.clone()
        x[:, band] = img[:, band].mean((1, 2), keepdim=True)
        out.append(x)
    return out[0], out[1]


def zoom(
    images: tuple[torch.Tensor, torch.Tensor],
    disparity: torch.Tensor | None,
    rig: StereoRig,
    ref: tuple[float, float, float],
    g: torch.Generator | None = None,
) -> tuple[tuple[torch.Tensor, torch.Tensor], torch.Tensor | None, StereoRig, tuple[float, float, float]]:
    """A centred crop (see the module docstring) of the images (3, H, W), the disparity map (H, W) [px] and the
    labels: rig at the window, reference pixel (u, v, d) in window pixels (NaN if none). Disparities do not change
    (the same pixels, the same rig)."""
    H, W = images[0].shape[-2:]
    s = _uniform(g, *ZOOM_RANGE)
    w, h = max(8, round(s * W)), max(8, round(s * H))
    x0 = min(max(round((W - w) / 2 + _normal(g, ZOOM_JITTER) * w), 0), W - w)
    y0 = min(max(round((H - h) / 2 + _normal(g, ZOOM_JITTER) * h), 0), H - h)
    crop = (slice(y0, y0 + h), slice(x0, x0 + w))
    cropped = tuple(img[(slice(None), *crop)] for img in images)
    disp = None if disparity is None else disparity[crop]
    u, v, d = ref[0] - x0, ref[1] - y0, ref[2]
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        u = v = d = math.nan
        if disp is not None:
            valid = torch.nonzero(torch.isfinite(disp) & (disp > 0))
            if len(valid):
                vv, uu = (int(c) for c in valid[int(torch.randint(len(valid), (), generator=g))])
                u, v, d = float(uu), float(vv), float(disp[vv, uu])
    return (cropped[0], cropped[1]), disp, rig.cropped(x0, y0), (u, v, d)
