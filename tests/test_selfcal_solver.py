"""The self-calibration's solver internals (stereocalib.refine.selfcal, issue 30): per-pair sums, the Schur-
complement Levenberg-Marquardt step against a dense Gauss-Newton solve, the block Jacobians against finite
differences of the whole residual vector."""

from __future__ import annotations

import numpy as np
import pytest

from stereocalib.refine import adjustment, selfcal
from test_selfcal import PRIOR, PRIOR_SIGMA, TRUTH, W, drive


def _toy_problem(n_pairs=3, counts=(2, 3, 0)):
    index = np.concatenate([np.full(c, p) for p, c in enumerate(counts)])
    n = len(index)
    return adjustment.Problem(np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 2)), index, n_pairs, [], {}, {})


@pytest.mark.parametrize("counts", [(2, 3, 0), (0, 2, 3), (2, 0, 3), (0, 0, 4), (1, 1, 1)])
def test_per_pair_sums_count_every_point_whatever_pairs_are_empty(counts):
    """The old reduceat over clipped starts lost the last point when trailing pairs were empty ([2, 2, 0])."""
    problem = _toy_problem(counts=counts)
    sums = adjustment.per_pair(problem, np.ones(len(problem.pair_index)))
    np.testing.assert_array_equal(sums, counts)
    blocks = adjustment.per_pair(problem, np.ones((len(problem.pair_index), 2, 2)))
    np.testing.assert_array_equal(blocks[:, 0, 0], counts)


@pytest.fixture(scope="module")
def small_problem():
    """A real adjustment problem from an exact drive (noise 0.3 px), cut to 12 points a pair so that its dense
    Jacobian is small: (problem, x) near the solution, the free intrinsics with priors."""
    frames = drive(45.0, frames=6, points=600)
    start = (TRUTH["fx"] * 1.02, 1.0, TRUTH["u0"] + 3, TRUTH["v0"] - 2, 0.3)
    pairs, _ = selfcal.select_pairs(frames, start)
    for p in pairs:
        p.subset(np.arange(min(12, len(p.first))))
    prior = {n: (TRUTH[n], PRIOR_SIGMA[n]) for n in ("fx", "u0", "v0")} | {"aspect": (1.0, selfcal.ASPECT_SIGMA)}
    prior |= {"doffs": (0.0, 1.0)}
    problem = selfcal._problem(pairs, list(selfcal.INTRINSICS), {}, prior)
    return problem, selfcal._initial_vector(problem, pairs, start)


def _dense(problem, x, noise=1.0):
    """Dense Jacobian (central differences of the whole residual vector, prior rows included) and residuals."""

    def residuals(y):
        return np.concatenate([problem.residuals(y).ravel() / noise, problem.prior_residuals(y)])

    J = np.empty((len(residuals(x)), len(x)))
    for c in range(len(x)):
        h = 1e-6 * max(abs(x[c]), 1.0)
        up, down = x.copy(), x.copy()
        up[c] += h
        down[c] -= h
        J[:, c] = (residuals(up) - residuals(down)) / (2 * h)
    return J, residuals(x)


