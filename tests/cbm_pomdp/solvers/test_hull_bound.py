"""The hull lower bound (:mod:`cbm_pomdp.solvers.hull_bound`) against independent truth: the mass balance of
its decompositions, the fully observed optimum under a perfect sensor, the realizable plans and the exact
cost rates of the age policies."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_pomdp.evaluation.optimize import optimize
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.full_info import fi_rate
from cbm_pomdp.results import Status
from cbm_pomdp.solvers.hull_bound import HullSSP
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.renewal_bounds import CBMBounds

SETTINGS = settings(max_examples=5, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def wear_chain(seed: int, k: int, n_labels: int = 5, perfect: bool = False) -> tuple[CBMProblem, ObservationModel]:
    """``k`` wear levels + failure: the level rises by 0, 1 or 2 per step, sudden failure grows with wear; a
    sensor whose labels spread around ``(n_labels - 1) i / (k - 1)``."""
    rng = np.random.default_rng(seed)
    P = np.zeros((k + 1, k + 1))
    jumps = rng.dirichlet([8.0, 1.5, 0.5])
    for i in range(k):
        h = rng.uniform(0.005, 0.02) + rng.uniform(0.1, 0.3) * (i / (k - 1)) ** 2
        for d, p in enumerate(jumps):
            P[i, min(i + d, k - 1)] += (1 - h) * p
        P[i, k] = h
    P[k, k] = 1.0
    names = [f"w{i}" for i in range(k)] + ["failed"]
    det = None if perfect else {"w0": 0.02, **{s: float(rng.uniform(0.7, 0.95)) for s in names[1:k]}}
    cp = {s: float(rng.uniform(15, 30)) for s in names[:k]}
    op = {s: 0.3 * i for i, s in enumerate(names[:k])}
    pr = CBMProblem(P, c_i=float(rng.uniform(1, 4)), c_p=cp, c_c=float(rng.uniform(100, 200)), states=names,
                    operating=op, detection=det)
    centre = (n_labels - 1) * np.arange(k) / (k - 1)
    Z = np.exp(-((np.arange(n_labels)[None, :] - centre[:, None]) ** 2) / (2 * rng.uniform(0.8, 1.5) ** 2))
    return pr, ObservationModel(Z / Z.sum(axis=1, keepdims=True), kind="matrix", smoothing=0.0, source="test")


def bounds_with_points(pomdp: MaintenancePOMDP, g: float, rounds: int = 3) -> CBMBounds:
    bd = CBMBounds(pomdp)
    rng = np.random.default_rng(0)
    bd.set_lb_rate(g)
    for _ in range(rounds):
        bd.expand(g, rng)
        bd.ub_sweep(g)
        bd.lb_sweep()
    return bd


def best_age_rate(pr: CBMProblem) -> float:
    """The exact cost rate of the best of TBR(tau) and TBI(tau) (the exact evaluator, not the solver)."""
    return min(optimize(pr, kind, tau_max=300).evaluation.cost_rate for kind in ("tbr", "tbi"))


@pytest.mark.slow
@SETTINGS
@given(seed=st.integers(0, 10_000), k=st.integers(6, 8))
def test_every_decomposition_keeps_the_successor_mass_on_each_state(seed, k):
    """sum_k W[i, k] beta_k = beta_i Q after a step and beta_i (1 - det) after a clean report, W >= 0."""
    pr, obs = wear_chain(seed, k)
    pomdp = MaintenancePOMDP(pr, obs)
    bd = bounds_with_points(pomdp, 1.2 * fi_rate(pr)[0])
    hull = HullSSP.build(bd)
    assert len(hull.beliefs) > 2 * k  # points beyond the corners
    Q = pr.transition[:k, :k]
    for W, target in ((hull.w_none, hull.beliefs @ Q), (hull.w_in, hull.beliefs * (1.0 - pr.detection)[None, :])):
        assert W.data.min() >= 0.0
        np.testing.assert_allclose(W @ hull.beliefs, target, rtol=0, atol=1e-12)


@SETTINGS
@given(seed=st.integers(0, 10_000), k=st.integers(6, 8))
def test_perfect_sensor_hull_root_is_the_fully_observed_optimum(seed, k):
    """Every successor is a corner, so the hull SSP is the fully observed problem: its root is g_FI."""
    pr, _ = wear_chain(seed, k, perfect=True)
    pomdp = MaintenancePOMDP(pr, ObservationModel.perfect(k))
    g_fi = fi_rate(pr)[0]
    bd = bounds_with_points(pomdp, g_fi, rounds=1)
    hull = HullSSP.build(bd)
    floor = hull.rate_floor(2.0 * g_fi, np.concatenate([bd.corners, bd.values]), bd.g_lb)
    assert floor <= g_fi + 1e-12
    assert floor >= g_fi * (1 - 1e-8)


@pytest.mark.slow
@SETTINGS
@given(seed=st.integers(0, 10_000), k=st.integers(6, 8))
def test_hull_values_lie_below_the_plans_and_its_root_below_every_age_policy(seed, k):
    pr, obs = wear_chain(seed, k)
    pomdp = MaintenancePOMDP(pr, obs)
    g = 1.1 * fi_rate(pr)[0]
    bd = bounds_with_points(pomdp, g)
    hull = HullSSP.build(bd)
    ref = np.concatenate([bd.corners, bd.values])
    V, h = hull.values(g, ref)
    assert np.all(V <= bd.ub_values(hull.beliefs, g)[0] + 1e-9)   # below realizable plans
    assert h <= bd.renewal_upper(g)[0] + 1e-9
    Vf, hf = hull.values(g, ref, floor=ref)
    assert np.all(Vf >= np.maximum(V, ref) - 1e-9) and hf >= h - 1e-9   # the floor only raises it
    assert np.all(Vf <= bd.ub_values(hull.beliefs, g)[0] + 1e-9)
    cost, length = bd.h_plan
    floor = hull.rate_floor(cost / length, Vf, g)
    assert floor <= cost / length + 1e-12
    assert floor <= best_age_rate(pr) + 1e-12


@pytest.mark.slow
def test_a_six_level_chain_is_solved_to_the_gap_with_the_hull():
    """The solver (hull on, 6 alive states) certifies 0.1 % (in about 20 s; the time limit is only a guard);
    its floor lies below every age policy's rate and above the fully observed optimum."""
    pr, obs = wear_chain(1, 6, n_labels=6)
    res = RenewalPBVI(rel_gap=1e-3, time_limit=600).solve(MaintenancePOMDP(pr, obs))
    assert res.status is Status.CONVERGED
    assert res.extra["hull_builds"] >= 1
    assert res.upper - res.lower <= 1e-3 * res.upper
    assert res.lower <= best_age_rate(pr)
    assert res.lower >= fi_rate(pr)[0]


