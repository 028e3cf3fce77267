"""The way in: one case object, ``solve``, ``evaluate`` (one row per policy) and ``optimize``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cbm_pomdp as cp
from cbm_common import InputError
from cbm_pomdp.evaluation.exact import EVALUATION_KEYS, evaluate_exact
from cbm_pomdp.evaluation.montecarlo import evaluate_mc
from cbm_pomdp.evaluation.optimize import optimize as optimize_problem
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.policies.heuristics import CBR0, CBR1, TBR, Oracle
from cbm_pomdp.solvers.pbvi import RenewalPBVI

PAPER = CBMProblem.paper()
TIGER = Path(__file__).resolve().parents[1] / "data" / "pomdp" / "tiger.95.POMDP"


@pytest.fixture(scope="module")
def case():
    return cp.load_case()


def test_a_case_binds_its_bank_and_belief_model_once(case):
    assert case.pomdp is case.pomdp  # built on first use, then kept
    assert case.bank is case.source.bank and case.bank.bind(case.problem) is case.bank  # already bound
    ref = MaintenancePOMDP.from_bank(PAPER, default_bank())
    np.testing.assert_array_equal(case.pomdp.Z, ref.Z)
    other = case.with_observation(smoothing=0.0)
    assert other.bank is case.bank and other.pomdp is not case.pomdp
    assert not np.array_equal(other.pomdp.Z, case.pomdp.Z)  # the unsmoothed estimate has zeros
    pump = cp.example("pump")
    with pytest.raises(InputError, match="^case.source: the observations must be over the problem's states"):
        cp.MaintenanceCase(PAPER, pump.source)


def test_evaluate_table_is_the_single_evaluations(case):
    df = cp.evaluate(case, [TBR(4), "oracle"])
    assert list(df.columns) == list(EVALUATION_KEYS)
    assert df["cost_rate"].tolist() == pytest.approx([5.6653, 2.5], abs=1e-4)  # the paper's Table 3
    assert df["cost_rate"].iloc[0] == evaluate_exact(PAPER, TBR(4), default_bank()).cost_rate
    assert df["policy"].tolist() == ["TBR(tau=4)", "Oracle"]
    one = cp.evaluate(case, "cbr1:eta=0.4")
    assert len(one) == 1 and one["cost_rate"].iloc[0] == evaluate_exact(PAPER, CBR1(0.4), default_bank()).cost_rate
    assert len(cp.evaluate(case)) == 7  # the default set: the paper's Table 3 policies and bounds


def test_evaluate_mc_uses_common_random_numbers(case):
    df = cp.evaluate(case, [TBR(4), CBR0()], method="mc", cycles=20_000, seed=5)
    assert {"cycles", "cost_rate_lo", "cost_rate_hi", "cost_rate_half_width"} <= set(df.columns)
    assert (df["cost_rate_lo"] < df["cost_rate"]).all() and (df["cost_rate"] < df["cost_rate_hi"]).all()
    single = [evaluate_mc(PAPER, p, default_bank(), cycles=20_000, seed=5).cost_rate for p in (TBR(4), CBR0())]
    assert df["cost_rate"].tolist() == single  # the same seed, the same cycles for every policy
    exact = cp.evaluate(case, [TBR(4), CBR0()])["cost_rate"]
    assert ((df["cost_rate_lo"] <= exact) & (exact <= df["cost_rate_hi"])).all()


def test_evaluate_settings_are_checked_by_name(case):
    with pytest.raises(InputError, match="^method: must be one of exact, mc"):
        cp.evaluate(case, [TBR(4)], method="nope")
    with pytest.raises(InputError, match="^cycles: is not a setting of method 'exact' of evaluate"):
        cp.evaluate(case, [TBR(4)], cycles=10)
    with pytest.raises(InputError, match="^cycle, sed: are not settings of method 'mc'"):
        cp.evaluate(case, [TBR(4)], method="mc", cycle=10, sed=1)
    with pytest.raises(InputError, match="^case: must be a MaintenanceCase"):
        cp.evaluate(PAPER, [TBR(4)])


def test_evaluate_on_a_general_problem():
    pump = cp.example("pump")
    pols = [TBR(4), CBR0(), Oracle()]
    df = cp.evaluate(pump, pols)
    assert df["cost_rate"].tolist() == [evaluate_exact(pump.problem, p, pump.bank).cost_rate for p in pols]
    assert df["cost_rate"].iloc[2] == df["cost_rate"].min()  # the oracle bounds the others
    # a problem whose states the embedded bank does not cover needs its own bank for diagnostic policies
    with pytest.raises(InputError, match="bank"):
        cp.MaintenanceCase.from_problem(pump.problem)


def test_optimize_is_the_exact_search_on_the_case(case):
    res = cp.optimize(case, "cbr1")
    ref = optimize_problem(PAPER, "cbr1", default_bank())
    assert (res.value, res.evaluation.cost_rate) == (ref.value, ref.evaluation.cost_rate)
    assert cp.optimize(case, "tbr", tau_max=50).value == optimize_problem(PAPER, "tbr", tau_max=50).value
    with pytest.raises(InputError, match="^family: cannot optimise"):
        cp.optimize(case, "rtf")
    with pytest.raises(InputError, match="^tau: is not a setting of optimize"):
        cp.optimize(case, "tbr", tau=3)


def test_solve_takes_a_case_a_belief_model_and_a_pomdp_file(case):
    a = cp.solve(case, "pbvi", rel_gap=1e-2, time_limit=30)
    b = RenewalPBVI(rel_gap=1e-2, time_limit=30).solve(MaintenancePOMDP.from_bank(PAPER, default_bank()))
    assert (a.lower, a.upper, a.n_iter) == (b.lower, b.upper, b.n_iter)
    assert cp.solve(case.pomdp, "pbvi", rel_gap=1e-2, time_limit=30).upper == a.upper
    tiger = cp.solve(read_pomdp(TIGER), abs_gap=1e-3, time_limit=30)
    assert tiger.success and tiger.lower <= 19.37137 + 1e-5 and tiger.upper >= 19.37137 - 1e-5  # V*(b0)


def test_solve_refuses_unknown_settings_in_one_line(case):
    with pytest.raises(InputError, match=r"^rel_gapp, tol: are not settings of method 'pbvi' \(maintenance model\) "
                                         r"\(its settings: .*rel_gap.*\)"):
        cp.solve(case, "pbvi", rel_gapp=1e-3, tol=1)
    with pytest.raises(InputError, match="^rel_gap: must be a number >= 0"):
        cp.solve(case, "pbvi", rel_gap=-1.0)
    with pytest.raises(InputError, match="^model: must be a MaintenancePOMDP or a FinitePOMDP"):
        cp.solve(PAPER)
    assert cp.solver_settings("pbvi", case)["rel_gap"] == RenewalPBVI().rel_gap
    assert "abs_gap" in cp.solver_settings("pbvi", "finite")
