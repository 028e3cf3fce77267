"""The method registry: one table, one way to build a solver, one result shape for every method."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.protocols import Solver
from cbm_pomdp.results import SolveResult
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.registry import METHODS, make_solver, method_names, solver_class

TIGER = Path(__file__).resolve().parents[2] / "data" / "pomdp" / "tiger.95.POMDP"


@pytest.mark.parametrize("method,kind", [(m, k) for m, by_kind in METHODS.items() for k in by_kind])
def test_every_method_is_a_frozen_solver_configuration(method, kind):
    cls = solver_class(method, kind)
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    assert isinstance(cls(), Solver)


def test_unknown_methods_and_settings_are_refused_by_name():
    with pytest.raises(InputError, match="method: unknown method"):
        make_solver("sarsop-x", "maintenance")
    with pytest.raises(InputError, match=r"^resolution: is not a setting of method 'pbvi'"):
        make_solver("pbvi", "maintenance", resolution=10)
    assert make_solver("pbvi", "maintenance", strict=False, resolution=10) == RenewalPBVI()
    with pytest.raises(InputError, match="^rel_gap: must be a number >= 0"):
        make_solver("pbvi", "maintenance", rel_gap=-1)
    with pytest.raises(InputError, match="^model: must be a MaintenancePOMDP or a FinitePOMDP"):
        solve(CBMProblem.paper())
    # every method serves the maintenance POMDP (heuristic search too: RenewalHSVI / RenewalSARSOP); all but the
    # grid lower bound by value iteration, which needs the maintenance structure, serve finite files as well
    assert set(method_names("maintenance")) == set(METHODS)
    assert set(method_names("finite")) == set(METHODS) - {"grid-vi"}
    with pytest.raises(InputError, match="method: unknown method"):
        make_solver("grid-vi", "finite")
    with pytest.raises(InputError, match="^kappa: must be a number in"):
        make_solver("hsvi", "maintenance", kappa=0)


def test_solve_is_make_solver_then_solve():
    pomdp = MaintenancePOMDP.from_bank(CBMProblem.paper(), default_bank())
    a = solve(pomdp, "pbvi", rel_gap=1e-2, time_limit=30)
    b = RenewalPBVI(rel_gap=1e-2, time_limit=30).solve(pomdp)
    assert isinstance(a, SolveResult) and a.success
    assert (a.lower, a.upper, a.n_iter) == (b.lower, b.upper, b.n_iter)  # same seed, same plans
    assert a.rel_gap <= 1e-2 and a.abs_gap == pytest.approx(a.upper - a.lower)


def test_the_same_methods_serve_a_finite_pomdp():
    model = read_pomdp(TIGER)
    pb = solve(model, "pbvi", abs_gap=1e-3, time_limit=30)
    mdp = solve(model, "lp-mdp")
    assert pb.success and mdp.success
    assert pb.lower <= pb.upper <= mdp.upper + 1e-6  # QMDP >= FIB >= the POMDP value


def test_the_public_solve_of_a_case_is_the_registry_on_its_belief_model():
    import cbm_pomdp
    from cbm_pomdp.case import load_case

    case = load_case()
    new = RenewalPBVI(rel_gap=1e-2, time_limit=30).solve(MaintenancePOMDP.from_bank(CBMProblem.paper(), default_bank()))
    via_case = cbm_pomdp.solve(case, "pbvi", rel_gap=1e-2, time_limit=30)
    assert (via_case.lower, via_case.upper, via_case.n_iter) == (new.lower, new.upper, new.n_iter)
    assert case.pomdp is case.pomdp  # bound once


def test_rel_gap_is_nan_without_bounds():
    """A result without bounds is not a closed gap (the sweep recorded rel_gap 0.0 for it)."""
    import math

    from cbm_pomdp.results import Status

    r = SolveResult(Status.ERROR, "failed", None, math.nan)
    assert math.isnan(r.rel_gap) and math.isnan(r.abs_gap) and r.failed and not r.success
    assert SolveResult(Status.OPTIMAL, "", None, 0.0, 0.0, 0.0).rel_gap == 0.0
