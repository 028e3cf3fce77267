"""Calibration metrics on hand-computable cases; temperature scaling on an overconfident toy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import softmax

from diagnostics.calibration import (
    accuracy,
    brier,
    calibration_report,
    confusion_matrix,
    ece,
    fit_temperature,
    nll,
    recall,
    reliability,
)

P = np.array([[0.7, 0.1, 0.1, 0.1], [0.4, 0.6, 0.0, 0.0], [0.25, 0.25, 0.5, 0.0], [0.0, 0.0, 0.1, 0.9]])
Y = np.array([0, 0, 2, 3])


def test_accuracy_confusion_recall():
    assert accuracy(P, Y) == 0.75
    m = confusion_matrix(Y, P.argmax(1))
    assert m[0, 0] == 1 and m[0, 1] == 1 and m[2, 2] == 1 and m[3, 3] == 1 and m.sum() == 4
    r = recall(P, Y)
    assert r[0] == 0.5 and np.isnan(r[1]) and r[2] == 1.0 and r[3] == 1.0


def test_nll_and_brier_by_hand():
    assert nll(P, Y) == pytest.approx(-(np.log(0.7) + np.log(0.4) + np.log(0.5) + np.log(0.9)) / 4)
    b = [0.09 + 0.03, 0.36 + 0.36, 0.0625 * 2 + 0.25, 0.01 + 0.01]
    assert brier(P, Y) == pytest.approx(np.mean(b))
    assert brier(np.eye(4), np.arange(4)) == 0.0 and nll(np.eye(4), np.arange(4)) == 0.0


def test_ece_by_hand():
    # confidences 0.7, 0.6, 0.5, 0.9 fall in distinct 15-bins; correct = 1, 0, 1, 1
    expected = (abs(1 - 0.7) + abs(0 - 0.6) + abs(1 - 0.5) + abs(1 - 0.9)) / 4
    assert ece(P, Y, 15) == pytest.approx(expected)
    # one bin: |mean accuracy - mean confidence|
    assert ece(P, Y, 1) == pytest.approx(abs(0.75 - np.mean([0.7, 0.6, 0.5, 0.9])))
    t = reliability(P, Y, 15)
    assert len(t) == 15 and t["count"].sum() == 4


def test_ece_zero_for_a_calibrated_forecaster():
    rng = np.random.default_rng(0)
    n = 200_000
    conf = rng.choice([0.4, 0.7, 0.95], size=n)
    correct = rng.random(n) < conf
    probs = np.zeros((n, 4))
    probs[:, 0] = conf
    probs[:, 1:] = ((1 - conf) / 3)[:, None]
    y = np.where(correct, 0, rng.integers(1, 4, size=n))
    assert ece(probs, y) < 0.005


def test_temperature_scaling_recovers_t_and_lowers_nll():
    rng = np.random.default_rng(1)
    n, t_true = 4000, 4.0
    z = rng.normal(scale=2.0, size=(n, 4))
    y = np.array([rng.choice(4, p=p) for p in softmax(z, axis=1)])  # calibrated at T = 1
    over = z * t_true  # overconfident logits
    t = fit_temperature(over, y)
    assert t == pytest.approx(t_true, rel=0.1)
    assert nll(softmax(over / t, axis=1), y) < nll(softmax(over, axis=1), y) - 0.1
    assert ece(softmax(over / t, axis=1), y) < ece(softmax(over, axis=1), y)


def test_report_is_json_ready():
    import json

    r = calibration_report(P, Y)
    json.dumps(r)
    assert r["n"] == 4 and r["accuracy"] == 0.75 and r["recall"]["O"] is None
