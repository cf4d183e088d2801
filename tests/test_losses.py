"""Losses: Baseline MAE, the separated Camera Projection Loss (paper Eq. 7), CPL-A weights, guards and masks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from stereocalib.core.camera import StereoRig
from stereocalib.core.params import OUTPUTS, POINT
from stereocalib.datasets.sample import collate, make_sample
from stereocalib.models import CalibrationNet
from stereocalib.models.losses import AdaptiveWeights, CalibrationLoss, back_project, baseline_terms, cpl_terms

W, H = 64, 32
SCALE = torch.tensor([5.0, 2.0, 1.0], dtype=torch.float64)


def random_rig(rng: np.random.Generator) -> StereoRig:
    fx = rng.uniform(40, 80)
    return StereoRig(
        fx=fx,
        fy=fx * rng.uniform(0.97, 1.03),
        u0=rng.uniform(28, 36),
        v0=rng.uniform(13, 19),
        baseline=rng.uniform(0.2, 0.6),
        tx=rng.uniform(1, 2),
        ty=rng.uniform(-0.3, 0.3),
        tz=rng.uniform(1.1, 1.8),
        pitch=rng.uniform(-0.05, 0.1),
        yaw=rng.uniform(-0.05, 0.05),
        roll=rng.uniform(-0.05, 0.05),
    )


def batch_of(n: int = 6, seed: int = 0, with_points: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(n):
        disparity = rng.uniform(1.0, 8.0, (H, W)).astype(np.float32)
        u, v = float(rng.integers(W)), float(rng.integers(H))
        samples.append(
            make_sample(
                torch.rand(3, H, W),
                torch.rand(3, H, W),
                random_rig(rng),
                disparity,
                u_ref=u,
                v_ref=v,
                d_ref=float(disparity[int(v), int(u)]),
            )
        )
    batch = collate(samples)
    batch["size"] = torch.tensor([[float(W), float(H)]] * n)
    if with_points:
        uvd = [rng.uniform((0, 0, 1.0), (W - 1, H - 1, 8.0), (with_points, 3)) for _ in range(n)]
        batch["points"] = torch.tensor(np.stack(uvd)).float()
    return batch


def truth_of(batch: dict, names=OUTPUTS) -> torch.Tensor:
    return batch["target"][:, [OUTPUTS.index(n) for n in names]].double()


def test_cpl_with_ground_truth_predictions_is_zero():
    batch = batch_of(with_points=5)
    terms = cpl_terms(truth_of(batch), OUTPUTS, batch["target"], batch["ref"], SCALE, batch["points"])
    assert terms.shape == (len(OUTPUTS),)
    assert torch.allclose(terms, torch.zeros_like(terms), atol=1e-9)
    loss = CalibrationLoss("cpl-u", OUTPUTS)
    total, _ = loss(torch.zeros(6, 15), torch.zeros(6, 15), truth_of(batch), batch, SCALE)
    assert abs(float(total)) < 1e-9


def test_separated_terms_swap_only_their_own_parameter():
    """Eq. 7: an error in fx alone shows in L_fx only, and equals the 3D error of an independent numpy rig."""
    batch = batch_of(n=1)
    pred = truth_of(batch)
    pred[0, OUTPUTS.index("fx")] *= 1.1
    terms = cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE)
    nonzero = [n for n, t in zip(OUTPUTS, terms) if abs(float(t)) > 1e-12]
    assert nonzero == ["fx"]
    rig = batch["rig"][0]
    u, v = batch["ref"][0].tolist()
    d = float(batch["target"][0, OUTPUTS.index("disparity")])
    true_point = np.array(rig.pixel_to_vehicle(u, v, d))
    moved = np.array(rig.replace(fx=rig.fx * 1.1).pixel_to_vehicle(u, v, d))
    expected = np.mean(np.abs(moved - true_point) / SCALE.numpy())
    assert float(terms[OUTPUTS.index("fx")]) == pytest.approx(expected, rel=1e-5)


def test_point_terms_compare_the_predicted_point_in_scale_units():
    batch = batch_of(n=3)
    pred = truth_of(batch)
    pred[:, OUTPUTS.index("Y")] += 0.5
    terms = cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE)
    assert float(terms[OUTPUTS.index("Y")]) == pytest.approx(0.5 / 2.0)
    assert float(terms.abs().sum() - terms[OUTPUTS.index("Y")]) == pytest.approx(0.0, abs=1e-12)


def test_dense_points_leave_the_disparity_term_to_the_reference_pixel():
    batch = batch_of(n=4, with_points=7)
    pred = truth_of(batch)
    pred[:, OUTPUTS.index("disparity")] *= 0.8
    pred[:, OUTPUTS.index("pitch")] += 0.02
    dense = cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE, batch["points"])
    single = cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE)
    k = OUTPUTS.index("disparity")
    assert float(dense[k]) == pytest.approx(float(single[k]))
    assert float(dense[k]) > 0
    assert float(dense[OUTPUTS.index("pitch")]) != pytest.approx(float(single[OUTPUTS.index("pitch")]))


def test_gradcheck_of_the_cpl_layers():
    batch = batch_of(n=3, with_points=2)
    g = torch.Generator().manual_seed(1)
    truth = truth_of(batch)
    sign = torch.randn(3, 15, generator=g, dtype=torch.float64).sign()
    pred = (truth + sign * (0.02 + 0.05 * truth.abs())).requires_grad_()  # away from the kinks of |.|
    target, ref, points = batch["target"].double(), batch["ref"].double(), batch["points"].double()
    assert torch.autograd.gradcheck(lambda p: cpl_terms(p, OUTPUTS, target, ref, SCALE, points), (pred,))
    params = truth_of(batch, [n for n in OUTPUTS if n not in POINT])[:, None, :].clone().requires_grad_()
    uvd = points.clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda p, x: back_project(p, x[..., 0], x[..., 1], x[..., 2], 1e-3), (params, uvd))


def test_back_project_matches_the_stereo_rig():
    batch = batch_of(n=2, with_points=3)
    params = truth_of(batch, [n for n in OUTPUTS if n not in POINT])
    pts = batch["points"].double()
    got = back_project(params, pts[..., 0], pts[..., 1], pts[..., 2], 1e-3)
    for b, rig in enumerate(batch["rig"]):
        want = np.stack(rig.pixel_to_vehicle(*pts[b].numpy().T), -1)
        np.testing.assert_allclose(got[b].numpy(), want, rtol=1e-6, atol=1e-5)  # labels are float32


def test_disparity_towards_zero_gives_finite_losses_and_gradients():
    batch = batch_of(n=4, with_points=3)
    for d in (0.0, -1.0, 1e-30):
        pred = truth_of(batch)
        pred[:, OUTPUTS.index("disparity")] = d
        pred.requires_grad_()
        for kind in ("cpl-u", "cpl-a"):
            total, terms = CalibrationLoss(kind, OUTPUTS, min_disparity=0.01)(
                torch.zeros(4, 15), torch.zeros(4, 15), pred, batch, SCALE
            )
            total.backward()
            assert torch.isfinite(terms).all() and torch.isfinite(pred.grad).all()
            pred.grad = None
    # Through the network's decoding: a huge negative log-disparity output decodes to ~0 px.
    model = CalibrationNet("sn", "small", loss="cpl-u", min_disparity=0.01)
    model.codec.fit(batch["target"], batch["size"])
    z = torch.zeros(4, 15, requires_grad=True)
    z_in = z.clone()
    z_in[:, OUTPUTS.index("disparity")] = -1e4
    total, _ = model.loss(z_in, batch)
    total.backward()
    assert torch.isfinite(total) and torch.isfinite(z.grad).all()


def test_unknown_labels_are_masked_without_nan_gradients():
    batch = batch_of(n=4, with_points=2)
    pred = (truth_of(batch) * 1.05).requires_grad_()
    clean = cpl_terms(pred[1:], OUTPUTS, batch["target"][1:], batch["ref"][1:], SCALE, batch["points"][1:])
    batch["target"][0, OUTPUTS.index("baseline")] = float("nan")
    batch["points"][2, 0] = float("nan")
    terms = cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE, batch["points"])
    terms.sum().backward()
    assert torch.isfinite(pred.grad).all() and (pred.grad[0, :12] == 0).all()
    assert torch.isfinite(terms).all()
    # Sample 0 (unknown baseline) is left out of every camera term; only its point terms remain.
    assert terms[OUTPUTS.index("fx")] != clean[OUTPUTS.index("fx")]  # sample 2 lost a point
    k = OUTPUTS.index("disparity")
    assert float(terms[k].detach()) == pytest.approx(float(clean[k].detach()))
    # An unknown roll counts as 0 in the other terms but is not a target: only the other samples train it.
    batch["target"][1, OUTPUTS.index("roll")] = float("nan")
    pred.grad = None
    cpl_terms(pred, OUTPUTS, batch["target"], batch["ref"], SCALE, batch["points"])[OUTPUTS.index("roll")].backward()
    roll_grad = pred.grad[:, OUTPUTS.index("roll")]
    assert roll_grad[1] == 0 and roll_grad[0] == 0 and (roll_grad[2:] != 0).all()
    z_true = torch.tensor([[0.5, float("nan")], [1.0, 2.0]])
    z_pred = torch.tensor([[0.0, 5.0], [0.0, 1.0]], requires_grad=True)
    base = baseline_terms(z_pred, z_true)
    base.sum().backward()
    assert base.tolist() == pytest.approx([0.75, 1.0]) and z_pred.grad[0, 1] == 0


@pytest.mark.parametrize("kind", ["baseline", "cpl-u", "cpl-a"])
def test_every_loss_reaches_every_head(kind):
    torch.manual_seed(0)
    batch = batch_of(n=6, with_points=3)
    model = CalibrationNet("mn", "small", loss=kind)
    model.codec.fit(batch["target"], batch["size"])
    total, terms = model.loss(model(batch["left"], batch["right"]), batch)
    total.backward()
    for name, head in zip(model.names, model.heads):
        grad = head.mlp[-1].weight.grad
        assert grad is not None and grad.abs().sum() > 0, f"{kind}: no gradient reaches the {name} head"
    assert all(p.grad is not None for p in model.backbones.parameters())
    if kind == "cpl-a":
        assert (model.criterion.adaptive.log_scale.grad != 0).all()


def test_adaptive_weights_converge_to_inverse_losses_and_never_collapse():
    """exp(-s) L + s is minimised at exp(-s) = 1 / L: the weights track the losses, bounded away from 0."""
    terms = torch.tensor([0.02, 0.5, 3.0, 40.0])
    weights = AdaptiveWeights(4)
    opt = torch.optim.Adam(weights.parameters(), lr=0.05)
    for _ in range(2000):
        opt.zero_grad()
        weights(terms).backward()
        opt.step()
    assert weights.weights().tolist() == pytest.approx((1 / terms).tolist(), rel=1e-2)
    assert float(weights(terms).detach()) == pytest.approx(float(len(terms) + terms.log().sum()), rel=1e-3)


def test_cpl_a_weights_stay_bounded_during_training():
    torch.manual_seed(0)
    batch = batch_of(n=8, seed=3)
    model = CalibrationNet("sn", "small", loss="cpl-a")
    model.codec.fit(batch["target"], batch["size"])
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(40):
        opt.zero_grad()
        total, terms = model.loss(model(batch["left"], batch["right"]), batch)
        total.backward()
        opt.step()
    w = model.criterion.weights()
    assert torch.isfinite(w).all() and w.min() > 0.5, w
    assert w.max() > 1.05  # the weights did move (terms the net fits get more weight)
    assert math.isfinite(float(total.detach()))
