"""Point-based VI: kernels against naive versions, bounds, closed-form values, reference values, stopping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pbvi import (
    PBVI,
    backup,
    blind_lower_bound,
    fib,
    perseus_stage,
    prune,
    sawtooth,
    transition_ops,
    upper_backup,
)
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.results import Status


def random_model(seed: int, S: int = 4, A: int = 3, O: int = 3, discount: float = 0.9) -> FinitePOMDP:
    rng = np.random.default_rng(seed)
    return FinitePOMDP(rng.dirichlet(np.ones(S), (A, S)), rng.dirichlet(np.ones(O), (A, S)),
                       rng.normal(size=(A, S)), discount, rng.dirichlet(np.ones(S)))


def tiger(values: str = "reward") -> FinitePOMDP:
    T = np.array([np.eye(2), np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    Z = np.array([[[0.85, 0.15], [0.15, 0.85]], np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return FinitePOMDP(T, Z, R if values == "reward" else -R, 0.95, values=values)


def mdp_q(T, R, g, tol=1e-13):
    """Fully observed Q by policy iteration (independent of the point-based code)."""
    A, S, _ = T.shape
    pol = np.zeros(S, dtype=int)
    while True:
        P = T[pol, np.arange(S)]
        V = np.linalg.solve(np.eye(S) - g * P, R[pol, np.arange(S)])
        Q = R + g * T @ V
        new = Q.argmax(0)
        if np.all(Q[new, np.arange(S)] <= Q[pol, np.arange(S)] + tol):
            return Q
        pol = new


# ------------------------------------------------------------------------------------ kernels
def naive_backup(alphas, b, T, Z, R, g):
    best, vec, act = -np.inf, None, -1
    for a in range(T.shape[0]):
        v = R[a].copy()
        for o in range(Z.shape[2]):
            cands = [g * T[a] @ (Z[a, :, o] * al) for al in alphas]
            v += max(cands, key=lambda c: c @ b)
        if v @ b > best:
            best, vec, act = v @ b, v, a
    return vec, act


@pytest.mark.parametrize("seed", range(4))
def test_backup_matches_naive(seed):
    m = random_model(seed, S=5, A=3, O=4)
    rng = np.random.default_rng(seed)
    alphas = rng.normal(size=(6, 5))
    B = rng.dirichlet(np.ones(5), size=7)
    new, act, val = backup(alphas, B, m.T, m.Z, m.R, m.discount)
    for n, b in enumerate(B):
        vec, a = naive_backup(alphas, b, m.T, m.Z, m.R, m.discount)
        np.testing.assert_allclose(new[n], vec, rtol=1e-12, atol=1e-12)
        assert act[n] == a and val[n] == pytest.approx(vec @ b)
    sparse = backup(alphas, B, transition_ops(m.T, density=1.1), m.Z, m.R, m.discount)[0]
    np.testing.assert_allclose(sparse, new, atol=1e-12)


def naive_sawtooth(q, corners, pts, vals):
    out = q @ corners
    for p, v in zip(pts, vals, strict=True):
        nz = p > 0
        out = min(out, q @ corners + (v - p @ corners) * (q[nz] / p[nz]).min())
    return out


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(2, 5), P=st.integers(0, 6))
def test_sawtooth_matches_naive_and_bounds_convex_functions(seed, S, P):
    """Sawtooth of the values of a convex f (max of lines) is >= f everywhere, and equals f at the points."""
    rng = np.random.default_rng(seed)
    lines = rng.normal(size=(4, S))
    f = lambda X: (X @ lines.T).max(axis=-1)                           # noqa: E731
    pts = rng.dirichlet(np.full(S, 0.5), size=P)
    pts[rng.random(pts.shape) < 0.3] = 0.0
    pts = pts[pts.sum(1) > 0]
    pts /= pts.sum(1, keepdims=True)
    corners = f(np.eye(S))
    vals = f(pts) if len(pts) else np.zeros(0)
    Q = rng.dirichlet(np.ones(S), size=25) * rng.uniform(0.1, 2.0, size=(25, 1))
    got = sawtooth(Q, corners, pts.reshape(-1, S), vals)
    np.testing.assert_allclose(got, [naive_sawtooth(q, corners, pts, vals) for q in Q], rtol=1e-12, atol=1e-12)
    assert np.all(got >= f(Q) - 1e-12)
    if len(pts):
        np.testing.assert_allclose(sawtooth(pts, corners, pts, vals), np.minimum(vals, pts @ corners), atol=1e-12)


def test_perseus_stage_never_decreases_and_prune_keeps_values():
    m = random_model(7, S=6, A=3, O=3)
    rng = np.random.default_rng(0)
    B = rng.dirichlet(np.ones(6), size=40)
    al = blind_lower_bound(m.T, m.R, m.discount)
    ac = np.arange(3)
    for _ in range(5):
        old = (B @ al.T).max(1)
        al, ac = perseus_stage(al, ac, B, m.T, m.Z, m.R, m.discount, rng)
        assert np.all((B @ al.T).max(1) >= old - 1e-12)
    big = np.vstack([al, al - 1.0, al])
    pa, _ = prune(big, np.concatenate([ac, ac, ac]), B)
    assert len(pa) <= len(al)
    np.testing.assert_allclose((B @ pa.T).max(1), (B @ al.T).max(1))


def test_bound_ordering_qmdp_fib_upper_value_lower():
    """QMDP >= FIB >= solver upper >= V* >= lower >= blind; the blind vectors are exact blind-policy values."""
    m = random_model(11, S=5, A=3, O=2, discount=0.9)
    Qf = fib(m.T, m.Z, m.R, m.discount, tol=1e-12)
    Qm = mdp_q(m.T, m.R, m.discount)
    assert np.all(Qf <= Qm + 1e-9)
    r = solve(m, "pbvi", abs_gap=1e-2, time_limit=30)
    assert r.status == Status.CONVERGED
    assert m.start @ Qf.max(0) >= r.upper - 1e-9 and r.upper >= r.lower and r.upper - r.lower <= 1e-2
    assert r.lower >= (blind_lower_bound(m.T, m.R, m.discount) @ m.start).max() - 1e-12
    ub, _ = upper_backup(m.start[None], m.T, m.Z, m.R, m.discount, Qf.max(0), np.zeros((0, 5)), np.zeros(0))
    assert ub[0] >= r.upper - 1e-9


# ------------------------------------------------------------------------------------ closed forms
def test_one_state_value_is_best_reward_over_one_minus_gamma():
    m = FinitePOMDP(np.ones((2, 1, 1)), np.ones((2, 1, 1)), np.array([[1.0], [3.0]]), 0.9)
    r = solve(m, "pbvi", abs_gap=1e-9, time_limit=10)
    assert r.status == Status.CONVERGED and r.value == pytest.approx(30.0, abs=1e-8)
    assert r.policy.act(np.ones(1)) == 1


def test_fully_observed_two_state_equals_mdp():
    """With Z = identity, V*(b0) = max_a b0 . Q_MDP(a, .) (the state is seen after the first move)."""
    rng = np.random.default_rng(3)
    T = rng.dirichlet(np.ones(2), (3, 2))
    R = rng.normal(size=(3, 2))
    m = FinitePOMDP(T, np.tile(np.eye(2), (3, 1, 1)), R, 0.9, [0.3, 0.7])
    want = (mdp_q(T, R, 0.9) @ m.start).max()
    r = solve(m, "pbvi", abs_gap=1e-8, time_limit=10)
    assert r.status == Status.CONVERGED and r.value == pytest.approx(want, abs=1e-7)


@pytest.mark.slow
def test_tiger_reward_and_cost_sense():
    """V*(b0) = 19.3714 (REFERENCE_VALUES part A; SARSOP's log brackets it by [19.3711, 19.3721])."""
    r = solve(tiger(), "pbvi", abs_gap=1e-3, time_limit=30)
    assert r.status == Status.CONVERGED and r.success and r.abs_gap <= 1e-3
    assert r.lower <= 19.37137 + 1e-5 and r.upper >= 19.37137 - 1e-5
    c = solve(tiger("cost"), "pbvi", abs_gap=1e-3, time_limit=30)
    assert c.value == pytest.approx(-r.value) and c.lower == pytest.approx(-r.upper)
    assert c.upper == pytest.approx(-r.lower)
    assert set(r.to_dict()) >= {"value", "lower_bound", "upper_bound", "iterations", "seconds", "n_alpha",
                                "n_beliefs", "status"}


def test_limits_are_reported_not_claimed():
    m = random_model(2, S=8, A=4, O=3, discount=0.99)
    r = PBVI(abs_gap=0.0, time_limit=0.3).solve(m)
    assert r.status == Status.TIME_LIMIT and not r.success and "time limit" in r.message
    assert r.lower <= r.upper
    r = PBVI(abs_gap=0.0, max_iter=2).solve(m)
    assert r.status == Status.MAX_ITER and r.n_iter == 2 and not r.success


def test_bad_configuration():
    with pytest.raises(InputError, match="discount"):
        solve(FinitePOMDP(np.ones((1, 1, 1)), np.ones((1, 1, 1)), np.ones((1, 1)), 1.0), "pbvi")
    with pytest.raises(InputError):
        PBVI(abs_gap=-1).solve(tiger())


# ------------------------------------------------------------------------------------ reference values
#: REFERENCE_VALUES.md part A (tests/data/pomdp/PROVENANCE.md): (LB, UB, FIB). Rows with LB = UB are V*(b0)
#: to 5 d.p. Rows whose file is only in ../shared (CC BY-NC) run where that folder exists.
EXACT = {"tiger.aaai.POMDP": 1.93344, "1d.POMDP": 1.26034, "mcc-example1.POMDP": 0.37964,
         "marking.POMDP": 2.75223, "parr95.95.POMDP": 7.20104, "1d.noisy.POMDP": (1.24162, 1.24170),
         "cheese.95.POMDP": (3.48620, 3.48621), "shuttle.95.POMDP": 32.88972, "4x4.95.POMDP": 3.73227,
         "mini-hall2.POMDP": 2.71428}
LOOSE = {"network.POMDP": (293.18529, 380.88480), "4x3.95.POMDP": (1.88988, 2.11188)}


@pytest.mark.slow
@pytest.mark.pomdp_files(*sorted(EXACT))
def test_value_matches_reference(pomdp_file, pomdp_name):
    ref = EXACT[pomdp_name]
    lo, hi = ref if isinstance(ref, tuple) else (ref, ref)
    r = solve(read_pomdp(pomdp_file(pomdp_name)), "pbvi", abs_gap=1e-5, time_limit=30)
    assert lo - 1e-4 <= r.value <= hi + 1e-4
    assert r.lower <= hi + 1e-5 and r.upper >= lo - 1e-5          # the bounds bracket V*


@pytest.mark.pomdp_files(*sorted(LOOSE))
def test_value_between_reference_lb_and_fib(pomdp_file, pomdp_name):
    lb, fibv = LOOSE[pomdp_name]
    r = PBVI(abs_gap=1e-5, max_iter=30, time_limit=120).solve(read_pomdp(pomdp_file(pomdp_name)))
    assert r.status == Status.MAX_ITER
    assert r.upper <= fibv + 1e-6 and r.upper >= lb - 1e-4
    assert r.value <= r.upper
    assert r.value >= lb - 0.01 * abs(lb)          # 30 iterations get within 1 % of the reference LB
