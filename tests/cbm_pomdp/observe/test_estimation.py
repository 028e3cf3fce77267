"""EM for the transition matrix: exact on fully observed logs, monotone, consistent within sampling error."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.estimation import Histories, estimate_transition, log_likelihood, simulate_histories

PAPER = CBMProblem.paper()
#: argmax-style symbols: H read right, O often read as H, I/B confused (like the paper's Fig. 6)
Z = np.array([
    [0.90, 0.06, 0.02, 0.02],
    [0.45, 0.51, 0.02, 0.02],
    [0.02, 0.02, 0.86, 0.10],
    [0.02, 0.02, 0.12, 0.84],
])


def _theta(P):
    return np.array([P[0, 1], P[0, 2], P[0, 3], P[1, 4], P[2, 4], P[3, 4]])


def _matrix(theta):
    ho, hi, hb, of, if_, bf = theta
    return np.array([[1 - ho - hi - hb, ho, hi, hb, 0], [0, 1 - of, 0, 0, of], [0, 0, 1 - if_, 0, if_],
                     [0, 0, 0, 1 - bf, bf], [0, 0, 0, 0, 1]])


def test_fully_observed_logs_give_the_counting_mle():
    hist = simulate_histories(PAPER, Z, 400, inspect_every=1, seed=3)
    # inspected every step: states are known, so the MLE is the transition counts (an independent formula)
    counts = np.zeros((5, 5))
    for i in range(hist.n_cycles):
        prev = 0
        for k in range(hist.length[i]):
            s = hist.revealed[i, k]
            counts[prev, s] += 1
            prev = s
    expected = counts[0] / counts[0].sum()
    start = _matrix([0.1, 0.1, 0.1, 0.5, 0.5, 0.5])
    res = estimate_transition(hist, Z, start=start, max_iter=50)
    np.testing.assert_allclose(res.transition[0], expected, atol=1e-10)
    # a defect found is replaced at once, so these logs say nothing about the fault rows: EM leaves them
    assert counts[1:4].sum() == 0
    np.testing.assert_array_equal(res.transition[1:], start[1:])
    assert res.converged


@pytest.mark.slow
def test_likelihood_increases_monotonically_and_structure_is_kept():
    hist = simulate_histories(PAPER, Z, 500, inspect_every=4, replace_age=9, seed=1)
    res = estimate_transition(hist, Z, max_iter=200, tol=0.0)
    ll = res.log_likelihood
    assert len(ll) > 10
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:])), np.diff(ll).min()
    assert ll[-1] > ll[0] + 10  # it moved far from the start
    assert np.array_equal(res.transition > 0, PAPER.transition > 0)
    np.testing.assert_allclose(res.transition.sum(axis=1), 1.0)
    assert log_likelihood(res.transition, hist, Z) == pytest.approx(ll[-1], rel=1e-12)


def test_recovers_p_within_sampling_error():
    hist = simulate_histories(PAPER, Z, 4000, inspect_every=3, replace_age=12, seed=7)
    res = estimate_transition(hist, Z)
    assert res.converged
    theta = _theta(res.transition)
    # standard errors from the observed information (numerical Hessian of the log-likelihood)
    h = 1e-4
    k = len(theta)
    hess = np.zeros((k, k))
    f = lambda t: log_likelihood(_matrix(t), hist, Z)  # noqa: E731
    for i in range(k):
        for j in range(i, k):
            ei, ej = np.eye(k)[i] * h, np.eye(k)[j] * h
            hess[i, j] = hess[j, i] = (f(theta + ei + ej) - f(theta + ei - ej) - f(theta - ei + ej)
                                       + f(theta - ei - ej)) / (4 * h * h)
    se = np.sqrt(np.diag(np.linalg.inv(-hess)))
    z = (theta - _theta(PAPER.transition)) / se
    assert np.all(se < 0.05)  # enough data to say something
    assert np.all(np.abs(z) < 4.0), (theta, se, z)
    # and the gradient vanishes at the EM fixed point (it is a stationary point of the likelihood)
    grad = np.array([(f(theta + np.eye(k)[i] * h) - f(theta - np.eye(k)[i] * h)) / (2 * h) for i in range(k)])
    assert np.all(np.abs(grad * se) < 1e-2)


def test_bad_histories_are_refused():
    with pytest.raises(InputError, match="histories.length"):
        Histories(np.zeros((2, 3)), np.full((2, 3), -1), np.array([0, 2]))
    hist = simulate_histories(PAPER, Z, 5, seed=0)
    with pytest.raises(InputError, match="emission"):
        estimate_transition(hist, Z[:, :3])
    with pytest.raises(InputError, match="n_cycles"):
        simulate_histories(PAPER, Z, 0)


def test_a_general_chain_with_sequential_wear_is_estimated_from_run_to_failure_logs():
    """The pump's chain (new -> worn -> severe -> failed, no failure from new), logged under run to
    failure with the vendor's labels only: EM keeps the start's zeros, estimates the transition between
    degraded states (which eq. 14 forbade) like any other, climbs monotonically and ends at least as
    likely as the true matrix (it is a local maximum of the likelihood, the truth is one point)."""
    from cbm_pomdp.case import example

    pump = example("pump").problem
    Zp = np.array([[0.9, 0.08, 0.02], [0.25, 0.6, 0.15], [0.05, 0.25, 0.7]])
    hist = simulate_histories(pump, Zp, 3000, seed=5)
    start = pump.replace(transition=[[0.5, 0.5, 0, 0], [0, 0.4, 0.3, 0.3], [0, 0, 0.5, 0.5], [0, 0, 0, 1]])
    res = estimate_transition(hist, Zp, start=start)
    assert res.transition[0, 2] == 0.0 and res.transition[0, 3] == 0.0 and res.transition[1, 0] == 0.0
    assert np.all(np.diff(res.log_likelihood) >= -1e-9 * abs(res.log_likelihood[-1]))
    assert res.log_likelihood[-1] >= log_likelihood(pump.transition, hist, Zp) - 1e-6
    np.testing.assert_allclose(res.transition, pump.transition, atol=0.05)
