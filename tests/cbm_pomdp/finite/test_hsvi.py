"""HSVI / SARSOP sampling: kernels against naive versions, bounds against reference values and two other
methods (PBVI, exact finite-horizon values), monotone trajectories, limits, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.finite._hsvi_kernels import (
    lp_prune_points,
    lp_sweep,
    lp_upper,
    sawtooth_argmin,
    sawtooth_excluding_self,
    sawtooth_ordered,
    support_masks,
)
from cbm_pomdp.finite.finite_horizon import finite_horizon_value
from cbm_pomdp.finite.hsvi import HSVI, SARSOP, _Run, lp_prune, sawtooth_numpy
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pbvi import PBVI, fib, sawtooth
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.maintenance_chain import maintenance_chain
from cbm_pomdp.results import Status


def random_model(seed: int, S: int = 4, A: int = 3, O: int = 3, discount: float = 0.9,
                 values: str = "reward") -> FinitePOMDP:
    rng = np.random.default_rng(seed)
    return FinitePOMDP(rng.dirichlet(np.ones(S) * 0.5, (A, S)), rng.dirichlet(np.ones(O), (A, S)),
                       rng.normal(size=(A, S)), discount, rng.dirichlet(np.ones(S)), values=values)


def tiger(values: str = "reward", discount: float = 0.95) -> FinitePOMDP:
    """Tiger from its published definition (Kaelbling, Littman and Cassandra 1998)."""
    T = np.array([np.eye(2), np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    Z = np.array([[[0.85, 0.15], [0.15, 0.85]], np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return FinitePOMDP(T, Z, R if values == "reward" else -R, discount, values=values)


# ------------------------------------------------------------------------------------ kernels
def _csr(pts):
    rows, cols = np.nonzero(pts)
    ptr = np.zeros(pts.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=pts.shape[0]), out=ptr[1:])
    return ptr, cols.astype(np.int64), 1.0 / pts[rows, cols]


def _random_points(rng: np.random.Generator, S: int, P: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to ``P`` sparse beliefs over ``S`` states, corner values and point values below the corners'
    interpolation (a valid upper-bound point set)."""
    pts = rng.dirichlet(np.full(S, 0.5), size=P)
    pts[rng.random(pts.shape) < 0.3] = 0.0
    pts = pts[pts.sum(1) > 0]
    pts /= pts.sum(1, keepdims=True)
    corners = rng.normal(size=S) + 3.0
    vals = pts @ corners - rng.uniform(0, 2, size=len(pts))
    return pts, corners, vals


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(2, 6), P=st.integers(1, 8))
def test_ordered_sawtooth_and_self_exclusion_match_naive(seed, S, P):
    rng = np.random.default_rng(seed)
    pts, corners, vals = _random_points(rng, S, P)
    exc = vals - pts @ corners
    Q = rng.dirichlet(np.ones(S), size=20) * rng.uniform(0.1, 2.0, size=(20, 1))
    ptr, ind, inv = _csr(pts)
    out = np.empty(20)
    sawtooth_ordered(Q, Q.sum(1), np.argsort(exc), ptr, ind, inv, exc, out)
    np.testing.assert_allclose(Q @ corners + out, sawtooth(Q, corners, pts, vals), atol=1e-12)
    # the decomposition behind it: Q = ratio * b_idx + a non-negative rest, valued at the same bound
    idx, ratio = np.empty(20, dtype=np.int64), np.empty(20)
    sawtooth_argmin(Q, Q.sum(1), np.argsort(exc), ptr, ind, inv, exc, idx, ratio)
    some = idx >= 0
    np.testing.assert_array_equal(some, out < 0)
    np.testing.assert_allclose(ratio[some] * exc[idx[some]], out[some], atol=1e-12)
    assert np.all(Q[some] - ratio[some, None] * pts[idx[some]] >= -1e-12) and np.all(ratio[~some] == 0)
    excl = np.empty(len(pts))
    sawtooth_excluding_self(pts, ptr, ind, inv, exc, excl)
    for j in range(len(pts)):
        others = np.arange(len(pts)) != j
        want = sawtooth(pts[j:j + 1], corners, pts[others], vals[others])[0]
        assert pts[j] @ corners + excl[j] == pytest.approx(want, abs=1e-12)


