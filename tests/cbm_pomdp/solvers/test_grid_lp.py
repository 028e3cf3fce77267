"""The belief-grid lower bound: sanity identities, ordering against every other method, the controller."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies._belief_kernels import belief_init, belief_update
from cbm_pomdp.policies.grid_policy import _grid_act
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR
from cbm_pomdp.results import Status
from cbm_pomdp.solvers.grid_lp import (
    build_grid_mdp,
    check_resolution,
    grid_bound_table,
)
from cbm_pomdp.solvers.info_bounds import full_information, inspection_only
from cbm_pomdp.solvers.pbvi import RenewalPBVI

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return synthetic_bank(seed=0)


@pytest.fixture(scope="module")
def obs(bank):
    return ObservationModel.from_bank(bank)


def best_threshold_cost(problem, bank) -> float:
    pols = [CBR0(), TBR(3), TBR(4), TBI(1), TBI(2)]
    pols += [CBR1(e) for e in (0.4, 0.5, 0.6, 0.7, 0.8, 0.9)] + [CBR2(e) for e in (0.5, 0.6, 0.7, 0.8, 0.9)]
    return min(evaluate_exact(problem, p, bank).cost_rate for p in pols)


def test_perfect_observations_give_the_full_information_optimum():
    for m in (1, 3, 7):
        res = solve(MaintenancePOMDP(PAPER, ObservationModel.perfect()), "grid-lp", resolution=m)
        assert res.success
        assert res.lower == pytest.approx(2.5, abs=1e-9)
        assert res.lower == pytest.approx(full_information(PAPER).upper, abs=1e-9)


def test_uninformative_observations_give_at_most_the_inspection_only_cost():
    best = inspection_only(PAPER).upper  # 4.5: inspect at age 1
    blind = MaintenancePOMDP(PAPER, ObservationModel.uninformative())
    for m in (5, 10):
        assert solve(blind, "grid-lp", resolution=m).lower < best - 1e-3
    # at m = 20 the age-1 belief (0.75, 0.1, 0.1, 0.05) is a grid point: the grid MDP holds the optimum
    assert solve(blind, "grid-lp", resolution=20).lower == pytest.approx(best, abs=1e-9)


def test_bound_increases_under_refinement_and_stays_below_every_policy(bank, obs):
    table = grid_bound_table(PAPER, resolutions=(3, 6, 12), obs=obs, progress=False)
    lb = table["lower_bound"].to_numpy()
    assert list(table["status"]) == ["optimal"] * 3
    assert np.all(np.diff(lb) > 0)  # the Kuhn triangulation at 2m refines the one at m
    assert lb[0] >= full_information(PAPER).upper - 1e-9
    assert lb[-1] <= best_threshold_cost(PAPER, bank)
    pb = RenewalPBVI(rel_gap=1e-3, time_limit=8.0).solve(MaintenancePOMDP(PAPER, obs))
    assert lb[-1] <= pb.upper
    assert (pb.upper - lb[-1]) / pb.upper < 0.01  # a certified gap below 1 % already at m = 12


def random_variant(seed: int):
    rng = np.random.default_rng(seed)
    onset = rng.dirichlet(np.ones(3)) * rng.uniform(0.05, 0.4)
    fail = [rng.uniform(0.1, 0.7) for _ in range(3)]
    c_p = rng.uniform(2, 20)
    problem = CBMProblem.from_rates(onset, fail, c_i=rng.uniform(0.2, 5), c_p=c_p, c_c=c_p * rng.uniform(1.5, 8))
    conf = rng.dirichlet(np.ones(4), size=4) + 2.0 * np.eye(4) * rng.uniform(0, 1)
    conf /= conf.sum(axis=1, keepdims=True)
    bank = synthetic_bank(confusion=conf, n_defects=4, rows_per_defect=10, n_healthy=60, seed=seed)
    return problem, bank


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3))
def test_lower_bound_never_exceeds_upper_bounds_on_random_variants(seed):
    problem, bank = random_variant(seed)
    obs = ObservationModel.from_bank(bank)
    res = solve(MaintenancePOMDP(problem, obs), "grid-lp", resolution=5)
    assert res.success
    assert full_information(problem).upper - 1e-9 <= res.lower
    assert res.lower <= inspection_only(problem, horizon=100).upper + 1e-9
    assert res.lower <= best_threshold_cost(problem, bank) + 1e-9
    pb = RenewalPBVI(rel_gap=1e-2, time_limit=2.0).solve(MaintenancePOMDP(problem, obs))  # any stop: valid upper
    assert res.lower <= pb.upper + 1e-9


def test_controller_kernel_matches_python_and_its_cost_is_achievable(bank, obs):
    res = solve(MaintenancePOMDP(PAPER, obs), "grid-lp", resolution=8)
    pol = res.policy
    probs = bank.probs
    params = pol.mc_kernel(probs).params
    rng = np.random.default_rng(3)
    mem = np.zeros(12)
    for _ in range(30):
        belief_init(mem, params)
        info = pol.initial_info()
        for _ in range(int(rng.integers(1, 12))):
            r = int(rng.integers(len(probs)))
            a_py = pol.action(info, probs[r])
            a_nb = _grid_act(mem, r, params)
            assert int(a_py) == int(a_nb)
            if a_py in (Action.PM, Action.IN_PM):
                break
            revealed = 0 if a_py == Action.IN else -1
            info = pol.update(info, a_py, probs[r], None if revealed < 0 else 0)
            belief_update(mem, int(a_py), r, revealed, params)
            np.testing.assert_allclose(mem[:4], info, atol=1e-12)
    from cbm_pomdp.evaluation.montecarlo import evaluate_mc

    ev = evaluate_mc(PAPER, pol, bank, cycles=60_000, seed=5)
    assert ev.cost_rate_ci95[1] >= res.lower  # an achievable cost cannot beat the lower bound
    assert ev.cost_rate < full_information(PAPER).upper * 1.5  # and it is a sensible policy


def test_grid_mdp_structure(obs):
    gm = build_grid_mdp(MaintenancePOMDP(PAPER, obs), 5)
    mdp = gm.mdp
    np.testing.assert_allclose(np.asarray(mdp.P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert set(np.unique(mdp.tau)) == {0.0, 1.0}
    assert gm.states[-1] == gm.n_points + 1  # R is kept (the root)
    # continue rows preserve the mean belief: sum_j P(j) v_j = sum_o P(o) b'_o = b P (non-failed part)
    none = np.flatnonzero((mdp.row_action == Action.NONE) & (gm.states[mdp.row_state] < gm.n_points))
    pts = np.vstack([gm.grid.points, np.zeros((2, 4))])[gm.states]
    mean = mdp.P[none] @ pts
    b = gm.grid.points[gm.states[mdp.row_state[none]]]
    np.testing.assert_allclose(mean, (b @ PAPER.transition[:4])[:, :4], atol=1e-12)


def test_resolution_refused_up_front_with_its_size():
    with pytest.raises(InputError, match=r"resolution.*GiB"):
        check_resolution(500, 64)
    with pytest.raises(InputError, match="resolution"):
        solve(MaintenancePOMDP(PAPER, ObservationModel.perfect()), "grid-lp", resolution=30, memory_bytes=10**6)
    with pytest.raises(InputError, match="resolution"):
        check_resolution(0, 4)


def test_non_optimal_lp_status_is_reported_not_read(obs):
    res = solve(MaintenancePOMDP(PAPER, obs), "grid-lp", resolution=6, solver_opts={"max_iter": 2})
    assert res.status in (Status.INACCURATE, Status.ERROR, Status.INFEASIBLE)
    assert not res.success and res.policy is None and np.isnan(res.value) and np.isnan(res.lower)
