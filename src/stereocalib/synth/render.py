"""Render stereo samples of a preset: both views ray-cast from their own cameras, exact disparity, labels.

Sample ``index`` of ``seed`` is episode ``index // frames_per_episode``, frame ``index % frames_per_episode``.
Every random number derives from (seed, configuration) for the rig, (seed, episode) for the world and the
drive, and (seed, episode, frame) for per-frame jitter, the reference pixel and the sensor, through explicit
generators; samples are rendered one at a time, so a sample is the same bytes whatever else is rendered with
it (for a fixed torch thread count: the caller sets it, this module never does).

Image formation: one ray per pixel centre (this pass gives the exact depth), then adaptive supersampling:
pixels whose primitive or colour differs from a neighbour's are re-rendered with ``antialias`` x
``antialias`` sub-pixel rays and replaced by their mean. Shading is Lambertian (sun + sky ambient), cast
shadows from the sun (a shadow ray per pixel centre), haze by distance, sky gradient with sun and clouds.
The sensor adds per-camera exposure and white balance (left and right differ slightly), a tone curve, gamma
and Gaussian noise, then rounds to uint8.

Both cameras are ray-cast through their own lens (:class:`~stereocalib.core.lens.Lens`): the rays of a raw
preset's pixels carry the lens's exact distortion. Rays are scaled to x_cam = 1, so a hit's ray parameter is
its depth.

Disparity: ``driving`` (rectified): d = fx * baseline / x_cam of the left pixel centre, exact; 0 for sky.
``raw``/``raw-fisheye``: the rectified-equivalent fx_left * baseline / x_cam of the left (distorted) pixel, with
baseline = the distance between the optical centres (as for ``cvgl`` below); ``truth`` holds the exact rig.
``cvgl`` (the right camera is offset and rotated, not rectified, so no rectified disparity exists): d is the
left camera's rectified-equivalent disparity fx * |baseline| / x_cam, i.e. the disparity a rectified partner
at |baseline| would see. It keeps the map non-negative (0 = invalid, as everywhere), is exact and monotone in
depth, and with CVGL's signed baseline (tx <= 0) Eq. 4a gives x_cam = fx * baseline / d = -depth. (CVGL itself
stores the mean of an OpenCV StereoBM map, a defect we do not copy.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from stereocalib.core.camera import StereoRig
from stereocalib.core.lens import RawRig
from stereocalib.synth import textures
from stereocalib.synth.presets import STREAM_FRAME, STREAM_SENSOR, CameraPair, get_preset, rng, sample_rig
from stereocalib.synth.raycast import Camera, Hits, View
from stereocalib.synth.world import (
    FOLIAGE,
    GROUND,
    N_PARAM,
    SKY,
    Episode,
    Prims,
    build_episode,
    frame_prims,
)

_GROUND_ID = 1


@dataclass
class RenderedSample:
    """One rendered pair: images (H, W, 3) uint8, left disparity (H, W) float32 px (0 = invalid: sky, beyond
    range, no hit), the labels ``rig`` at this size, the reference pixel (u_ref, v_ref) on the ground plane
    with its disparity d_ref, and where it comes from (episode, frame, town; ``config`` = the rig
    configuration, equal to the episode unless the preset cycles fixed configurations)."""

    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    rig: StereoRig
    u_ref: float
    v_ref: float
    d_ref: float
    episode: int
    frame: int
    town: int
    config: int
    truth: RawRig | None = None  # both lenses and the right camera's pose: the exact calibration of the pair


def episode_of(preset: str, index: int) -> tuple[int, int]:
    """Sample index -> (episode, frame) = (index // frames_per_episode, index % frames_per_episode)."""
    fpe = get_preset(preset).frames_per_episode
    return index // fpe, index % fpe


def _rz(a: float) -> np.ndarray:
    return StereoRig(pitch=0.0, yaw=a, roll=0.0).rotation()


def _unique_rows(ids: Tensor) -> Tensor:
    """Each row's distinct values, duplicates replaced by 0 (= sky, ignored as a candidate)."""
    s, _ = ids.sort(1)
    return torch.where(torch.cat([torch.ones_like(s[:, :1], dtype=torch.bool), s[:, 1:] != s[:, :-1]], 1), s, 0)


class _Shader:
    """Shading of one frame: per-primitive material tables, the street layout and the light (see
    :func:`stereocalib.synth.textures.shade`)."""

    def __init__(self, ep: Episode, prims: Prims) -> None:
        ns = len(prims.spheres)
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self.tables = (
            np.concatenate([[SKY, GROUND], prims.box_mat, np.full(ns, FOLIAGE)]).astype(np.int64),
            f64(np.concatenate([np.zeros((2, 3)), prims.box_color, prims.sphere_color])),
            f64(np.concatenate([np.zeros((2, N_PARAM)), prims.box_param, np.zeros((ns, N_PARAM))])),
            f64(np.concatenate([np.zeros(2), prims.boxes[:, 5], prims.spheres[:, 2] + prims.spheres[:, 3]])),
            *textures.street_arrays(ep.layout, ep.style),
            textures.light_array(ep.env),
        )

    def shade(self, hits: Hits, shadow: Tensor | None) -> Tensor:
        """Linear RGB (N, 3) of hits; ``shadow`` (N,) in [0, 1] multiplies the sun (None: no shadows)."""
        sun = np.ones(len(hits.t), np.float32) if shadow is None else shadow.contiguous().numpy()
        arrays = (hits.prim, hits.point, hits.normal, hits.t, hits.dirs)
        return torch.from_numpy(textures.shade(*(a.contiguous().numpy() for a in arrays), sun, *self.tables))


def _cat(hits: Sequence[Hits]) -> Hits:
    return Hits(*(torch.cat([getattr(h, f) for h in hits]) for f in ("t", "prim", "normal", "point", "dirs", "rel")))


def _edges(rgb: Tensor, ids: Tensor) -> Tensor:
    """Pixels (H, W) whose primitive or tone-mapped colour differs from a 4-neighbour's."""
    tone = rgb / (1 + rgb)
    edge = torch.zeros(ids.shape, dtype=torch.bool)
    dx = (ids[:, 1:] != ids[:, :-1]) | ((tone[:, 1:] - tone[:, :-1]).abs().amax(-1) > 0.08)
    dy = (ids[1:] != ids[:-1]) | ((tone[1:] - tone[:-1]).abs().amax(-1) > 0.08)
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:] |= dy
    edge[:-1] |= dy
    return edge