def test_lp_prune_keeps_the_upper_envelope():
    rng = np.random.default_rng(4)
    al = rng.normal(size=(40, 3))
    ac = rng.integers(0, 3, size=40)
    kept, kac = lp_prune(np.vstack([al, al[:5]]), np.concatenate([ac, ac[:5]]))
    B = rng.dirichlet(np.ones(3), size=4000)
    assert len(kept) < len(al)
    np.testing.assert_allclose((B @ kept.T).max(1), (B @ al.T).max(1), atol=1e-9)
    assert set(map(tuple, kept)) <= set(map(tuple, al)) and len(kac) == len(kept)


# ------------------------------------------------------------------------------------ reference values
#: REFERENCE_VALUES part A (tests/data/pomdp/reference_values.csv): files whose LB = UB (V*(b0) to 5 d.p.)
EXACT = {"tiger.95.POMDP": 19.37137, "tiger.aaai.POMDP": 1.93344, "paint.95.POMDP": 3.29360,
         "stand-tiger.95.POMDP": 50.37724, "mcc-example1.POMDP": 0.37964, "web-mall.POMDP": (6.90422, 6.90423),
         "marking.POMDP": 2.75223, "saci-s12-a6-z5.95.POMDP": 14.83447, "mini-hall2.POMDP": 2.71428,
         "4x4.95.POMDP": 3.73227, "1d.noisy.POMDP": (1.24162, 1.24170), "cheese.95.POMDP": (3.48620, 3.48621),
         "shuttle.95.POMDP": 32.88972, "parr95.95.POMDP": 7.20104, "1d.POMDP": 1.26034}
#: (reference LB, FIB at b0): a valid solver lands in [LB - tol, FIB]
LOOSE = {"network.POMDP": (293.18529, 380.88480), "web-ad.POMDP": (0.80382, 0.81751),
         "4x5x2.95.POMDP": (2.08251, 3.36964), "4x3.95.POMDP": (1.88988, 2.11188)}


@pytest.mark.slow
@pytest.mark.pomdp_files(*sorted(EXACT))
@pytest.mark.parametrize("cls", [HSVI, SARSOP])
def test_bounds_bracket_the_reference_value(pomdp_file, pomdp_name, cls):
    ref = EXACT[pomdp_name]
    lo, hi = ref if isinstance(ref, tuple) else (ref, ref)
    r = cls(abs_gap=1e-3 * max(abs(lo), 1.0), rel_gap=None, time_limit=60).solve(read_pomdp(pomdp_file(pomdp_name)))
    assert r.status == Status.CONVERGED and r.upper - r.lower <= 1e-3 * max(abs(lo), 1.0) + 1e-12
    assert r.lower <= hi + 1e-5 and r.upper >= lo - 1e-5
    assert r.value == r.lower and r.policy.value(r.policy.initial_belief()) == pytest.approx(r.lower, abs=1e-9)


@pytest.mark.slow
@pytest.mark.pomdp_files(*sorted(LOOSE))
def test_bounds_lie_between_the_reference_lower_bound_and_fib(pomdp_file, pomdp_name):
    lb, fibv = LOOSE[pomdp_name]
    r = HSVI(rel_gap=1e-3, time_limit=10).solve(read_pomdp(pomdp_file(pomdp_name)))
    assert r.upper <= fibv + 1e-6 and r.lower <= r.upper
    assert r.upper >= lb - 1e-5                    # V* >= the reference LB, so a valid upper bound is above it


@pytest.mark.slow
def test_rocksample_4_4_certified_above_the_reference_lower_bound(benchmarks_dir):
    """REFERENCE_VALUES: computed LB 16.73938, FIB 22.41007, published about 18.0 (HSVI2, SARSOP)."""
    r = HSVI(rel_gap=1e-3, time_limit=120).solve(read_pomdp(benchmarks_dir / "RockSample_4_4.pomdp"))
    assert r.status == Status.CONVERGED
    assert 16.73938 - 1e-4 <= r.upper and r.lower <= 22.41007 and abs(r.lower - 18.0) < 0.3


