"""Several policies side by side: the table of `evaluate` and the results of `evaluate_policies`."""

from __future__ import annotations

import pytest

from cbm_common import InputError
from cbm_pomdp.evaluation.compare import evaluate, evaluate_policies
from cbm_pomdp.evaluation.exact import EVALUATION_KEYS, evaluate_exact
from cbm_pomdp.evaluation.montecarlo import evaluate_mc
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.policies.heuristics import CBR0, TBR, Oracle
from cbm_pomdp.results import Status

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return default_bank()


def test_to_dict_and_frame(bank):
    df = evaluate(PAPER, [TBR(4), Oracle()], bank)
    assert list(df.columns) == list(EVALUATION_KEYS)
    assert df["cost_rate"].tolist() == pytest.approx([5.6653, 2.5], abs=1e-4)
    with pytest.raises(InputError, match="method"):
        evaluate(PAPER, [TBR(4)], bank, method="nope")


def test_evaluate_frame_with_mc(bank):
    df = evaluate(PAPER, [TBR(4), Oracle()], bank, method="mc", cycles=50_000, seed=1)
    assert {"cycles", "cost_rate_lo", "cost_rate_hi", "cost_rate_half_width"} <= set(df.columns)
    assert (df["cost_rate_lo"] < df["cost_rate"]).all() and (df["cost_rate"] < df["cost_rate_hi"]).all()
    assert df["cost_rate"].iloc[0] == evaluate_mc(PAPER, TBR(4), bank, cycles=50_000, seed=1).cost_rate


def test_evaluate_policies_are_the_single_evaluations(bank):
    exact = evaluate_policies(PAPER, [TBR(4), CBR0()], bank)
    assert [e.cost_rate for e in exact] == [evaluate_exact(PAPER, p, bank).cost_rate for p in (TBR(4), CBR0())]
    assert all(e.status == Status.OPTIMAL for e in exact)
    mc = evaluate_policies(PAPER, [TBR(4), CBR0()], bank, "mc", cycles=20_000, seed=5)
    assert [e.cost_rate for e in mc] == [evaluate_mc(PAPER, p, bank, cycles=20_000, seed=5).cost_rate
                                         for p in (TBR(4), CBR0())]  # common random numbers, same seed
    assert all(e.status == Status.CONVERGED and e.cost_rate_est.contains(x.cost_rate) for e, x in zip(mc, exact,
                                                                                                   strict=True))


def test_evaluate_policies_on_a_general_problem():
    from cbm_pomdp.case import example

    case = example("pump")
    pols = [TBR(4), CBR0(), Oracle()]
    exact = evaluate_policies(case.problem, pols, case.bank)
    assert [e.cost_rate for e in exact] == [evaluate_exact(case.problem, p, case.bank).cost_rate for p in pols]
    assert exact[2].cost_rate == min(e.cost_rate for e in exact)  # the oracle bounds the others
    # without a bank only the policies that ignore the posterior run (the embedded bank is over H, O, I, B)
    assert evaluate_policies(case.problem, [TBR(4)])[0].cost_rate == exact[0].cost_rate
    with pytest.raises(InputError, match="bank"):
        evaluate_policies(case.problem, [CBR0()])
