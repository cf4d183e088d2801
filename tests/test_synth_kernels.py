"""The ray caster's compiled loops against independent float64 geometry, and its culling against no culling."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stereocalib.synth import kernels
from stereocalib.synth.presets import get_preset, sample_rig
from stereocalib.synth.raycast import Camera, View
from stereocalib.synth.render import _rz
from stereocalib.synth.world import build_episode, frame_prims


def _nearest_float64(d, lo, hi, centre, radius):
    """Brute force: the nearest positive hit (t, index) of each ray from the origin, boxes then spheres."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = lo[None] / d[:, None], hi[None] / d[:, None]  # (N, B, 3)
        tnear = np.minimum(t1, t2).max(-1)
        tfar = np.maximum(t1, t2).min(-1)
    t_box = np.where((tnear <= tfar) & (tnear > 1e-3), tnear, np.inf)
    dd = (d * d).sum(-1)[:, None]
    b = d @ centre.T
    disc = b * b - dd * ((centre * centre).sum(-1) - radius**2)[None]
    t_sph = (b - np.sqrt(np.maximum(disc, 0))) / dd
    t_sph = np.where((disc >= 0) & (t_sph > 1e-3), t_sph, np.inf)
    t_all = np.concatenate([t_box, t_sph], 1)
    return t_all.min(1), t_all.argmin(1)


def test_box_and_sphere_hits_match_float64_geometry():
    g = np.random.default_rng(3)
    lo = g.uniform(-20, 20, (40, 3))
    hi = lo + g.uniform(0.2, 6, (40, 3))
    centre = g.uniform(-20, 20, (25, 3))
    radius = g.uniform(0.3, 3, 25)
    d = g.normal(size=(3000, 3))
    t_ref, i_ref = _nearest_float64(d, lo, hi, centre, radius)
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    key = np.full(len(d), kernels.BIG, np.int64)
    cand = np.tile(np.arange(2, 2 + 65), (len(d), 1))
    kernels.nearest_candidates(key, f32(d), cand, f32(lo), f32(hi), f32(centre), f32(radius), 40, np.float32(1e-3))
    hit = key != kernels.BIG
    assert hit.sum() > 500 and np.array_equal(hit, np.isfinite(t_ref))
    t = (key[hit] >> kernels.ID_BITS).astype(np.int32).view(np.float32)
    ids = (key[hit] & ((1 << kernels.ID_BITS) - 1)) - 2
    np.testing.assert_allclose(t, t_ref[hit], rtol=5e-5)  # float32; sphere roots lose digits to cancellation
    assert np.mean(ids == i_ref[hit]) > 0.999  # only float32 near-ties may pick the other solid


@pytest.mark.parametrize("preset_name", ["driving", "raw", "raw-fisheye"])
def test_tiled_culling_finds_the_same_nearest_hits_as_testing_everything(preset_name):
    """The base pass culls primitives by image tiles (angle tiles through a distorting lens) and depth tiers;
    it must lose no nearest hit."""
    preset = get_preset(preset_name)
    for seed, episode in ((0, 0), (1, 3)):
        pair = sample_rig(preset, seed, episode, (160, 80))
        ep = build_episode(preset_name, seed, episode)
        x, y, heading = ep.path.pose(float(ep.frame_s[2]))
        Rw = _rz(heading)
        for R, t, lens in ((pair.left_R, pair.left_t, pair.left_lens), (pair.right_R, pair.right_t, pair.right_lens)):
            cam = Camera(R=Rw @ R, C=np.array([x, y, 0.0]) + Rw @ t, lens=lens, width=160, height=80)
            view = View(frame_prims(ep, 2, cam.C[None]), cam, preset.far_m)
            v, u = torch.meshgrid(torch.arange(80.0), torch.arange(160.0), indexing="ij")
            u, v = u.reshape(-1), v.reshape(-1)
            culled = view.cast(u, v)
            n_solids = view.n_boxes + len(view._arrays[2])
            everything = view.cast_candidates(u, v, torch.arange(2, 2 + n_solids).expand(len(u), n_solids).contiguous())
            assert len(view.ids) < n_solids  # culling did leave solids out
            assert torch.equal(culled.prim, everything.prim) and torch.equal(culled.t, everything.t)
            assert (culled.prim >= 2).float().mean() > 0.2 and math.isfinite(float(culled.t.min()))