# ------------------------------------------------------------------------------------ other methods
@pytest.mark.parametrize("seed", [0, 1])
def test_agrees_with_pbvi_on_random_models(seed):
    m = random_model(seed, S=4, A=3, O=2, discount=0.9)
    h = HSVI(abs_gap=1e-3, rel_gap=None, time_limit=60).solve(m)
    p = PBVI(abs_gap=1e-3, time_limit=60).solve(m)
    assert h.status == p.status == Status.CONVERGED
    assert h.lower <= p.upper + 1e-9 and p.lower <= h.upper + 1e-9     # both bracket the same V*
    assert abs(h.value - p.value) <= 2e-3


def test_agrees_with_the_exact_long_horizon_value():
    """|V* - V_N| <= gamma^N max|R| / (1 - gamma); V_300 of Tiger from the exact belief tree."""
    m = tiger()
    fh = finite_horizon_value(m, 300, method="tree")
    tail = 0.95 ** 300 * 100 / 0.05
    h = HSVI(abs_gap=1e-4, rel_gap=None, time_limit=60).solve(m)
    assert fh.status == Status.OPTIMAL and h.status == Status.CONVERGED
    assert h.lower - tail <= fh.value <= h.upper + tail
    assert fh.value == pytest.approx(19.37137, abs=1e-4)               # REFERENCE_VALUES part A


def test_cost_sense_mirrors_reward_sense():
    """The cost file's bounds are the reward file's, negated and swapped (both bracket -V* = -19.37137).

    The step schedule depends on measured time, so the two runs need not stop at the same digits.
    """
    r = HSVI(abs_gap=1e-3, rel_gap=None, time_limit=30).solve(tiger())
    c = HSVI(abs_gap=1e-3, rel_gap=None, time_limit=30).solve(tiger("cost"))
    assert r.lower <= 19.37137 + 1e-5 <= r.upper + 2e-5 and c.lower - 2e-5 <= -19.37137 <= c.upper + 1e-5
    assert c.value == c.upper and r.value == r.lower and c.upper - c.lower <= 1e-3
    assert c.policy.value(np.array([0.5, 0.5])) == pytest.approx(c.upper)
    assert c.policy.act(np.array([0.5, 0.5])) == r.policy.act(np.array([0.5, 0.5])) == 0    # listen


def test_fully_observed_problem_equals_the_mdp():
    """With Z = identity, V*(b0) = max_a b0 . Q_MDP(a, .) (the state is seen after the first move)."""
    rng = np.random.default_rng(3)
    T = rng.dirichlet(np.ones(3), (2, 3))
    R = rng.normal(size=(2, 3))
    m = FinitePOMDP(T, np.tile(np.eye(3), (2, 1, 1)), R, 0.9, [0.2, 0.3, 0.5])
    V = np.zeros(3)
    for _ in range(2000):
        V = (R + 0.9 * T @ V).max(axis=0)
    want = ((R + 0.9 * T @ V) @ m.start).max()
    r = SARSOP(abs_gap=1e-7, rel_gap=None, time_limit=30).solve(m)
    assert r.status == Status.CONVERGED and r.lower - 1e-9 <= want <= r.upper + 1e-9


# ------------------------------------------------------------------------------------ trajectories, limits
@pytest.mark.slow
@pytest.mark.parametrize("values", ["reward", "cost"])
def test_bounds_are_monotone_along_the_trajectory(values):
    m = random_model(5, S=8, A=3, O=4, discount=0.95, values=values)
    r = HSVI(abs_gap=1e-3, rel_gap=None, time_limit=3).solve(m)          # any stop: the trajectory so far
    t, lo, up = np.array(r.history).T
    assert np.all(np.diff(t) >= 0) and np.all(np.diff(lo) >= -1e-12) and np.all(np.diff(up) <= 1e-12)
    assert np.all(lo <= up + 1e-12) and (lo[-1], up[-1]) == (r.lower, r.upper)


