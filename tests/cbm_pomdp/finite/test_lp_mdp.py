"""The MDP LPs against naive value iteration, policy iteration and brute-force policy enumeration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.finite.lp_mdp import (
    SparseMDP,
    _dense_mdp_lp,
    average_cost_lp,
    check_renewal,
    discounted_lp,
    evaluate_average,
)
from cbm_pomdp.results import Status

# ---------------------------------------------------------------------- naive references


def value_iteration(P, c, d, tol=1e-13):
    v = np.zeros(P.shape[1])
    while True:
        q = c + d * P @ v  # (A, S)
        v2 = q.min(axis=0)
        if np.max(np.abs(v2 - v)) < tol:
            return v2
        v = v2


def policy_iteration(P, c, d):
    S = P.shape[1]
    pol = np.zeros(S, dtype=int)
    while True:
        Pp, cp = P[pol, np.arange(S)], c[pol, np.arange(S)]
        v = np.linalg.solve(np.eye(S) - d * Pp, cp)
        q = c + d * P @ v
        new = np.where(q[pol, np.arange(S)] <= q.min(axis=0) + 1e-12, pol, q.argmin(axis=0))
        if np.array_equal(new, pol):
            return v, pol
        pol = new


def relative_value_iteration(P, c, tol=1e-12):
    """Average cost by RVI on the aperiodic transform 0.5 (I + P) (same gain, half the bias)."""
    S = P.shape[1]
    Pa = 0.5 * (np.eye(S)[None] + P)
    h = np.zeros(S)
    for _ in range(200000):
        th = (c + Pa @ h).min(axis=0)
        g, h2 = th[0], th - th[0]
        if np.max(np.abs(h2 - h)) < tol:
            return g
        h = h2
    raise AssertionError("RVI did not converge")


def unichain_policy_iteration(P, c):
    S = P.shape[1]
    pol = np.zeros(S, dtype=int)
    while True:
        Pp, cp = P[pol, np.arange(S)], c[pol, np.arange(S)]
        M = np.eye(S) - Pp
        M[:, 0] = 1.0  # unknowns: g in place of h[0] = 0
        z = np.linalg.solve(M, cp)
        g, h = z[0], z.copy()
        h[0] = 0.0
        q = c + P @ h
        new = np.where(q[pol, np.arange(S)] <= q.min(axis=0) + 1e-12, pol, q.argmin(axis=0))
        if np.array_equal(new, pol):
            return g, pol
        pol = new


def cesaro_gain(Pp, cp):
    """Gain vector P* c of one policy: P* = lim (0.5 (I + P))^n by repeated squaring."""
    M = 0.5 * (np.eye(len(cp)) + Pp)
    for _ in range(80):
        M = M @ M
        M /= M.sum(axis=1, keepdims=True)  # keep rounding from compounding
    return M @ cp


def brute_force_gain(P, c):
    """Optimal gain vector min over all deterministic policies (one policy is optimal in every state)."""
    A, S = c.shape
    best = np.full(S, np.inf)
    for pol in itertools.product(range(A), repeat=S):
        pol = np.array(pol)
        best = np.minimum(best, cesaro_gain(P[pol, np.arange(S)], c[pol, np.arange(S)]))
    return best


def random_mdp(rng, S, A, sparse=False, renewal=False):
    P = rng.dirichlet(np.ones(S), size=(A, S))
    if sparse:
        mask = rng.random((A, S, S)) < 0.4
        mask[..., 0] |= ~mask.any(axis=2)
        P = np.where(mask, P, 0.0)
    if renewal:  # every row reaches state 0 with probability >= 0.05
        P[..., 0] += 0.05
    P /= P.sum(axis=2, keepdims=True)
    c = rng.uniform(-1.0, 5.0, size=(A, S))
    return P, c


sizes = st.tuples(st.integers(1, 7), st.integers(1, 4), st.integers(0, 2**31 - 1))

# ---------------------------------------------------------------------- discounted


@settings(max_examples=25, deadline=None)
@given(sizes, st.sampled_from([0.0, 0.5, 0.9, 0.99]))
def test_discounted_lp_matches_value_and_policy_iteration(size, d):
    S, A, seed = size
    P, c = random_mdp(np.random.default_rng(seed), S, A, sparse=seed % 2 == 0)
    v_vi = value_iteration(P, c, d)
    v_pi, _ = policy_iteration(P, c, d)
    np.testing.assert_allclose(v_vi, v_pi, atol=1e-9)
    res = discounted_lp(SparseMDP.from_arrays(P, c), d)
    assert res.status == Status.OPTIMAL
    scale = 1 + np.abs(v_vi).max()
    np.testing.assert_allclose(res.extra["values"], v_vi, atol=1e-6 * scale)
    # the extracted deterministic policy is optimal in every state (exact evaluation)
    np.testing.assert_allclose(res.extra["policy_values"], v_vi, atol=1e-9 * scale)
    assert res.lower <= v_vi.mean() + 1e-9 * scale <= res.upper + 2e-9 * scale
    assert res.upper - res.lower < 1e-5 * scale


def test_reward_sense_flips_bounds():
    rng = np.random.default_rng(3)
    P, r = random_mdp(rng, 4, 3)
    start = np.array([0.7, 0.1, 0.1, 0.1])
    cost = _dense_mdp_lp(P, -r, discount=0.95, start=start)
    rew = _dense_mdp_lp(P, r, discount=0.95, sense="reward", start=start)
    v = -value_iteration(P, -r, 0.95)  # optimal reward
    assert rew.value == pytest.approx(start @ v, abs=1e-6)
    assert rew.lower == pytest.approx(-cost.upper) and rew.upper == pytest.approx(-cost.lower)
    assert rew.lower <= start @ v + 1e-9 <= rew.upper + 1e-9


# ---------------------------------------------------------------------- average cost


@settings(max_examples=25, deadline=None)
@given(sizes)
def test_unichain_average_lp_matches_rvi_and_policy_iteration(size):
    S, A, seed = size
    P, c = random_mdp(np.random.default_rng(seed), S, A, sparse=True, renewal=True)
    mdp = SparseMDP.from_arrays(P, c)
    assert check_renewal(mdp, 0)
    g_rvi = relative_value_iteration(P, c)
    g_pi, _ = unichain_policy_iteration(P, c)
    assert g_rvi == pytest.approx(g_pi, abs=1e-9)
    res = average_cost_lp(mdp, renewal=0)
    assert res.status == Status.OPTIMAL and res.extra["unichain"]
    assert res.value == pytest.approx(g_pi, abs=1e-7)
    # certified bracket, and the read-off policy is optimal
    assert res.lower <= g_pi + 1e-9 <= res.upper + 2e-9
    assert res.upper == pytest.approx(g_pi, abs=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.tuples(st.integers(1, 4), st.integers(1, 3), st.integers(0, 2**31 - 1)))
def test_multichain_average_lp_matches_brute_force(size):
    S, A, seed = size
    rng = np.random.default_rng(seed)
    P, c = random_mdp(rng, S, A, sparse=True)
    g_star = brute_force_gain(P, c)
    res = average_cost_lp(SparseMDP.from_arrays(P, c))
    assert res.status == Status.OPTIMAL
    assert res.value == pytest.approx(g_star.mean(), abs=1e-6)  # the LP optimum: alpha . g* (alpha uniform)
    np.testing.assert_allclose(res.extra["gain_lp"], g_star, atol=1e-3)  # its duals (interior-point accuracy)
    np.testing.assert_allclose(res.extra["gain"], g_star, atol=1e-9)  # after the exact read-off repair
    # the read-off policy attains the optimal gain in every state
    rows = res.policy.rows
    mdp = SparseMDP.from_arrays(P, c)
    g_pol = cesaro_gain(mdp.P[rows].toarray(), mdp.cost[rows])
    np.testing.assert_allclose(g_pol, g_star, atol=1e-6)
    w = rng.dirichlet(np.ones(S))
    res_w = _dense_mdp_lp(P, c, start=w)
    assert res_w.value == pytest.approx(w @ g_star, abs=1e-6)


def test_multichain_example_two_absorbing_states():
    """Two absorbing states with costs 1 and 3; from state 2 one may choose either: g = (1, 3, 1)."""
    P = np.zeros((2, 3, 3))
    P[:, 0, 0] = P[:, 1, 1] = 1.0
    P[0, 2, 0] = 1.0
    P[1, 2, 1] = 1.0
    c = np.array([[1.0, 3.0, 10.0], [1.0, 3.0, 0.0]])
    res = average_cost_lp(SparseMDP.from_arrays(P, c))
    np.testing.assert_allclose(res.extra["gain"], [1.0, 3.0, 1.0], atol=1e-7)
    assert res.policy.actions[2] == 0
    mdp = SparseMDP.from_arrays(P, c)
    assert not check_renewal(mdp, 0)


def test_semi_markov_instantaneous_rows():
    """A two-state renewal process with an instantaneous 'repair' row: g = cost / expected time."""
    # state 0: work (tau 1), fails w.p. 0.25 -> state 1; state 1: repair, cost 8, tau 0, back to 0
    P = sp.csr_matrix(np.array([[0.75, 0.25], [1.0, 0.0]]))
    mdp = SparseMDP(2, [0, 1], [0, 1], P, [0.0, 8.0], [1.0, 0.0])
    res = average_cost_lp(mdp, renewal=0)
    assert res.value == pytest.approx(8.0 / 4.0, abs=1e-8)
    assert res.lower <= 2.0 + 1e-12 and res.upper == pytest.approx(2.0, abs=1e-12)
    g, h = evaluate_average(mdp, res.policy.rows, 0)
    assert g == pytest.approx(2.0)


def test_instantaneous_cycle_refused():
    P = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    mdp = SparseMDP(2, [0, 1], [0, 0], P, [1.0, 1.0], [0.0, 0.0])
    with pytest.raises(InputError, match="cycle"):
        average_cost_lp(mdp, renewal=0)


def test_non_optimal_status_is_not_read_as_a_result():
    rng = np.random.default_rng(1)
    P, c = random_mdp(rng, 5, 3)
    res = discounted_lp(SparseMDP.from_arrays(P, c), 0.99, solver_opts={"max_iter": 1})
    assert res.status != Status.OPTIMAL and not res.success
    assert res.policy is None and np.isnan(res.value)


def test_bad_input():
    with pytest.raises(InputError, match="sum to 1"):
        SparseMDP(2, [0, 1], [0, 0], sp.csr_matrix(np.array([[0.5, 0.4], [0.0, 1.0]])), [0, 0])
    with pytest.raises(InputError, match="every state"):
        SparseMDP(2, [0, 0], [0, 1], sp.csr_matrix(np.array([[1.0, 0.0], [1.0, 0.0]])), [0, 0])
    P, c = random_mdp(np.random.default_rng(0), 3, 2)
    with pytest.raises(InputError, match="discount"):
        discounted_lp(SparseMDP.from_arrays(P, c), 1.0)
