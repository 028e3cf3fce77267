"""Plans from Gauss-Seidel sweeps with self-loops (``solvers.controller_bound``), against independent truth:
run to failure (a plan that loops on every symbol) against the chain's closed form and a Monte Carlo run of
the chain, perfect observations against the fully observed optimum (both objectives), the renewal plan's
rate against the certified bounds of the renewal solver and the grid, and the returned policies' simulated
costs against their intervals."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_pomdp.model import Action
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.full_info import fi_discounted, fi_rate
from cbm_pomdp.solvers.controller_bound import collect_beliefs, plan_sweeps, plan_upper
from cbm_pomdp.solvers.grid_vi import GridVI
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.renewal_bounds import remaining_steps

from .test_grid_vi import sensor, wear_problem


def _pomdp() -> MaintenancePOMDP:
    return MaintenancePOMDP(wear_problem(), sensor())


def test_a_plan_looping_on_every_symbol_is_run_to_failure():
    """With e_new the only point and a rate so high that longer cycles always pay, the renewal plan loops back
    to itself on every symbol: run to failure, whose cycle length is the closed form ``(I - Q)^-1 1`` and whose
    cycle cost (the corrective cost plus the operating costs on the way) a plain simulation of the chain gives."""
    pomdp = _pomdp()
    pr = pomdp.problem
    res = plan_sweeps(pomdp, pomdp.b0[None, :], g=1e4, deadline=np.inf)
    assert res.ecl == pytest.approx(float(remaining_steps(pomdp)[0]), rel=1e-10)
    rng = np.random.default_rng(3)
    m, P, n = pomdp.m, pr.transition, 20_000
    s = np.zeros(n, dtype=int)
    cost = np.zeros(n)
    alive = np.ones(n, dtype=bool)
    cum = np.cumsum(P, axis=1)
    while alive.any():
        i = np.flatnonzero(alive)
        s2 = (rng.random(i.size)[:, None] > cum[s[i]]).sum(axis=1)
        dead = s2 == m
        cost[i[dead]] += pr.c_c
        cost[i[~dead]] += pr.operating[s2[~dead]]
        s[i] = np.minimum(s2, m - 1)
        alive[i[dead]] = False
    se = cost.std() / np.sqrt(n)
    assert abs(res.ecc - cost.mean()) < 4 * se


@pytest.mark.parametrize("discount", [None, 0.97])
def test_perfect_observations_give_the_fully_observed_optimum(discount):
    """Every belief is a corner: the plans at the corners are the fully observed problem's policy, whose value
    (policy iteration, ``policies.full_info``) the renewal plan's objective meets; no plan beats the optimum."""
    pr = wear_problem(discount)
    pomdp = MaintenancePOMDP(pr, ObservationModel.perfect(pr.n_alive))
    truth = fi_rate(pr)[0] if discount is None else fi_discounted(pr)[0]
    pts = np.concatenate([pomdp.b0[None, :], np.eye(pr.n_alive)])
    res = plan_sweeps(pomdp, pts, truth, deadline=np.inf, rel_gap=1e-9)
    assert res.value == pytest.approx(truth, rel=1e-7)
    assert res.value >= truth * (1 - 1e-9)


@pytest.mark.slow
def test_discounted_plans_give_a_flat_policy_worth_their_bound():
    """Discounted: the policy is alpha vectors on the flat model whose value at its start is the bound, and its
    simulated discounted cost lies in [grid lower bound, bound] (99.7 % interval)."""
    pomdp = MaintenancePOMDP(wear_problem(0.9), sensor())
    grid, controller = GridVI(rel_gap=1e-4, time_limit=10, max_resolution=16).solve_with_controller(pomdp)
    res = plan_upper(pomdp, controller, grid.lower, deadline=np.inf, lower=grid.lower, rel_gap=1e-4)
    pol = res.policy
    flat = pol.model
    assert float(pol.alphas.min(axis=0) @ flat.start) == pytest.approx(res.upper, rel=1e-12)
    assert res.upper >= grid.lower * (1 - 1e-12)
    est = pol.simulate(n_runs=4000, max_steps=200, seed=2)
    half = est.half_width / 1.96 * 3.0
    assert grid.lower - half <= est.mean <= res.upper + half