def _bilinear(img: Tensor, u: Tensor, v: Tensor) -> Tensor:
    """Bilinear interpolation of an (H, W) image at float pixel positions (u, v), clamped at the border."""
    H, W = img.shape
    u, v = u.clamp(0, W - 1), v.clamp(0, H - 1)
    x0, y0 = u.floor().clamp(max=W - 2).to(torch.int64), v.floor().clamp(max=H - 2).to(torch.int64)
    wx, wy = u - x0, v - y0
    flat = img.reshape(-1)
    i = y0 * W + x0
    a, b, c, d = (torch.take(flat, i + o) for o in (0, 1, W, W + 1))
    return torch.lerp(torch.lerp(a, b, wx), torch.lerp(c, d, wx), wy)


def _render_pair(
    views: Sequence[View], shader: _Shader, sun_dir: np.ndarray | None, antialias: int
) -> list[tuple[Tensor, Hits]]:
    """Render the cameras of ``views`` (same image size): a ray per pixel centre, then adaptive
    supersampling of edge pixels; shading batched over the views. Returns per view ((H, W, 3) linear RGB,
    the pixel-centre hits)."""
    W, H = views[0].cam.width, views[0].cam.height
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    u, v = u.reshape(-1), v.reshape(-1)
    base = [view.cast(u, v) for view in views]
    allb = _cat(base)
    shadow = None
    if sun_dir is not None:
        shift = torch.cat(
            [torch.as_tensor(view.cam.C - views[0].cam.C, dtype=torch.float32).expand(H * W, 3) for view in views]
        )
        shadow = views[0].sunlit(allb.rel + shift, allb.normal, allb.prim, allb.t, sun_dir)
    rgb = shader.shade(allb, shadow).reshape(len(views), H * W, 3)
    if antialias < 2:
        return [(rgb[k].reshape(H, W, 3), base[k]) for k in range(len(views))]
    offs = (torch.arange(antialias, dtype=torch.float32) + 0.5) / antialias - 0.5
    oy, ox = (o.reshape(1, -1) for o in torch.meshgrid(offs, offs, indexing="ij"))
    k = antialias * antialias
    subs, pixels = [], []
    for view, hits, img in zip(views, base, rgb):
        ids = hits.prim.reshape(H, W)
        ep = torch.nonzero(_edges(img.reshape(H, W, 3), ids).reshape(-1))[:, 0]
        near = F.pad(ids[None, None].to(torch.float64), (1, 1, 1, 1), mode="replicate")
        cand = _unique_rows(F.unfold(near, 3)[0].T.to(torch.int64)[ep])  # the 3x3 neighbourhood's primitives
        subs.append(
            view.cast_candidates(
                (u[ep][:, None] + ox).reshape(-1), (v[ep][:, None] + oy).reshape(-1), cand.repeat_interleave(k, 0)
            )
        )
        pixels.append(ep)
    sub_shadow = None
    if shadow is not None:  # shadow rays only at pixel centres; sub-pixel rays interpolate them
        sub_shadow = torch.cat(
            [
                _bilinear(
                    shadow[i * H * W : (i + 1) * H * W].reshape(H, W),
                    (u[ep][:, None] + ox).reshape(-1),
                    (v[ep][:, None] + oy).reshape(-1),
                )
                for i, ep in enumerate(pixels)
            ]
        )
    sub_rgb = shader.shade(_cat(subs), sub_shadow).reshape(-1, k, 3).mean(1)
    out, start = [], 0
    for img, hits, ep in zip(rgb, base, pixels):
        img = img.clone()
        img[ep] = sub_rgb[start : start + len(ep)]
        start += len(ep)
        out.append((img.reshape(H, W, 3), hits))
    return out


