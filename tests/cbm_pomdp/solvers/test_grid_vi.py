"""The grid lower bound by value iteration (``grid-vi``) and the maintenance ``auto`` method, against
independent truth: the full-information optimum (perfect observations make the grid MDP the fully observed
problem), the interior-point LP of the same grid MDP (``grid-lp``), the flat discounted model's fully
observed value, a policy's exact cost, and the paper's case unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.case import example
from cbm_pomdp.finite.grid_bound import mdp_bound
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.full_info import fi_discounted, fi_rate
from cbm_pomdp.solvers.auto import AutoMaintenance
from cbm_pomdp.solvers.discounted import to_finite
from cbm_pomdp.solvers.grid_lp import GridLP
from cbm_pomdp.solvers.grid_vi import GridVI
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.registry import make_solver


def wear_problem(discount: float | None = None, perfect: bool = False) -> CBMProblem:
    """Three alive states, sudden failure from every state, per-state costs, imperfect inspection."""
    P = np.array([[0.93, 0.05, 0.00, 0.02],
                  [0.00, 0.88, 0.09, 0.03],
                  [0.00, 0.00, 0.80, 0.20],
                  [0.00, 0.00, 0.00, 1.00]])
    det = None if perfect else {"new": 0.04, "worn": 0.85, "severe": 0.95}
    return CBMProblem(P, c_i=2.0, c_p={"new": 10.0, "worn": 10.0, "severe": 14.0}, c_c=80.0,
                      states=["new", "worn", "severe", "failed"], operating={"worn": 0.5, "severe": 1.5},
                      detection=det, discount=discount)


def sensor() -> ObservationModel:
    Z = np.array([[0.85, 0.12, 0.03], [0.40, 0.45, 0.15], [0.10, 0.30, 0.60]])
    return ObservationModel(Z, kind="matrix", smoothing=0.0, source="test")


@pytest.mark.parametrize("discount", [None, 0.97])
def test_perfect_observations_give_the_full_information_optimum(discount):
    """Every successor belief is a corner, so the grid MDP at any resolution is the fully observed problem."""
    pr = wear_problem(discount)
    pomdp = MaintenancePOMDP(pr, ObservationModel.perfect(pr.n_alive))
    res = GridVI(rel_gap=1e-6, time_limit=30, max_resolution=6).solve(pomdp)
    truth = fi_rate(pr)[0] if discount is None else fi_discounted(pr)[0]
    assert res.lower == pytest.approx(truth, rel=1e-6)
    assert res.lower <= truth * (1 + 1e-9)                         # a certificate: never above the optimum


def test_average_bound_equals_the_grid_lp_of_the_same_grid():
    """Two methods on one grid MDP: Jacobi-Gauss-Seidel value iteration and the interior-point LP."""
    pomdp = MaintenancePOMDP(wear_problem(), sensor())
    r = 12
    vi = GridVI(rel_gap=1e-6, time_limit=60, max_resolution=r).solve(pomdp)
    assert vi.extra["resolution"] == r
    lp = GridLP(resolution=r).solve(pomdp)
    assert vi.lower == pytest.approx(lp.lower, rel=1e-6)


def test_discounted_bound_meets_the_flat_model():
    """The discounted rows' timing (costs of the coming step weighted like the next decision, the failure's
    corrective cost with its step) agrees with the flat model of ``solvers.discounted``: with perfect
    observations both give the fully observed flat MDP's value at the start."""
    pr = wear_problem(0.95, perfect=False)
    pomdp = MaintenancePOMDP(pr, ObservationModel.perfect(pr.n_alive))
    flat = mdp_bound(to_finite(pomdp))
    res = GridVI(rel_gap=1e-7, time_limit=30, max_resolution=4).solve(pomdp)
    assert res.lower == pytest.approx(float(flat.value), rel=1e-6)


@pytest.mark.parametrize("discount", [None, 0.98])
def test_bounds_bracket_the_optimum_on_a_noisy_sensor(discount):
    """The full-information optimum <= the grid bound <= the certified upper bound of the policy solver, and
    the grid bound rises with the resolution (nested grids: 8 refines 4, 16 refines 8)."""
    pr = wear_problem(discount)
    pomdp = MaintenancePOMDP(pr, sensor())
    coarse = [GridVI(rel_gap=1e-6, time_limit=30, max_resolution=r).solve(pomdp).lower for r in (4, 8, 16)]
    oracle = fi_rate(pr)[0] if discount is None else fi_discounted(pr)[0]
    policy = make_solver("hsvi" if discount else "pbvi", pomdp, rel_gap=1e-3, time_limit=3).solve(pomdp)
    assert oracle <= coarse[0] + 1e-9 and coarse[0] <= coarse[1] + 1e-9 <= coarse[2] + 2e-9
    assert coarse[2] <= policy.upper * (1 + 1e-9)


def test_auto_keeps_the_policy_solver_when_it_certifies():
    """The paper's case certifies in the policy solver: auto returns its bounds and policy unchanged."""
    pomdp = example("paper").pomdp
    ref = RenewalPBVI(rel_gap=1e-3, time_limit=30).solve(pomdp)
    res = AutoMaintenance(rel_gap=1e-3, time_limit=60).solve(pomdp)
    assert res.success and res.method == "auto"
    assert (res.lower, res.upper) == (ref.lower, ref.upper)
    assert [r["role"] for r in res.extra["methods"]] == ["policy"]


@pytest.mark.slow
def test_auto_closes_the_gap_with_the_grid():
    """Where the policy solver's lower bound lags, the grid's lower bound is used and stays below its upper."""
    pomdp = MaintenancePOMDP(wear_problem(), sensor())
    res = AutoMaintenance(rel_gap=1e-4, time_limit=20).solve(pomdp)
    roles = [r["role"] for r in res.extra["methods"]]
    assert roles[0] == "policy" and res.lower <= res.upper
    pb = res.extra["methods"][0]
    assert res.lower >= pb["lower"]
    if len(roles) > 1:
        assert res.lower == max(pb["lower"], res.extra["methods"][1]["lower"])


def test_bad_settings_name_the_field():
    with pytest.raises(InputError, match="max_resolution"):
        GridVI(max_resolution=0)
    with pytest.raises(InputError, match="memory_bytes"):
        GridVI(memory_bytes=-1)
    with pytest.raises(InputError, match="memory_bytes"):
        GridVI(memory_bytes=1000).solve(MaintenancePOMDP(wear_problem(), sensor()))
    with pytest.raises(InputError, match="time_limit"):
        AutoMaintenance(time_limit=0)