@pytest.mark.slow
def test_time_limit_returns_valid_bounds_without_claiming_convergence(benchmarks_dir):
    m = read_pomdp(benchmarks_dir / "hallway.POMDP")
    r = HSVI(rel_gap=0.0, time_limit=1.0).solve(m)
    assert r.status == Status.TIME_LIMIT and not r.success and "time limit" in r.message
    Q = fib(m.T, m.Z, m.rewards(), m.discount)
    assert r.lower <= r.upper <= (Q @ m.start).max() + 1e-9          # FIB at b0 is a valid upper bound
    assert r.lower >= 0.0                                             # rewards are >= 0 in hallway
    r = SARSOP(rel_gap=0.0, max_trials=3, time_limit=60).solve(m)
    assert r.status == Status.MAX_ITER and r.n_iter == 3 and not r.success


# ------------------------------------------------------------------------------------ finite horizon
def naive_value(m: FinitePOMDP, b: np.ndarray, n: int) -> float:
    if n == 0:
        return 0.0
    best = -math.inf
    for a in range(m.n_actions):
        v = b @ m.rewards()[a]
        for o in range(m.n_obs):
            un = (b @ m.T[a]) * m.Z[a][:, o]
            if un.sum() > 0:
                v += m.discount * un.sum() * naive_value(m, un / un.sum(), n - 1)
        best = max(best, v)
    return best


@pytest.mark.parametrize(("seed", "horizon"), [(0, 1), (1, 3), (2, 5), (3, 6)])
def test_finite_horizon_tree_is_exact_and_point_bounds_bracket_it(seed, horizon):
    m = random_model(seed, S=3, A=2, O=2, discount=1.0)
    exact = finite_horizon_value(m, horizon, method="tree")
    assert exact.status == Status.OPTIMAL
    assert exact.value == pytest.approx(naive_value(m, m.start, horizon), abs=1e-10)
    assert exact.policy.value(m.start, 0) == pytest.approx(exact.value, abs=1e-10)
    pb = finite_horizon_value(m, horizon, method="point", n_beliefs=100)
    assert pb.lower - 1e-9 <= exact.value <= pb.upper + 1e-9


def test_undiscounted_file_with_a_horizon(benchmarks_dir):
    m = read_pomdp(benchmarks_dir / "cheng.D3-1.POMDP")
    assert m.discount == 1.0
    exact = finite_horizon_value(m, 4)
    pb = finite_horizon_value(m, 4, method="point", n_beliefs=300)
    assert exact.method == "finite-horizon-tree" and pb.lower - 1e-9 <= exact.value <= pb.upper + 1e-9
    assert exact.value == pytest.approx(naive_value(m, m.start, 4), abs=1e-9)
    auto = solve(m, "auto", horizon=4)
    assert auto.value == pytest.approx(exact.value)


# ------------------------------------------------------------------------------------ auto, bad input
def test_auto_certifies_tiger_and_reports_its_methods():
    r = solve(tiger(), "auto", abs_gap=1e-3, rel_gap=None, time_limit=30)
    assert r.status == Status.CONVERGED and r.lower <= 19.37137 + 1e-5 <= r.upper + 2e-5
    assert r.method == "hsvi" and [d["method"] for d in r.extra["methods"]] == ["hsvi"]


def test_auto_combines_bounds_when_the_first_method_stops_short():
    m = random_model(9, S=12, A=4, O=5, discount=0.97)
    r = solve(m, "auto", abs_gap=0.0, rel_gap=None, time_limit=2.0)
    runs = r.extra["methods"]
    assert r.status == Status.TIME_LIMIT and [d["method"] for d in runs] == ["hsvi", "pbvi"]
    assert r.lower == max(d["lower"] for d in runs) and r.upper == min(d["upper"] for d in runs)
    assert r.lower <= r.upper