def _sensor(img: Tensor, g: np.random.Generator, gain: float, wb: np.ndarray, sigma: float) -> np.ndarray:
    """Linear RGB -> uint8: exposure and white balance, tone curve, gamma, Gaussian noise, rounding."""
    x = img * torch.as_tensor(wb * gain, dtype=torch.float32)
    x = (1.0 - torch.exp(-1.5 * x)).clamp(min=0.0) ** (1 / 2.2)
    gen = torch.Generator().manual_seed(int(g.integers(2**62)))
    x = x + sigma * torch.randn(x.shape, generator=gen)
    return (x.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).numpy()


@dataclass
class Frame:
    """One frame placed in its world: the rig (``pair``), the episode, the frame number, both cameras (left,
    right) in the world frame, and the frame's generator after the pose jitter (the reference pixel draws next)."""

    pair: CameraPair
    episode: Episode
    frame: int
    cameras: tuple[Camera, Camera]
    jitter: np.random.Generator


def frame_cameras(preset: str, seed: int, index: int, size: tuple[int, int] | None = None) -> Frame:
    """The cameras of sample ``index`` of ``seed`` at ``size`` (W, H; default the preset's) in their world."""
    pr = get_preset(preset)
    W, H = size or pr.size
    episode, frame = episode_of(preset, index)
    pair = sample_rig(pr, seed, episode, (W, H))
    ep = build_episode(preset, seed, episode)
    gf = rng(seed, episode, frame, STREAM_FRAME)
    x, y, heading = ep.path.pose(float(ep.frame_s[frame]))
    heading += math.radians(gf.uniform(-1.5, 1.5))
    lateral = gf.uniform(-0.25, 0.25)
    x, y = x - math.sin(heading) * lateral, y + math.cos(heading) * lateral
    Rw = _rz(heading)
    origin = np.array([x, y, 0.0])
    left, right = (
        Camera(R=Rw @ R, C=origin + Rw @ t, lens=lens, width=W, height=H)
        for R, t, lens in ((pair.left_R, pair.left_t, pair.left_lens), (pair.right_R, pair.right_t, pair.right_lens))
    )
    return Frame(pair, ep, frame, (left, right), gf)


def render_sample(
    preset: str, seed: int, index: int, size: tuple[int, int] | None = None, antialias: int = 2, shadows: bool = True
) -> RenderedSample:
    """Render sample ``index`` of ``seed`` (see the module docstring for what is drawn from which seed)."""
    pr = get_preset(preset)
    W, H = size or pr.size
    episode, frame = episode_of(preset, index)
    scene = frame_cameras(preset, seed, index, (W, H))
    pair, ep, cams, gf = scene.pair, scene.episode, scene.cameras, scene.jitter
    prims = frame_prims(ep, frame, np.stack([c.C for c in cams]))
    shader = _Shader(ep, prims)
    sun_dir = ep.env.sun_dir if shadows else None
    (left_lin, left_hits), (right_lin, _) = _render_pair(
        [View(prims, cam, pr.far_m) for cam in cams], shader, sun_dir, antialias
    )

    gs = rng(seed, episode, frame, STREAM_SENSOR)
    gain = math.exp(gs.normal(0.0, 0.12))
    sigma = gs.uniform(0.003, 0.012)
    left = _sensor(left_lin, gs, gain * math.exp(gs.normal(0, 0.015)), np.exp(gs.normal(0, 0.01, 3)), sigma)
    right = _sensor(right_lin, gs, gain * math.exp(gs.normal(0, 0.015)), np.exp(gs.normal(0, 0.01, 3)), sigma)

    depth = left_hits.t.reshape(H, W)
    b = abs(pair.rig.baseline)
    disparity = torch.where(torch.isfinite(depth), pair.left_lens.fx * b / depth, 0.0).to(torch.float32).numpy()
    ground = (left_hits.prim.reshape(H, W) == _GROUND_ID).numpy() & (disparity > 0)
    cand = np.flatnonzero(ground.reshape(-1))
    if len(cand) == 0:  # no ground in view (never seen in practice): fall back to any valid pixel
        cand = np.flatnonzero((disparity > 0).reshape(-1))
    pick = int(cand[gf.integers(len(cand))]) if len(cand) else 0
    v_ref, u_ref = divmod(pick, W)
    return RenderedSample(
        left=left,
        right=right,
        disparity=disparity,
        rig=pair.rig,
        u_ref=float(u_ref),
        v_ref=float(v_ref),
        d_ref=float(disparity[v_ref, u_ref]),
        episode=episode,
        frame=frame,
        town=ep.town,
        config=pr.config_of(episode),
        truth=pair.raw_rig(W, H),
    )


def render_samples(
    preset: str, seed: int, indices: Sequence[int], size: tuple[int, int] | None = None, antialias: int = 2
) -> list[RenderedSample]:
    """Render the samples ``indices`` of ``seed`` at ``size`` (W, H; default the preset's), one at a time."""
    get_preset(preset)
    if antialias < 1:
        raise ValueError(f"antialias must be >= 1, got {antialias}")
    return [render_sample(preset, seed, int(i), size, antialias) for i in indices]