@pytest.mark.slow
def test_the_renewal_plan_rate_is_bracketed_by_certified_bounds():
    """The plans' rate is achievable: at or above the renewal solver's and the grid's certified lower bounds, and
    as good as the renewal solver's converged policy within the gap asked for."""
    pomdp = _pomdp()
    ref = RenewalPBVI(rel_gap=1e-3, time_limit=20).solve(pomdp)
    grid, controller = GridVI(rel_gap=1e-4, time_limit=20, max_resolution=24).solve_with_controller(pomdp)
    res = plan_upper(pomdp, controller, grid.lower, deadline=np.inf, lower=grid.lower, rel_gap=1e-4)
    assert res.upper >= ref.lower * (1 - 1e-12) and res.upper >= grid.lower * (1 - 1e-12)
    assert res.upper <= ref.upper * (1 + 1e-3)
    assert res.lower == grid.lower and res.policy is not None


@pytest.mark.slow
def test_the_policy_simulates_within_its_interval():
    """The returned policy (the best plan at each belief), simulated from a new component, costs a rate inside
    [grid lower bound, plans' upper bound] (99.7 % interval of the renewal-reward estimate)."""
    pomdp = _pomdp()
    pr = pomdp.problem
    grid, controller = GridVI(rel_gap=1e-4, time_limit=20, max_resolution=24).solve_with_controller(pomdp)
    res = plan_upper(pomdp, controller, grid.lower, deadline=np.inf, lower=grid.lower, rel_gap=1e-4)
    pol = res.policy
    rng = np.random.default_rng(5)
    m, n_chains, steps = pomdp.m, 2000, 400
    cumP = np.cumsum(pr.transition, axis=1)
    cumZ = np.cumsum(pomdp.Z, axis=1)
    s = np.zeros(n_chains, dtype=int)
    B = np.tile(pomdp.b0, (n_chains, 1))
    forced = np.ones(n_chains, dtype=bool)
    per_chain = np.zeros(n_chains)
    for _ in range(steps):
        a = pol.actions[pol.best_plan(B)]
        a[forced] = int(Action.NONE)
        rep = a == int(Action.PM)
        insp = a == int(Action.IN)
        found = insp & (rng.random(n_chains) < pomdp.detection[s])
        per_chain += np.where(rep | found, pr.c_p[s], 0.0) + np.where(insp, pr.c_i, 0.0)
        clean = insp & ~found
        if clean.any():
            B[clean] = pomdp.inspect(B[clean])[1]
        renew = rep | found
        s[renew], B[renew] = 0, pomdp.b0
        s2 = (rng.random(n_chains)[:, None] > cumP[s]).sum(axis=1)
        fail = s2 == m
        per_chain += np.where(fail, pr.c_c, pr.operating[np.minimum(s2, m - 1)])
        o = (rng.random(n_chains)[:, None] > cumZ[np.minimum(s2, m - 1)]).sum(axis=1)
        nb = (B @ pomdp.Pa[:, :m]) * pomdp.Z[:, o].T
        B = np.where(fail[:, None], pomdp.b0, nb / nb.sum(axis=1, keepdims=True))
        s = np.where(fail, 0, s2)
        forced = fail
    rates = per_chain / steps                       # one long run per chain (renewals inside)
    mean, se = rates.mean(), rates.std() / np.sqrt(n_chains)
    assert grid.lower - 3 * se <= mean <= res.upper + 3 * se


def test_beliefs_start_at_e_new_and_fit_the_budget():
    pomdp = _pomdp()
    pts = collect_beliefs(pomdp, lambda B: np.zeros(len(B), dtype=int), max_points=50)
    assert np.array_equal(pts[0], pomdp.b0) and 1 < len(pts) <= 50
    assert np.allclose(pts.sum(axis=1), 1.0) and np.all(pts >= 0)