@pytest.mark.slow
def test_the_hull_is_built_every_round_from_the_second_and_certifies_a_sixteen_level_chain():
    """A hull build ends every Dinkelbach round from the second on (the time limit is only a guard, so none
    is skipped): a 16-level chain (17 states) then certifies 0.5 % within 6 rounds, its interval between the
    fully observed optimum and the best age policy's exact rate. (While the hull waited for the rate to
    settle within 1 %, the lower bound after 5 rounds was 3.3599 against 3.4241, the first build came in
    round 6, and the run took 5x as long.)"""
    pr, obs = wear_chain(3, 16, n_labels=8)
    res = RenewalPBVI(rel_gap=5e-3, time_limit=600, max_iter=6).solve(MaintenancePOMDP(pr, obs))
    assert res.status is Status.CONVERGED, res.message
    assert res.extra["hull_builds"] == res.n_iter - 1
    assert fi_rate(pr)[0] <= res.lower <= res.upper <= best_age_rate(pr) + 1e-9


def test_a_build_past_its_deadline_gives_nothing():
    """The LPs stop at the deadline (checked between chunks): the build then returns None, so a solver keeps
    its bounds as they were."""
    pr, obs = wear_chain(0, 6)
    bd = bounds_with_points(MaintenancePOMDP(pr, obs), 1.2 * fi_rate(pr)[0], rounds=1)
    assert HullSSP.build(bd, deadline=time.perf_counter() - 1.0) is None
    assert HullSSP.build(bd) is not None
