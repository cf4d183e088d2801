"""Metrics on hand-computed examples (the arithmetic is written beside each assertion)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from stereocalib.evaluation import metrics as m

NAN = math.nan


# --- NMAE --------------------------------------------------------------------------------------------------
def test_mae_and_nmae_hand_example():
    y, p = [2.0, -4.0, 6.0], [3.0, -4.0, 3.0]
    # |errors| = 1, 0, 3 -> MAE = 4/3; mean(|y|) = (2 + 4 + 6) / 3 = 4 -> NMAE = (4/3) / 4 = 1/3
    assert m.mae(y, p) == pytest.approx(4 / 3)
    assert m.nmae(y, p) == pytest.approx(1 / 3)


def test_nmae_paper_signed_mean_gives_negative_and_truncates():
    y, p = [-2.0, -4.0, -1.0], [-1.0, -4.0, -2.0]
    # |errors| = 1, 0, 1 -> MAE = 2/3; mean(|y|) = 7/3 -> NMAE = 2/7 = 0.285714...
    assert m.nmae(y, p) == pytest.approx(2 / 7)
    # signed mean(y) = -7/3 -> (2/3) / (-7/3) = -0.285714... truncated toward zero: -0.285 (rounding: -0.286)
    assert m.nmae_paper(y, p) == -0.285


def test_nmae_paper_truncates_positive_values_down():
    # MAE = 0.5 (errors 0, 1), signed mean = (1 + 2) / 2 = 1.5 -> 0.3333... -> 0.333; and 2/3 -> 0.666
    assert m.nmae_paper([1.0, 2.0], [1.0, 3.0]) == 0.333
    assert m.nmae_paper([1.0, 2.0], [1.0, 4.0]) == 0.666  # MAE 1 / 1.5 = 0.6666..., rounding would give 0.667


def test_truncate():
    assert m.truncate(0.1239) == 0.123
    assert m.truncate(-0.1239) == -0.123
    assert m.truncate(0.57) == 0.57  # 0.57 * 1000 = 569.999... in binary; the decimal repr is truncated
    assert list(m.truncate([1.9999, -2.0001, NAN])[:2]) == [1.999, -2.0]
    assert m.truncate((0.5 - 0.4) / 0.8) == 0.125  # computes as 0.12499999999999997: float noise is not a digit


def test_nan_ground_truth_is_skipped_and_counted():
    y, p = [1.0, NAN, 3.0], [2.0, 100.0, 3.0]
    # valid samples 0 and 2: errors 1, 0 -> MAE 0.5; mean(|y|) = 2 -> NMAE 0.25
    assert m.count_valid(y) == 2
    assert m.mae(y, p) == 0.5
    assert m.nmae(y, p) == 0.25
    assert m.median_ae(y, p) == 0.5


def test_nan_prediction_is_not_skipped():
    assert math.isnan(m.mae([1.0, 2.0], [1.0, NAN]))
    assert math.isnan(m.nmae([1.0, 2.0], [1.0, NAN]))
    assert math.isnan(m.median_ae([1.0, 2.0], [1.0, NAN]))


def test_undefined_cases_are_nan():
    assert math.isnan(m.nmae([0.0, 0.0], [0.1, 0.0]))  # mean(|y|) = 0, e.g. roll on Cityscapes
    assert math.isnan(m.mae([NAN, NAN], [1.0, 2.0]))  # no valid sample
    assert m.count_valid([NAN, NAN]) == 0


def test_columns_are_independent_parameters():
    y = np.array([[1.0, 10.0], [NAN, 20.0], [3.0, 30.0], [5.0, 40.0]])
    p = np.array([[2.0, 10.0], [9.0, 25.0], [3.0, 20.0], [1.0, 40.0]])
    # column 0 (valid rows 0, 2, 3): errors 1, 0, 4 -> MAE 5/3, median 1; mean|y| = 3 -> NMAE 5/9
    # column 1: errors 0, 5, 10, 0 -> MAE 15/4, median 2.5; mean|y| = 25 -> NMAE 0.15
    np.testing.assert_allclose(m.mae(y, p), [5 / 3, 15 / 4])
    np.testing.assert_allclose(m.median_ae(y, p), [1.0, 2.5])
    np.testing.assert_allclose(m.nmae(y, p), [5 / 9, 0.15])
    np.testing.assert_array_equal(m.count_valid(y), [3, 4])
    for j in range(2):
        assert m.nmae(y[:, j], p[:, j]) == pytest.approx(m.nmae(y, p)[j])


def test_torch_and_numpy_agree():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(50, 3))
    y[3, 1] = NAN
    p = y + rng.normal(scale=0.1, size=y.shape)
    for f in (m.mae, m.nmae, m.nmae_paper, m.median_ae):
        np.testing.assert_array_equal(f(torch.from_numpy(y), torch.from_numpy(p)), f(y, p))
    # float32 tensors (the network's dtype) agree to float32 precision
    np.testing.assert_allclose(m.nmae(torch.tensor(y, dtype=torch.float32), torch.tensor(p)), m.nmae(y, p), rtol=1e-5)
    fx = torch.tensor([1000.0, 1100.0], requires_grad=True)
    assert m.hfov_error_deg(fx, fx.detach() * 1.1, 2000).shape == (2,)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        m.mae([1.0, 2.0], [1.0])


# --- HFoV ----------------------------------------------------------------------------------------------------
def test_hfov_hand_values():
    # fx = W / 2 -> H = 2 atan(1) = 90 deg; fx = W / (2 tan 30 deg) -> H = 60 deg
    assert m.hfov_deg(1000.0, 2000) == pytest.approx(90.0)
    fx60 = 2000 / (2 * math.tan(math.radians(30)))
    np.testing.assert_allclose(m.hfov_error_deg([1000.0, 1000.0], [fx60, 1000.0], 2000), [30.0, 0.0], atol=1e-12)


def test_hfov_error_per_sample_width_and_missing_values():
    err = m.hfov_error_deg([1000.0, NAN, 500.0], [1000.0, 900.0, NAN], np.array([2000.0, 2000.0, 1000.0]))
    assert err[0] == 0.0
    assert math.isnan(err[1])  # unknown truth: skipped downstream
    assert err[2] == math.inf  # missing prediction: a miss


def test_hfov_accuracy_uses_less_or_equal():
    err = [0.0, 0.5, 1.0, 2.5, NAN, math.inf]
    # 5 counted (NaN skipped, inf is a miss): <=0: 1 (the exact 0), <=1: 3, <=2: 3, <=3: 4, <=4: 4, <=5: 4
    acc = m.hfov_accuracy(err)
    assert acc == {"0": 0.2, "1": 0.6, "2": 0.6, "3": 0.8, "4": 0.8, "5": 0.8}
    assert m.hfov_accuracy([0.3], thresholds=(0.5,)) == {"0.5": 1.0}


def test_auc_hand_examples():
    # one error 0.5, max 1: curve (0,0) -> (0.5,1) -> (1,1): area 0.25 + 0.5 = 0.75
    assert m.auc([0.5], 1.0) == pytest.approx(0.75)
    # errors 0.2, 0.6, 3.0 at max 1: (0,0) (0.2,1/3) (0.6,2/3) (1,2/3):
    #   0.2 * (1/3)/2 + 0.4 * (1/3 + 2/3)/2 + 0.4 * 2/3 = 1/30 + 0.2 + 4/15 = 0.5
    assert m.auc([0.6, 3.0, 0.2], 1.0) == pytest.approx(0.5)
    # same at max 5: + (3.0 - 0.6) * (2/3 + 1)/2 + (5 - 3) * 1 = 1/30 + 0.2 + 2 + 2 = 4.2333.. -> / 5
    assert m.auc([0.6, 3.0, 0.2], 5.0) == pytest.approx((1 / 30 + 0.2 + 2.0 + 2.0) / 5)
    assert m.auc([math.inf, 0.5, NAN], 1.0) == pytest.approx(0.375)  # half the samples miss: (0.5*0.5/2 + 0.5*0.5)
    assert math.isnan(m.auc([NAN], 1.0))


def test_auc_tends_to_the_integral_of_the_recall_curve():
    # errors uniform on [0, 2]: recall(t) = t / 2, so AUC@1 = integral_0^1 (t/2) dt / 1 = 0.25
    err = np.linspace(0, 2, 20001)[1:]
    assert m.auc(err, 1.0) == pytest.approx(0.25, abs=1e-4)


# --- metrics.json ------------------------------------------------------------------------------------------
def _example():
    y = {"fx": [1000.0, 1000.0, 1000.0], "baseline": [0.5, NAN, 0.3], "pitch": [0.01, 0.02, 0.03]}
    p = {"fx": [1000.0, 1100.0, 900.0], "baseline": [0.4, 0.5, 0.3], "pitch": [0.02, 0.02, 0.03]}
    return y, p


def test_evaluate_predictions_structure_and_units():
    y, p = _example()
    out = m.evaluate_predictions(y, p, width=2000)
    assert set(out) == {"n", "n_valid", "nmae", "nmae_paper", "mae", "median_ae", "hfov_acc", "auc"}
    assert out["n"] == 3
    assert out["n_valid"] == {"fx": 3, "baseline": 2, "pitch": 3}
    assert list(out["nmae"]) == ["fx", "baseline", "pitch"]  # OUTPUTS order
    # fx: errors 0, 100, 100 -> MAE 200/3 px, mean|y| 1000 -> NMAE 0.0666..; nmae_paper truncated 0.066
    assert out["mae"]["fx"] == pytest.approx(200 / 3)
    assert out["nmae"]["fx"] == pytest.approx(200 / 3000)
    assert out["nmae_paper"]["fx"] == 0.066
    # baseline (valid 0, 2): errors 0.1, 0 -> MAE 0.05 m, mean|y| = 0.4 -> NMAE 0.125
    assert out["mae"]["baseline"] == pytest.approx(0.05)
    assert out["nmae"]["baseline"] == pytest.approx(0.125)
    # pitch: errors 0.01, 0, 0 rad -> MAE in degrees = degrees(0.01) / 3, median 0
    assert out["mae"]["pitch"] == pytest.approx(math.degrees(0.01) / 3)
    assert out["median_ae"]["pitch"] == 0.0
    assert list(out["hfov_acc"]) == ["0", "1", "2", "3", "4", "5"]
    assert list(out["auc"]) == ["1", "5", "10"]
    # HFoV errors: 0; |2 atan(1/1.1) - 90| = 5.4390 deg; |2 atan(1/0.9) - 90| = 6.0089 deg
    assert out["hfov_acc"]["0"] == pytest.approx(1 / 3)
    assert out["hfov_acc"]["5"] == pytest.approx(1 / 3)
    json.dumps(out, allow_nan=False)


def test_evaluate_predictions_json_safe_and_array_input():
    y, p = _example()
    y["roll"], p["roll"] = [0.0, 0.0, 0.0], [0.0, 0.01, 0.0]  # NMAE undefined -> None
    out = m.evaluate_predictions(y, p, width=2000)
    assert out["nmae"]["roll"] is None and out["mae"]["roll"] == pytest.approx(math.degrees(0.01) / 3)
    json.dumps(out, allow_nan=False)

    names = list(y)
    arr_true = np.array([y[k] for k in names]).T
    arr_pred = torch.tensor([p[k] for k in names], dtype=torch.float64).T
    assert m.evaluate_predictions(arr_true, arr_pred, 2000, names=names) == out
    with pytest.raises(ValueError, match="names"):
        m.evaluate_predictions(arr_true, arr_pred, 2000)


def test_evaluate_predictions_without_fx():
    out = m.evaluate_predictions({"tz": [1.0, 2.0]}, {"tz": [1.5, 2.0]}, width=640)
    assert out["hfov_acc"] == {str(t): None for t in range(6)}
    assert out["nmae"] == {"tz": pytest.approx(0.25 / 1.5)}


def test_metrics_table_markdown():
    a = {"nmae": {"fx": 0.1, "baseline": None}, "hfov_acc": {"0": 0.0, "1": 0.9}}
    b = {"nmae": {"fx": 0.2, "baseline": 0.3}, "hfov_acc": {"0": 0.0, "1": 0.5}}
    table = m.metrics_table_markdown({"average": a, "mn-cpl-a": b}, params=["fx", "baseline"])
    assert table.splitlines() == [
        "| Method | fx | baseline |",
        "|---|---|---|",
        "| average | **0.100** | - |",
        "| mn-cpl-a | 0.200 | **0.300** |",
    ]
    acc = m.metrics_table_markdown({"average": a, "mn-cpl-a": b}, metric="hfov_acc", digits=2)
    assert acc.splitlines()[0] == "| Method | 0 deg | 1 deg |"
    assert acc.splitlines()[2] == "| average | **0.00** | **0.90** |"
    mae = m.metrics_table_markdown({"x": {"mae": {"pitch": 1.0, "fx": 2.0}}}, metric="mae")
    assert mae.splitlines()[0] == "| Method | pitch [deg] | fx [px] |"
