"""Training augmentations: the zoom's labels follow the camera model, the photometric changes leave labels alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stereocalib.core.params import OUTPUTS
from stereocalib.datasets.sample import make_sample
from stereocalib.errors import StereocalibError
from stereocalib.synth.render import render_samples
from stereocalib.training import augment
from stereocalib.training.config import TrainConfig
from stereocalib.training.transforms import PrepareSample


@pytest.fixture(scope="module")
def sample():
    s = render_samples("driving", 5, [3], size=(96, 48), antialias=1)[0]
    return make_sample(s.left, s.right, s.rig, s.disparity, s.u_ref, s.v_ref, s.d_ref)


def test_zoom_crops_images_and_moves_the_principal_point_by_the_offset(sample):
    for seed in range(20):
        g = torch.Generator().manual_seed(seed)
        ref = (*(float(x) for x in sample["ref"]), float(sample["target"][OUTPUTS.index("disparity")]))
        (left, right), disp, rig, (u, v, d) = augment.zoom(
            (sample["left"], sample["right"]), sample["disparity"], sample["rig"], ref, g
        )
        x0, y0 = sample["rig"].u0 - rig.u0, sample["rig"].v0 - rig.v0
        assert x0 == int(x0) and y0 == int(y0) and rig.fx == sample["rig"].fx and rig.fy == sample["rig"].fy
        h, w = left.shape[-2:]
        x0, y0 = int(x0), int(y0)
        assert 0.6 * 96 - 1 <= w <= 96 and abs(w / h - 2) < 0.1
        assert abs((x0 + w / 2) - 48) <= 0.15 * w and abs((y0 + h / 2) - 24) <= 0.15 * h  # centred
        assert torch.equal(left, sample["left"][:, y0 : y0 + h, x0 : x0 + w])
        assert torch.equal(right, sample["right"][:, y0 : y0 + h, x0 : x0 + w])
        # The reference pixel lies in the window with its true disparity, and it is the same 3D point.
        assert 0 <= u <= w - 1 and 0 <= v <= h - 1 and d == pytest.approx(float(disp[int(v), int(u)]))
        original = sample["rig"].pixel_to_vehicle(u + x0, v + y0, d)
        np.testing.assert_allclose(rig.pixel_to_vehicle(u, v, d), original, rtol=1e-9, atol=1e-9)


def test_prepare_sample_full_augmentation_labels_the_window(sample):
    prepare = PrepareSample((64, 32), points=4, mirror=False, augment="full")
    out = prepare(sample, torch.Generator().manual_seed(1))
    w, h = (int(x) for x in out["size"])
    assert out["left"].shape == (3, 32, 64) and (w, h) != (96, 48)
    target = dict(zip(OUTPUTS, out["target"].tolist()))
    assert target["fx"] == pytest.approx(sample["rig"].fx) and target["u0"] < sample["rig"].u0
    assert all(math.isfinite(target[n]) for n in ("X", "Y", "Z"))
    u, v, d = out["points"][:, 0], out["points"][:, 1], out["points"][:, 2]
    assert bool(((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1) & (d > 0)).all())  # dense points in the window


def test_photometric_changes_images_not_labels_and_is_seeded(sample):
    plain = PrepareSample((64, 32))(sample)
    a = PrepareSample((64, 32), augment="photometric")(sample, torch.Generator().manual_seed(7))
    b = PrepareSample((64, 32), augment="photometric")(sample, torch.Generator().manual_seed(7))
    assert torch.equal(a["left"], b["left"]) and torch.equal(a["right"], b["right"])
    torch.testing.assert_close(a["target"], plain["target"], rtol=0, atol=0, equal_nan=True)
    assert torch.equal(a["ref"], plain["ref"]) and torch.equal(a["size"], plain["size"])
    assert not torch.equal(a["left"], plain["left"])
    changed, gray = 0, 0
    for seed in range(40):
        left, right = augment.photometric(sample["left"], sample["right"], torch.Generator().manual_seed(seed))
        assert left.shape == sample["left"].shape and 0 <= float(left.min()) and float(right.max()) <= 1
        changed += float((left - sample["left"]).abs().mean()) > 0.01
        if torch.equal(left[0], left[1]) and torch.equal(left[1], left[2]):
            gray += 1
            assert torch.equal(right[0], right[2])  # both cameras monochrome
    assert changed >= 30 and 1 <= gray <= 15


def test_hide_flattens_the_same_band_of_both_images_and_keeps_the_labels(sample):
    left0, right0 = sample["left"], sample["right"]
    H = left0.shape[-2]
    sides = set()
    for seed in range(30):
        left, right = augment.hide(left0, right0, torch.Generator().manual_seed(seed))
        flat = [bool((img[:, r] == img[:, r, :1]).all()) and not bool((img[:, r] == img0[:, r]).all())
                for img, img0 in ((left, left0), (right, right0)) for r in range(H)]  # fmt: skip
        left_rows, right_rows = flat[:H], flat[H:]
        assert left_rows == right_rows  # the same rows in both cameras
        hidden = [r for r in range(H) if left_rows[r]]
        assert 0.3 * H - 1 <= len(hidden) <= 0.7 * H + 1
        assert hidden == list(range(hidden[0], hidden[0] + len(hidden))) and hidden[0] in (0, H - len(hidden))
        sides.add(hidden[0] == 0)
        kept = [r for r in range(H) if r not in hidden]
        assert torch.equal(left[:, kept], left0[:, kept]) and torch.equal(right[:, kept], right0[:, kept])
        band = slice(hidden[0], hidden[-1] + 1)  # each image's own mean colour over the band
        torch.testing.assert_close(left[:, band, 0], left0[:, band].mean((1, 2))[:, None].expand(-1, len(hidden)))
    assert sides == {True, False}  # upper and lower parts both occur
    plain = PrepareSample((64, 32))(sample, torch.Generator().manual_seed(3))
    hidden = PrepareSample((64, 32), hide=1.0)(sample, torch.Generator().manual_seed(3))
    torch.testing.assert_close(hidden["target"], plain["target"], rtol=0, atol=0, equal_nan=True)
    assert not torch.equal(hidden["left"], plain["left"])
    # hide = 0 draws nothing: the other augmentations see the random numbers they saw before.
    a = PrepareSample((64, 32), mirror=True, augment="photometric")(sample, torch.Generator().manual_seed(5))
    b = PrepareSample((64, 32), mirror=True, augment="photometric", hide=0.0)(sample, torch.Generator().manual_seed(5))
    assert torch.equal(a["left"], b["left"]) and torch.equal(a["target"], b["target"])
    with pytest.raises(StereocalibError, match="hide: a probability"):
        TrainConfig.from_dict({"hide": 1.5})
