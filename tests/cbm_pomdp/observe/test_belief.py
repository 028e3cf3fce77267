"""Belief dynamics: the Bayes step cross-checked with filterpy, probabilities and successors."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.discrete_bayes import update as fp_update

from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.observe.belief import E_H, MaintenancePOMDP, bayes_update
from cbm_pomdp.observe.observation import ObservationModel


@pytest.fixture(scope="module")
def dyn() -> MaintenancePOMDP:
    return MaintenancePOMDP(CBMProblem.paper(), ObservationModel.from_bank(synthetic_bank(seed=1)))


def _random_beliefs(n, seed=0):
    return np.random.default_rng(seed).dirichlet(np.ones(4), size=n)


def test_bayes_step_matches_filterpy(dyn):
    """filterpy's discrete_bayes.update (likelihood * prior, normalised) on the predicted prior."""
    for b in _random_beliefs(20):
        q = b @ dyn.P4
        prior = q[:4] / q[:4].sum()
        for o in range(0, dyn.n_obs, 7):
            expected = fp_update(dyn.Z[:, o].copy(), prior.copy())
            np.testing.assert_allclose(dyn.update(b, o), expected, atol=1e-12)


def test_successors_are_consistent(dyn):
    B = _random_beliefs(50, seed=2)
    p_fail, joint, succ = dyn.successors(B)
    np.testing.assert_allclose(p_fail, B[:, 1:] @ CBMProblem.paper().fail_prob)
    np.testing.assert_allclose(joint.sum(1), 1 - p_fail, atol=1e-12)
    np.testing.assert_allclose(succ.sum(2), 1.0, atol=1e-12)
    # law of total probability: the predicted non-failed distribution is the mixture of successors
    np.testing.assert_allclose(np.einsum("no,nos->ns", joint, succ), (B @ dyn.P4)[:, :4], atol=1e-12)
    # the M matrices give the same unnormalised successors
    for o in (0, 5, dyn.n_obs - 1):
        np.testing.assert_allclose(B @ dyn.M[o], joint[:, o, None] * succ[:, o], atol=1e-12)
    for i in range(0, 50, 9):
        for o in (1, 20):
            nxt, pf, pj = bayes_update(B[i], o, dyn.P4, dyn.Z)
            np.testing.assert_allclose(nxt, succ[i, o], atol=1e-12)
            assert pf == pytest.approx(p_fail[i]) and pj == pytest.approx(joint[i, o])


def test_uninformative_belief_is_the_age_distribution():
    prob = CBMProblem.paper()
    dyn = MaintenancePOMDP(prob, ObservationModel.uninformative())
    b = E_H.copy()
    P = prob.transition
    dist = np.array([1.0, 0, 0, 0, 0])
    for _ in range(6):
        b = dyn.update(b, 0)
        dist = dist @ P
        np.testing.assert_allclose(b, dist[:4] / dist[:4].sum(), atol=1e-12)


def test_perfect_observation_reveals_state():
    dyn = MaintenancePOMDP(CBMProblem.paper(), ObservationModel.perfect())
    _, joint, succ = dyn.successors(E_H)
    np.testing.assert_allclose(joint[0], CBMProblem.paper().transition[0, :4])
    np.testing.assert_allclose(succ[0], np.eye(4))
