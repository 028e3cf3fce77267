"""FinitePOMDP: validation messages, the belief filter (cross-checked with filterpy), sampling, senses."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.discrete_bayes import update as fp_update
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.finite.model import FinitePOMDP


def tiger(values: str = "reward") -> FinitePOMDP:
    T = np.array([np.eye(2), np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    Z = np.array([[[0.85, 0.15], [0.15, 0.85]], np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return FinitePOMDP(T, Z, R if values == "reward" else -R, 0.95, [0.5, 0.5],
                       states=("tiger-left", "tiger-right"), actions=("listen", "open-left", "open-right"),
                       observations=("hear-left", "hear-right"), values=values)


def random_model(seed: int, S: int = 4, A: int = 3, O: int = 3) -> FinitePOMDP:
    rng = np.random.default_rng(seed)
    return FinitePOMDP(rng.dirichlet(np.ones(S), (A, S)), rng.dirichlet(np.ones(O), (A, S)),
                       rng.normal(size=(A, S)), 0.9, rng.dirichlet(np.ones(S)))


def test_arrays_frozen_and_names():
    m = tiger()
    assert (m.n_states, m.n_actions, m.n_obs) == (2, 3, 2)
    with pytest.raises(ValueError):
        m.T[0, 0, 0] = 0.3
    assert random_model(0).states == ("0", "1", "2", "3")


def test_row_error_names_the_row():
    m = tiger()
    T = np.array(m.T)
    T[0, 0] = [0.9, 0.0]
    with pytest.raises(InputError, match=r"T\[a=listen\]\[s=tiger-left\]: row sums to 0\.9"):
        FinitePOMDP(T, m.Z, m.R, 0.95, states=m.states, actions=m.actions)
    Z = np.array(m.Z)
    Z[2, 1] = [0.5, 0.6]
    with pytest.raises(InputError, match=r"Z\[a=open-right\]\[s'=tiger-right\]: row sums to 1\.1"):
        FinitePOMDP(m.T, Z, m.R, 0.95, states=m.states, actions=m.actions)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"T": np.ones((3, 2, 3)) / 3}, "T: must have shape"),
        ({"Z": np.ones((2, 2, 2)) / 2}, "Z: must have shape"),
        ({"R": np.zeros((3, 3))}, "R: must have shape"),
        ({"discount": 1.5}, "discount: must lie in"),
        ({"start": [0.7, 0.7]}, "start: must be a probability"),
        ({"values": "utility"}, "values: must be"),
        ({"states": ("a",)}, "states: needs 2 names"),
        ({"actions": ("x", "x", "y")}, "actions: names must be unique"),
    ],
)
def test_validation(change, match):
    m = tiger()
    kw = dict(T=m.T, Z=m.Z, R=m.R, discount=0.95, start=m.start)
    kw.update(change)
    with pytest.raises(InputError, match=match):
        FinitePOMDP(**kw)


def test_belief_update_matches_filterpy():
    """b'(s') = Z[a,s',o] (b T[a])(s') / P(o): filterpy's Bayes update on the predicted prior."""
    m = random_model(3, S=5, A=2, O=4)
    rng = np.random.default_rng(1)
    B = rng.dirichlet(np.ones(5), size=30)
    for a in range(2):
        for o in range(4):
            got = m.belief_update(B, a, o)
            for b, g in zip(B, got, strict=True):
                prior = b @ m.T[a]
                np.testing.assert_allclose(g, fp_update(m.Z[a, :, o].copy(), prior.copy()), rtol=1e-12)
        # one observation per belief (vectorised form) equals the row-by-row form
        os_ = rng.integers(0, 4, size=30)
        np.testing.assert_allclose(m.belief_update(B, a, os_),
                                   np.array([m.belief_update(b, a, o) for b, o in zip(B, os_, strict=True)]))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), a=st.integers(0, 2))
def test_filter_is_bayes_consistent(seed, a):
    """Averaging the posterior over P(o|b,a) gives back the prediction b T[a] (law of total probability)."""
    m = random_model(seed)
    b = np.random.default_rng(seed + 1).dirichlet(np.ones(4))
    p = m.obs_probs(b, a)
    assert p.sum() == pytest.approx(1.0)
    post = np.array([m.belief_update(b, a, o) for o in range(m.n_obs)])
    np.testing.assert_allclose(p @ post, m.predict(b, a), atol=1e-12)


def test_zero_probability_observation_is_an_error():
    T = np.array([np.eye(2)])
    Z = np.array([[[1.0, 0.0], [1.0, 0.0]]])
    m = FinitePOMDP(T, Z, np.zeros((1, 2)), 0.9)
    with pytest.raises(InputError, match="probability 0"):
        m.belief_update(m.start, 0, 1)


def test_sample_step_frequencies():
    m = random_model(5, S=3, A=2, O=2)
    rng = np.random.default_rng(0)
    n = 4000
    draws = np.array([m.sample_step(rng, 1, 0)[:2] for _ in range(n)])
    freq_s = np.bincount(draws[:, 0], minlength=3) / n
    joint = m.T[0, 1][:, None] * m.Z[0]
    freq_o = np.bincount(draws[:, 1], minlength=2) / n
    assert np.abs(freq_s - m.T[0, 1]).max() < 4 * np.sqrt(0.25 / n)
    assert np.abs(freq_o - joint.sum(0)).max() < 4 * np.sqrt(0.25 / n)
    assert m.sample_step(rng, 1, 0)[2] == m.R[0, 1]


def test_senses_and_mdp_view():
    r, c = tiger("reward"), tiger("cost")
    np.testing.assert_array_equal(r.rewards(), c.rewards())
    assert (r.sign, c.sign) == (1.0, -1.0)
    assert c.to_file_sense(19.37) == -19.37
    assert c.bounds_to_file_sense(1.0, 2.0) == (-2.0, -1.0)
    assert r.bounds_to_file_sense(1.0, 2.0) == (1.0, 2.0)
    T, R, g, values = c.mdp()
    assert T is c.T and R is c.R and g == 0.95 and values == "cost"
    assert r.allclose(tiger()) and not r.allclose(c)