def test_discount_one_without_horizon_is_refused_with_the_reason(benchmarks_dir):
    m = read_pomdp(benchmarks_dir / "cheng.D3-1.POMDP")
    for call in (lambda: HSVI().solve(m), lambda: solve(m, "auto")):
        with pytest.raises(InputError, match="ill-posed") as err:
            call()
        assert err.value.field == "discount" and err.value.value == 1.0
        assert "horizon" in str(err.value) and "per step" in str(err.value)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"abs_gap": -1.0}, "abs_gap"), ({"rel_gap": math.nan}, "rel_gap"), ({"abs_gap": None, "rel_gap": None}, "abs_gap"),
    ({"time_limit": 0.0}, "time_limit"), ({"sampling": "fsvi"}, "sampling"), ({"kappa": 0.0}, "kappa"),
    ({"lp_upper_budget": -1}, "lp_upper_budget"),
])
def test_bad_configuration_names_the_parameter(kwargs, field):
    with pytest.raises(InputError) as err:
        HSVI(**kwargs).solve(tiger())
    assert err.value.field == field


def test_bad_horizon_names_the_parameter():
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InputError) as err:
            finite_horizon_value(tiger(), bad)
        assert err.value.field == "horizon" and err.value.value == bad
    with pytest.raises(InputError) as err:
        finite_horizon_value(tiger(), 3, method="exact")
    assert err.value.field == "method"


# ------------------------------------------------------------------------------------ LP upper bound
def _envelope_by_highs(Q, pts, vals, corners):
    """The LP ``min lam . vals + mu . corners``, ``pts^T lam + mu = q``, ``lam, mu >= 0`` by scipy's HiGHS.

    With HiGHS' tightest primal feasibility tolerance (1e-10): at the default 1e-7 it lets a point put
    mass 1e-7 where q has 1e-286 (a chain's Poisson tail), and its optimum at such queries is then up to
    0.01 below the true envelope."""
    from scipy.optimize import linprog

    S = pts.shape[1]
    A = np.hstack([pts.T, np.eye(S)])
    return np.array([linprog(np.concatenate([vals, corners]), A_eq=A, b_eq=q, bounds=(0, None), method="highs",
                             options={"primal_feasibility_tolerance": 1e-10}).fun for q in Q])


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), S=st.integers(2, 9), P=st.integers(1, 40))
def test_lp_envelope_matches_highs_and_is_below_the_sawtooth(seed, S, P):
    rng = np.random.default_rng(seed)
    pts, corners, vals = _random_points(rng, S, P)
    Q = rng.dirichlet(np.ones(S), size=12) * rng.uniform(0.1, 2.0, size=(12, 1))
    Q[rng.random(Q.shape) < 0.2] = 0.0
    Q = Q[Q.sum(1) > 0]
    out = np.empty(len(Q))
    lp_upper(Q, Q.sum(1), pts, vals, corners, support_masks(pts), np.ones(len(pts), dtype=bool), out, 4 * S + 50)
    np.testing.assert_allclose(out, _envelope_by_highs(Q, pts, vals, corners), atol=1e-8)
    assert np.all(out <= sawtooth(Q, corners, pts, vals) + 1e-12)          # the tightest interpolation


def test_lp_prune_points_keeps_the_envelope():
    rng = np.random.default_rng(7)
    S = 4
    pts = rng.dirichlet(np.ones(S), size=60)
    corners = np.full(S, 5.0)
    vals = pts @ corners - rng.uniform(0, 1, size=60)
    vals[::3] += 0.8                                                    # some points lie above the others' hull
    keep = np.ones(60, dtype=bool)
    lp_prune_points(pts, vals, corners, support_masks(pts), keep, 100)
    assert 0 < keep.sum() < 60
    Q = rng.dirichlet(np.ones(S), size=300)
    full, kept = np.empty(300), np.empty(300)
    lp_upper(Q, Q.sum(1), pts, vals, corners, support_masks(pts), np.ones(60, dtype=bool), full, 100)
    lp_upper(Q, Q.sum(1), pts, vals, corners, support_masks(pts), keep, kept, 100)
    np.testing.assert_allclose(kept, full, atol=1e-9)


