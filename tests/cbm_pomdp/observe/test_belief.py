"""Belief dynamics: the Bayes step cross-checked with filterpy, probabilities and successors."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.discrete_bayes import update as fp_update

from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP, bayes_update
from cbm_pomdp.observe.observation import ObservationModel

#: The belief of a new component of the paper's case (all mass on H).
NEW = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def pomdp() -> MaintenancePOMDP:
    return MaintenancePOMDP(CBMProblem.paper(), ObservationModel.from_bank(synthetic_bank(seed=1)))


def _random_beliefs(n, seed=0):
    return np.random.default_rng(seed).dirichlet(np.ones(4), size=n)


def test_bayes_step_matches_filterpy(pomdp):
    """filterpy's discrete_bayes.update (likelihood * prior, normalised) on the predicted prior."""
    for b in _random_beliefs(20):
        q = b @ pomdp.Pa
        prior = q[:4] / q[:4].sum()
        for o in range(0, pomdp.n_obs, 7):
            expected = fp_update(pomdp.Z[:, o].copy(), prior.copy())
            np.testing.assert_allclose(pomdp.update(b, o), expected, atol=1e-12)


def test_successors_are_consistent(pomdp):
    B = _random_beliefs(50, seed=2)
    p_fail, joint, succ = pomdp.successors(B)
    np.testing.assert_allclose(p_fail, B[:, 1:] @ CBMProblem.paper().p_fail[1:])
    np.testing.assert_allclose(joint.sum(1), 1 - p_fail, atol=1e-12)
    np.testing.assert_allclose(succ.sum(2), 1.0, atol=1e-12)
    # law of total probability: the predicted non-failed distribution is the mixture of successors
    np.testing.assert_allclose(np.einsum("no,nos->ns", joint, succ), (B @ pomdp.Pa)[:, :4], atol=1e-12)
    # the M matrices give the same unnormalised successors
    for o in (0, 5, pomdp.n_obs - 1):
        np.testing.assert_allclose(B @ pomdp.M[o], joint[:, o, None] * succ[:, o], atol=1e-12)
    for i in range(0, 50, 9):
        for o in (1, 20):
            nxt, pf, pj = bayes_update(B[i], o, pomdp.Pa, pomdp.Z)
            np.testing.assert_allclose(nxt, succ[i, o], atol=1e-12)
            assert pf == pytest.approx(p_fail[i]) and pj == pytest.approx(joint[i, o])


def test_uninformative_belief_is_the_age_distribution():
    prob = CBMProblem.paper()
    pomdp = MaintenancePOMDP(prob, ObservationModel.uninformative())
    b = NEW.copy()
    P = prob.transition
    dist = np.array([1.0, 0, 0, 0, 0])
    for _ in range(6):
        b = pomdp.update(b, 0)
        dist = dist @ P
        np.testing.assert_allclose(b, dist[:4] / dist[:4].sum(), atol=1e-12)


def test_perfect_observation_reveals_state():
    pomdp = MaintenancePOMDP(CBMProblem.paper(), ObservationModel.perfect())
    _, joint, succ = pomdp.successors(NEW)
    np.testing.assert_allclose(joint[0], CBMProblem.paper().transition[0, :4])
    np.testing.assert_allclose(succ[0], np.eye(4))


def test_general_beliefs_range_over_the_alive_states_and_agree_with_bayes():
    """The pump (3 alive states, a 3-label confusion matrix): the batch successors equal Bayes' rule
    written out per symbol, and the joint probabilities add up to the survival probability."""
    from cbm_pomdp.case import example

    pomdp = example("pump").pomdp
    assert pomdp.m == 3 and pomdp.Pa.shape == (3, 4) and pomdp.M.shape == (3, 3, 3)
    rng = np.random.default_rng(4)
    B = rng.dirichlet(np.ones(3), size=6)
    p_fail, joint, succ = pomdp.successors(B)
    P, Z = pomdp.problem.transition, pomdp.obs.Z
    for i, b in enumerate(B):
        q = b @ P[:3, :]  # (4,) over new, worn, severe, failed
        assert p_fail[i] == pytest.approx(q[3])
        for o in range(3):
            un = q[:3] * Z[:, o]
            assert joint[i, o] == pytest.approx(un.sum())
            np.testing.assert_allclose(succ[i, o], un / un.sum())
        assert joint[i].sum() == pytest.approx(1 - q[3])


def test_an_imperfect_inspection_updates_the_belief_by_its_miss_probabilities():
    from cbm_pomdp.case import example

    pomdp = example("pump").pomdp  # false alarm 0.02, detection 0.8 (worn), 0.95 (severe)
    b = np.array([0.5, 0.3, 0.2])
    p_clean, after = pomdp.inspect(b)
    miss = np.array([0.98, 0.2, 0.05])
    assert p_clean[0] == pytest.approx(b @ miss)
    np.testing.assert_allclose(after[0], b * miss / (b @ miss))
    perfect = MaintenancePOMDP(pomdp.problem.replace(detection=None), pomdp.obs)
    p_clean, after = perfect.inspect(b)
    assert p_clean[0] == pytest.approx(0.5) and after[0].tolist() == [1.0, 0.0, 0.0]
