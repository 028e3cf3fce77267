"""RenewalHSVI / RenewalSARSOP (``cbm_pomdp.solvers.hsvi_renewal``) against independent truth: RenewalPBVI's
certified interval, the exact cost rate of the returned policy on its reachable-belief graph
(:func:`cbm_pomdp.policies.explain.evaluate_graph`), the grid LP lower bound and the fully observed optimum."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.case import example, load_case
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies import explain as E
from cbm_pomdp.policies.full_info import fi_rate
from cbm_pomdp.solvers.grid_lp import GridLP
from cbm_pomdp.solvers.hsvi_renewal import RenewalHSVI, RenewalSARSOP
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.registry import make_solver

GAP = 1e-3
SOLVERS = [RenewalHSVI, RenewalSARSOP]


@pytest.fixture(scope="module")
def paper():
    pomdp = load_case().pomdp
    return pomdp, RenewalPBVI(rel_gap=GAP, time_limit=30).solve(pomdp)


@pytest.mark.slow
@pytest.mark.parametrize("cls", SOLVERS)
def test_paper_case_certifies_the_gap_inside_pbvis_interval(paper, cls):
    pomdp, ref = paper
    res = cls(rel_gap=GAP, time_limit=30).solve(pomdp)
    assert res.success and res.method == cls().sampling
    assert res.upper - res.lower <= GAP * res.upper
    assert res.value == res.upper == res.extra["cost_rate"]
    assert res.extra["ecc"] / res.extra["ecl"] == pytest.approx(res.upper, rel=1e-12)
    assert max(res.lower, ref.lower) <= min(res.upper, ref.upper) + 1e-12  # both hold the same g*
    assert res.lower >= fi_rate(pomdp.problem)[0] - 1e-12                  # no better than seeing the state
    assert res.extra["n_trials"] > 0 and res.extra["sampling"] == res.method
    # the policy's exact cost rate (its belief graph closes: perfect inspection resets the belief)
    ev = E.evaluate_graph(E.belief_graph(pomdp, res.policy, min_prob=0.0))
    assert ev.exact and ev.n_open == 0
    assert ev.cost_rate == pytest.approx(res.upper, rel=1e-6)


def competing_imperfect() -> MaintenancePOMDP:
    """Two competing wear modes (shipped example) with imperfect inspection and a noisy 3-label sensor."""
    pr = example("competing").problem
    m = pr.n_alive
    det = {s: 0.7 for s in pr.alive[1:]} | {pr.alive[0]: 0.05}
    pr2 = CBMProblem(pr.transition, c_i=pr.c_i, c_p=pr.c_p, c_c=pr.c_c, states=pr.states, operating=pr.operating,
                     detection=det)
    rng = np.random.default_rng(4)
    Z = rng.dirichlet(np.ones(3), size=m) + 0.8 * np.eye(m, 3)
    return MaintenancePOMDP(pr2, ObservationModel(Z / Z.sum(axis=1, keepdims=True), kind="matrix", smoothing=0.0,
                                                  source="test"))


@pytest.mark.slow
@pytest.mark.parametrize("cls", SOLVERS)
def test_general_problem_bounds_bracket_independent_values(cls):
    pomdp = competing_imperfect()
    assert not pomdp.problem.perfect_inspection
    res = cls(rel_gap=GAP, time_limit=30).solve(pomdp)
    ref = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(pomdp)
    assert res.success and ref.success
    assert max(res.lower, ref.lower) <= min(res.upper, ref.upper) + 1e-12
    assert GridLP(8).solve(pomdp).lower <= res.upper + 1e-9
    assert fi_rate(pomdp.problem)[0] <= res.lower + 1e-12
    # the returned policy's cost rate, certified on its belief graph, is the reported upper bound
    ev = E.evaluate_graph(E.belief_graph(pomdp, res.policy, min_prob=0.0))
    assert ev.lower <= res.upper * (1 + 1e-6) and res.lower <= ev.upper * (1 + 1e-9)
    if ev.exact:
        assert ev.cost_rate == pytest.approx(res.upper, rel=1e-6)


@pytest.mark.slow
def test_a_time_limit_keeps_valid_bounds():
    pomdp = competing_imperfect()
    ref = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(pomdp)
    res = RenewalHSVI(rel_gap=0.0, time_limit=0.5).solve(pomdp)
    assert not res.success and res.status.value == "time_limit"
    assert res.lower <= ref.upper + 1e-12 and ref.lower <= res.upper + 1e-12


@pytest.mark.parametrize(("field", "value"), [("sampling", "random"), ("kappa", 0.0), ("kappa", 1.5),
                                              ("kappa", "half"), ("trials", 0), ("rel_gap", -1.0),
                                              ("time_limit", 0.0), ("belief_resolution", 0.0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(InputError, match=field):
        RenewalHSVI(**{field: value})


def test_registry_and_a_discounted_problem():
    assert type(make_solver("hsvi", "maintenance")) is RenewalHSVI
    assert type(make_solver("sarsop", "maintenance")) is RenewalSARSOP
    assert make_solver("sarsop", "maintenance", kappa=0.25).kappa == 0.25
    with pytest.raises(InputError, match="kappa"):
        make_solver("hsvi", "maintenance", kappa=2.0)
    pomdp = load_case().pomdp
    assert solve(pomdp, "hsvi", rel_gap=1e-2, time_limit=10).method == "hsvi"
    disc = MaintenancePOMDP(pomdp.problem.replace(discount=0.9), pomdp.obs)
    with pytest.raises(InputError, match="objective"):
        RenewalHSVI().solve(disc)