def _no_warm():
    """The empty basis store of :func:`lp_sweep`: every LP from the slack basis."""
    return np.zeros((0, 1, 1, 1), dtype=np.int64), np.zeros((0, 1, 1), dtype=np.int64)


def test_lp_sweep_is_a_gauss_seidel_pass_of_lp_backups():
    """Point j's new value is the one-step backup over the envelope that holds when j is visited."""
    m = maintenance_chain(5)
    rng = np.random.default_rng(2)
    pts = rng.dirichlet(np.ones(m.n_states), size=12)
    R = m.rewards()
    Q = fib(m.T, m.Z, R, m.discount)
    corners = Q.max(axis=0)
    vals = pts @ corners - rng.uniform(0, 0.5, size=12)
    ZT = np.ascontiguousarray(m.Z.transpose(0, 2, 1))
    masks, order = support_masks(pts), np.argsort(vals)
    got = vals.copy()
    ucache, abest = np.full((12, m.n_actions, m.n_obs), np.inf), np.full(12, -1)
    lp_sweep(order, pts, got, corners, masks, np.ascontiguousarray(m.T), ZT, R, m.discount, np.ascontiguousarray(Q.T),
             100, ucache, abest, *_no_warm())
    want = vals.copy()
    for j in order:                                                     # the same pass, written out
        q = np.empty(m.n_actions)
        for a in range(m.n_actions):
            tau = (pts[j] @ m.T[a])[None, :] * ZT[a]                      # (O, S)
            live = tau.sum(1) > 0
            env = _envelope_by_highs(tau[live], pts, want, corners)
            q[a] = R[a] @ pts[j] + m.discount * np.minimum(env, (tau[live] @ Q.T).max(1)).sum()
        want[j] = min(want[j], q.max())
    np.testing.assert_allclose(got, want, atol=1e-7)
    assert np.all(got <= vals)


def test_lp_sweep_cache_skips_actions_without_changing_values():
    """A pass that skips the actions whose cached successor values bound them below the best one gives the
    same values as a pass that backs up every action, and skips some of them."""
    m = maintenance_chain(6)
    rng = np.random.default_rng(5)
    pts = rng.dirichlet(np.ones(m.n_states) * 0.5, size=40)
    R = m.rewards()
    Q = fib(m.T, m.Z, R, m.discount)
    corners = Q.max(axis=0)
    vals = pts @ corners - rng.uniform(0, 1.0, size=40)
    ZT = np.ascontiguousarray(m.Z.transpose(0, 2, 1))
    args = (corners, support_masks(pts), np.ascontiguousarray(m.T), ZT, R, m.discount, np.ascontiguousarray(Q.T), 100)
    order = np.argsort(vals)
    cached, fresh = vals.copy(), vals.copy()
    uc, ab = np.full((40, m.n_actions, m.n_obs), np.inf), np.full(40, -1)
    for _ in range(3):
        lp_sweep(order, pts, cached, *args, uc, ab, *_no_warm())
        before = uc.copy()
        lp_sweep(order, pts, fresh, *args, np.full_like(uc, np.inf), np.full(40, -1), *_no_warm())
        np.testing.assert_array_equal(cached, fresh)
    lp_sweep(order, pts, cached, *args, uc, ab, *_no_warm())
    assert np.any((uc == before).all(axis=2)) and np.all(uc <= before + 1e-12)  # some actions skipped, none rose


def _chain_points(k: int, n: int, seed: int):
    """``n`` beliefs of ``maintenance_chain(k)`` met along random-action runs from new (floored as the solver
    stores them), values below their corner interpolation, and the model's arrays for :func:`lp_sweep`."""
    m = maintenance_chain(k)
    rng = np.random.default_rng(seed)
    R = m.rewards()
    Q = fib(m.T, m.Z, R, m.discount)
    corners = Q.max(axis=0)
    pts, raw, b = [], [], m.start
    for _ in range(n):
        a = int(rng.integers(2))                                     # continue or inspect: wear goes on
        un = (b @ m.T[a]) * m.Z[a][:, int(rng.integers(m.n_obs - 1))]
        b = un / un.sum() if un.sum() > 0 else m.start
        raw.append(b)
        f = np.where(b < 1e-6, 0.0, b)
        pts.append(f / f.sum())
    pts = np.array(pts)
    vals = pts @ corners - rng.uniform(0.5, 3.0, size=n)
    ZT = np.ascontiguousarray(m.Z.transpose(0, 2, 1))
    _chain_points.raw = np.array(raw)                                   # the beliefs before the floor
    return m, pts, vals, corners, Q, ZT, R