def test_block_jacobians_match_finite_differences_of_the_whole_residual_vector(small_problem):
    problem, x = small_problem
    J, _ = _dense(problem, x)
    camera, point = problem.jacobians(x)
    k, P = problem.k, problem.n_pairs
    for n in (0, len(problem.first) // 2, len(problem.first) - 1):
        rows = slice(8 * n, 8 * n + 8)
        p = problem.pair_index[n]
        np.testing.assert_allclose(camera[n, :, :k], J[rows, :k], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(camera[n, :, k:], J[rows, k + 6 * p : k + 6 * p + 6], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(point[n], J[rows, k + 6 * P + 3 * n : k + 6 * P + 3 * n + 3], rtol=1e-5, atol=1e-6)
        others = np.delete(J[rows], np.r_[0:k, k + 6 * p : k + 6 * p + 6, k + 6 * P + 3 * n : k + 6 * P + 3 * n + 3], 1)
        assert np.abs(others).max() < 1e-8  # a point's residuals depend on nothing else


@pytest.mark.parametrize("damping", [0.0, 1e-3, 1.0])
def test_the_schur_step_is_the_dense_damped_gauss_newton_step(small_problem, damping):
    """With every residual inside the Huber threshold (noise large), the eliminated step equals the solve of the
    dense system (H + damping diag(H_data)) dx = -g with the prior's Hessian scaled by (1 + damping)."""
    problem, x = small_problem
    noise = 50.0  # all residuals well below HUBER: weights 1, a plain least-squares problem
    normal = adjustment.normal_equations(problem, x, problem.residuals(x), noise)
    step = adjustment.lm_step(problem, normal, damping)
    J, r = _dense(problem, x, noise)
    n_data = 8 * len(problem.first)
    H_data = J[:n_data].T @ J[:n_data]
    H_prior = J[n_data:].T @ J[n_data:]
    H = H_data + H_prior + damping * (np.diag(np.diag(H_data)) + H_prior)
    dense = -np.linalg.solve(H, J.T @ r)
    k = problem.k
    np.testing.assert_allclose(step[:k], dense[:k], rtol=1e-4, atol=1e-6 * np.abs(dense[:k]).max())
    np.testing.assert_allclose(step, dense, rtol=1e-3, atol=1e-5 * np.abs(dense).max())


def test_the_statistical_sigmas_hold_over_seeds():
    """z-scores over several seeds of an exact drive (0.3 px noise), not one seed's margin: the errors of fx, u0
    and v0 over their statistical sigmas stay within 3.5 and most within 2 (a sigma 2x too small fails)."""
    z = []
    for seed in range(6):
        r = selfcal.self_calibrate(drive(45.0, seed=seed), PRIOR, PRIOR_SIGMA, W)
        sigma = r.diagnostics["statistical_sigma"]
        z += [(r.values[n] - TRUTH[n]) / sigma[n] for n in ("fx", "u0", "v0")]
    z = np.abs(np.array(z))
    assert z.max() < 3.5, z.round(2)
    assert np.mean(z <= 2.0) >= 0.8, z.round(2)


def _final_normal(frames):
    """The normal equations of a turning drive's final solve, and the problem (the intrinsics free, with priors)."""
    start = (TRUTH["fx"], 1.0, TRUTH["u0"], TRUTH["v0"], 0.0)
    pairs, _ = selfcal.select_pairs(frames, start)
    prior = {n: (TRUTH[n], PRIOR_SIGMA[n]) for n in ("fx", "u0", "v0")} | {"aspect": (1.0, selfcal.ASPECT_SIGMA)}
    problem = selfcal._problem(pairs, ["fx", "aspect", "u0", "v0"], {"doffs": 0.0}, prior)
    x, _, _ = adjustment.adjust(problem, selfcal._initial_vector(problem, pairs, start), 0.3)
    return problem, adjustment.adjust(problem, x, 0.3)[2]


def test_the_pairs_scores_sum_to_the_priors_pull_at_the_optimum():
    problem, normal = _final_normal(drive(45.0, seed=1))
    scores = adjustment.pair_scores(problem, normal)
    total = scores.sum(axis=0) + normal.prior_gradient
    assert np.all(np.abs(total) < 1e-2 * np.sqrt(np.sum(scores**2, axis=0))), total


def test_the_sandwich_agrees_with_the_formal_covariance_when_the_noise_model_holds():
    """Gaussian noise of the assumed size, independent pairs: the pairs' scatter says what the curvature says."""
    ratios = []
    for seed in range(3):
        problem, normal = _final_normal(drive(45.0, seed=seed))
        formal = np.diag(adjustment.covariance_of(adjustment.intrinsic_information(problem, normal)))
        ratios.append(np.sqrt(np.diag(adjustment.sandwich_covariance(problem, normal)) / formal))
    ratio = np.median(ratios, axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.7)), ratio


def test_the_sandwich_grows_when_the_pairs_disagree():
    """A disparity offset that changes from frame to frame (what no model term absorbs) makes the pairs pull the
    principal point different ways: the sandwich sees it, the formal covariance (noise only) does not."""
    frames = drive(45.0, seed=1)
    g = np.random.default_rng(5)
    for f in frames:
        f.right[:, 0] += g.normal(0, 1.5)
    problem, normal = _final_normal(frames)
    formal = np.diag(adjustment.covariance_of(adjustment.intrinsic_information(problem, normal)))
    sandwich = np.diag(adjustment.sandwich_covariance(problem, normal))
    assert np.sqrt(sandwich[2] / formal[2]) > 2.0, (sandwich, formal)  # u0
