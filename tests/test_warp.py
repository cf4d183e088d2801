"""View synthesis (synth.warp): exact shifts, z-buffer occlusion, background-side hole filling, no holes."""

import numpy as np
import pytest
import torch

from stereocalib.errors import StereocalibError
from stereocalib.synth.warp import synthesize_right

RNG = np.random.default_rng(0)


def test_constant_integer_disparity_is_an_exact_shift():
    H, W, d = 6, 20, 3
    left = RNG.integers(0, 256, (H, W, 3), dtype=np.uint8)
    right, valid = synthesize_right(left, np.full((H, W), float(d)))
    assert right.dtype == np.uint8 and right.shape == left.shape
    np.testing.assert_array_equal(right[:, : W - d], left[:, d:])
    assert valid[:, : W - d].all() and not valid[:, W - d :].any()
    # The right border has only one neighbour: it is replicated.
    np.testing.assert_array_equal(right[:, W - d :], np.repeat(left[:, W - 1 : W], d, axis=1))


def test_constant_fractional_disparity_interpolates_linearly():
    H, W = 4, 16
    left = RNG.random((H, W, 3))
    right, valid = synthesize_right(left, np.full((H, W), 2.5))
    expected = 0.5 * (left[:, 2:-1] + left[:, 3:])
    np.testing.assert_allclose(right[:, : W - 3], expected, atol=1e-12)
    assert valid[:, : W - 3].all() and not valid[:, W - 3 :].any()


def test_slanted_surface_has_no_cracks_and_follows_the_geometry():
    # One row of a slanted plane: d(u) = 3 + 0.05 u, texture sin(0.3 u); the right pixel x sees u = (x + 3) / 0.95.
    W = 60
    u = np.arange(W, dtype=np.float64)
    left = np.sin(0.3 * u)[None, :]
    disp = (3 + 0.05 * u)[None, :]
    right, valid = synthesize_right(left, disp)
    x = np.arange(W)
    inside = (x + 3) / 0.95 <= W - 1
    assert valid[0, inside].all()
    # Linear interpolation of sin(0.3 u) errs at most 0.3^2 / 8 per unit step.
    np.testing.assert_allclose(right[0, inside], np.sin(0.3 * (x[inside] + 3) / 0.95), atol=0.3**2 / 8 + 1e-9)


def _square_scene():
    H, W = 20, 30
    left = RNG.random((H, W, 3)) * 0.5 + 0.25
    disp = np.full((H, W), 2.0)
    disp[5:15, 10:20] = 6.0  # a foreground square
    left[5:15, 10:20] = RNG.random((10, 10, 3)) * 0.5 + 0.25
    return left, disp


def test_foreground_hides_background_and_disocclusion_is_filled_from_the_background():
    left, disp = _square_scene()
    right, valid = synthesize_right(left, disp)
    rows = slice(5, 15)
    # Z-buffer: the square (shifted by 6) covers the background pixels that also land on columns 4..13.
    np.testing.assert_array_equal(right[rows, 4:14], left[rows, 10:20])
    # Disocclusion: right columns 14..17 are background hidden behind the square in the left view (width 6 - 2).
    assert not valid[rows, 14:18].any() and valid[rows, 18:28].all()
    # ... filled from the background side (the neighbour at column 18, which is left column 20), not the square.
    np.testing.assert_array_equal(right[rows, 14:18], np.repeat(left[rows, 20:21], 4, axis=1))
    # Rows without the square are a plain shift by 2.
    np.testing.assert_array_equal(right[:5, :28], left[:5, 2:])


def test_output_has_no_holes_even_with_invalid_disparity():
    H, W = 24, 40
    left = RNG.random((H, W, 3)) * 0.5 + 0.5  # every real colour is >= 0.5
    disp = RNG.uniform(0.5, 8.0, (H, W))
    disp[RNG.random((H, W)) < 0.2] = np.nan
    disp[3] = 0.0  # a whole row invalid
    right, valid = synthesize_right(left, disp)
    assert not valid[3].any() and not valid.all()
    assert np.isfinite(right).all() and (right >= 0.5).all()


def test_torch_and_layouts_agree_with_numpy():
    left, disp = _square_scene()
    ref, ref_valid = synthesize_right(left, disp)
    chw = torch.from_numpy(np.moveaxis(left, -1, 0).copy()).float()
    right, valid = synthesize_right(chw, torch.from_numpy(disp).float())
    assert isinstance(right, torch.Tensor) and right.shape == chw.shape and right.dtype == torch.float32
    assert valid.dtype == torch.bool
    np.testing.assert_allclose(right.permute(1, 2, 0).numpy(), ref, atol=1e-6)
    np.testing.assert_array_equal(valid.numpy(), ref_valid)
    grey, _ = synthesize_right(left[..., 0], disp)
    np.testing.assert_array_equal(grey, ref[..., 0])


def test_shape_mismatch_is_a_user_error():
    with pytest.raises(StereocalibError, match="does not match"):
        synthesize_right(np.zeros((4, 5, 3)), np.ones((5, 4)))


def test_warping_a_rendered_left_view_reproduces_the_rendered_right_view():
    from stereocalib.synth.render import render_samples

    for s in render_samples("driving", 3, [0, 13], size=(96, 48), antialias=1):
        d = s.disparity.astype(np.float64)
        right = s.right.astype(np.float64)
        warped, valid = synthesize_right(s.left, d)
        shifted, valid_shifted = synthesize_right(s.left, np.where(d > 0, d + 2.0, 0.0))
        both = valid & valid_shifted
        assert both.mean() > 0.3
        err = np.abs(warped.astype(np.float64) - right)[both].mean()
        err_shift = np.abs(shifted.astype(np.float64) - right)[both].mean()
        assert err < 0.5 * err_shift, (err, err_shift)