@pytest.mark.slow
def test_lp_sweep_warm_start_is_valid_and_as_tight():
    """A pass whose LPs start from the last pass's bases keeps every value an upper bound of the exact
    Gauss-Seidel backup (HiGHS on the envelope it sees), within 1e-7 of it, and not above the cold pass."""
    m, pts, vals, corners, Q, ZT, R = _chain_points(12, 30, 3)
    P = len(pts)
    args = (corners, support_masks(pts), np.ascontiguousarray(m.T), ZT, R, m.discount, np.ascontiguousarray(Q.T), 200)
    order = np.argsort(vals)
    warm, cold = vals.copy(), vals.copy()
    wb = np.zeros((P, m.n_actions, m.n_obs, m.n_states), dtype=np.int64)
    wn = np.zeros((P, m.n_actions, m.n_obs), dtype=np.int64)
    def fresh():
        return np.full((P, m.n_actions, m.n_obs), np.inf), np.full(P, -1)

    lp_sweep(order, pts, warm, *args, *fresh(), wb, wn)                 # stores the bases
    lp_sweep(order, pts, cold, *args, *fresh(), *_no_warm())
    np.testing.assert_array_equal(warm, cold)                           # nothing stored yet: the same pass
    assert (wn > 0).mean() > 0.8                                        # (a, o) of probability 0 store none
    start = warm.copy()
    lp_sweep(order, pts, warm, *args, *fresh(), wb, wn)
    lp_sweep(order, pts, cold, *args, *fresh(), *_no_warm())
    want = start.copy()
    for j in order:                                                     # the exact second pass
        q = np.empty(m.n_actions)
        for a in range(m.n_actions):
            tau = (pts[j] @ m.T[a])[None, :] * ZT[a]
            live = tau.sum(1) > 0
            env = _envelope_by_highs(tau[live], pts, want, corners)
            q[a] = R[a] @ pts[j] + m.discount * np.minimum(env, (tau[live] @ Q.T).max(1)).sum()
        want[j] = min(want[j], q.max())
    assert np.all(warm >= want - 1e-7 * (1 + np.abs(want)))             # valid (HiGHS' own tolerance)
    np.testing.assert_allclose(warm, want, atol=1e-7)
    assert np.all(warm <= cold + 1e-9 * (1 + np.abs(cold)))


def test_lp_envelope_with_tiny_query_coordinates_matches_highs():
    """Successors of a 33-state chain carry probabilities down to 1e-150 (Poisson tails); the envelope moves
    the ones below QUERY_FLOOR of the mass to the corners and still matches HiGHS on the full query."""
    m, pts, vals, corners, _, ZT, _ = _chain_points(32, 60, 4)
    X = np.vstack([(p @ m.T[0])[None, :] * ZT[0] for p in _chain_points.raw[::3]])
    X = X[X.sum(1) > 0]
    share = X / X.sum(1, keepdims=True)
    assert share[X > 0].min() < 1e-30 and np.mean((share > 0) & (share < 1e-12)) > 0.05
    out = np.empty(len(X))
    lp_upper(np.ascontiguousarray(X), X.sum(1), pts, vals, corners, support_masks(pts), np.ones(len(pts), dtype=bool),
             out, 4 * m.n_states + 50)
    ref = _envelope_by_highs(X, pts, vals, corners)
    assert np.all(out >= ref - 1e-8 * (1 + np.abs(ref)))                # a valid upper bound
    np.testing.assert_allclose(out, ref, atol=1e-4)                     # and near the optimum (was 0.01 off)


@pytest.mark.slow
def test_support_floor_is_checked_and_applied():
    m = maintenance_chain(8)
    with pytest.raises(InputError, match="support_floor"):
        HSVI(support_floor=0.5).solve(m)
    run = _Run(HSVI(support_floor=1e-6, time_limit=5), m)
    run.run()
    P = run.U.P
    pts = run.U.dense[:P]
    nz = pts[pts > 0]
    assert nz.min() >= 1e-6 * (1 - 1e-9)                                 # every stored point is floored
    np.testing.assert_allclose(pts.sum(1), 1.0)


def test_chain_bounds_with_lp_and_sawtooth_bracket_each_other():
    """Both interpolations give valid bounds on the same V*(b0): each side brackets the other's."""
    m = maintenance_chain(4)
    lp = HSVI(rel_gap=5e-3, time_limit=20).solve(m)
    st_ = HSVI(rel_gap=5e-3, time_limit=20, lp_upper_budget=0).solve(m)
    assert lp.lower <= st_.upper + 1e-9 and st_.lower <= lp.upper + 1e-9
    assert lp.status == Status.CONVERGED


@pytest.mark.slow
def test_warm_store_is_capped_and_points_beyond_it_start_cold(monkeypatch):
    """With the stored bases capped at 64 points, later points' LPs start from the slack basis: the store
    stops growing and both bounds still bracket those of an uncapped run."""
    import cbm_pomdp.finite.hsvi as hsvi_mod

    m = maintenance_chain(8)
    free = _Run(HSVI(rel_gap=1e-3, time_limit=4), m)
    ref = free.run()
    monkeypatch.setattr(hsvi_mod, "WARM_STORE_BYTES", 64 * m.n_actions * m.n_obs * m.n_states * 8)
    capped = _Run(HSVI(rel_gap=1e-3, time_limit=4), m)
    res = capped.run()
    assert capped.U.P > 64 and capped.U.wbasis.shape[0] == 64
    assert res.lower <= ref.upper + 1e-9 and ref.lower <= res.upper + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_numpy_sawtooth_matches_the_compiled_kernels(seed):
    """The numpy sawtooth of small point sets equals the compiled one (queries, and points without themselves)."""
    rng = np.random.default_rng(seed)
    S, P = 5, 12
    pts = rng.dirichlet(np.ones(S) * 0.4, P) * (rng.random((P, S)) < 0.8)
    pts[pts.sum(axis=1) == 0, 0] = 1.0
    pts /= pts.sum(axis=1, keepdims=True)
    exc = rng.normal(size=P) - 0.5
    Q = rng.dirichlet(np.ones(S), 30) * rng.uniform(0.2, 1.0, (30, 1))         # unnormalised queries
    rows, cols = np.nonzero(pts)
    indptr = np.zeros(P + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=P), out=indptr[1:])
    inv = 1.0 / pts[rows, cols]
    out = np.empty(len(Q))
    sawtooth_ordered(Q, Q.sum(axis=1), np.argsort(exc, kind="stable"), indptr, cols, inv, exc, out)
    np.testing.assert_allclose(sawtooth_numpy(Q, pts, exc), out, rtol=1e-12, atol=1e-14)
    self_out = np.empty(P)
    sawtooth_excluding_self(np.ascontiguousarray(pts), indptr, cols, inv, exc, self_out)
    np.testing.assert_allclose(sawtooth_numpy(pts, pts, exc, exclude_self=True), self_out, rtol=1e-12, atol=1e-14)


def test_a_small_file_certifies_without_loading_the_compiled_kernels():
    """Tiger certifies while its points fit the numpy sawtooth: numba is never imported (start-up time)."""
    import subprocess
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "data" / "pomdp" / "tiger.95.POMDP"
    code = ("import sys\nfrom cbm_pomdp.finite.pomdp_io import read_pomdp\n"
            "from cbm_pomdp import solve\n"
            f"r = solve(read_pomdp({str(path)!r}), 'auto', abs_gap=1e-3, rel_gap=0.0)\n"
            "assert r.status.value == 'converged', r.status\nprint('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
