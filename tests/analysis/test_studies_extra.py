"""Studies beyond the paper, at --quick-like sizes: shapes, identities and the report extension point."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.reports import ReportSection
from analysis.study_correlation import run_correlation
from analysis.study_unknown_p import run_unknown_p
from cbm_pomdp.bank import synthetic_bank
from cbm_pomdp.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.policies import TBI, TBR

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return synthetic_bank(seed=0)


def test_correlation_study(tmp_path, bank):
    res = run_correlation(tmp_path, PAPER, bank, cycles=20_000, gap=0.05, seed=1)
    frame = res.tables["correlation"]
    assert frame["policy"].tolist() == ["POMDP", "TBR*", "TBI*", "CBR0", "CBR1*", "CBR2*"]
    # time-based policies ignore the observations: both modes give the same exact cost (4.5, 5.6653)
    tb = frame.set_index("policy").loc[["TBR*", "TBI*"]]
    np.testing.assert_allclose(tb["g_iid"], tb["g_persistent"], rtol=0, atol=1e-12)
    assert tb.loc["TBI*", "g_iid"] == pytest.approx(4.5)
    # the i.i.d. Monte Carlo cost of the POMDP policy agrees with the solver's bounds (within its CI)
    p = frame.iloc[0]
    assert p["pomdp_lower"] - 1e-9 <= p["pomdp_upper"]
    assert p["g_iid"] - p["hw_iid"] <= p["pomdp_upper"] + 1e-6
    assert p["g_iid"] + p["hw_iid"] >= p["pomdp_lower"] - 1e-6
    section = res.section()
    assert isinstance(section, ReportSection) and res.figures["correlation"].is_file()


def test_unknown_p_study(tmp_path, bank):
    res = run_unknown_p(tmp_path, PAPER, bank, sizes=(40, 400), cycles=20_000, gap=0.05, seed=2)
    frame, est = res.tables["unknown_p"], res.tables["unknown_p_estimates"]
    assert frame["n_cycles"].tolist() == [40, 400] and len(est) == 3
    # the POMDP policy under the estimated P can never beat the true optimum by more than the MC error
    # plus the solver's gap
    lo = frame["g_pomdp_hat"] + frame["hw_pomdp_hat"]
    assert np.all(lo >= 0.95 * frame["g_pomdp_true"] - frame["hw_pomdp_true"])
    # with 400 cycles the estimate of the onset probabilities is close to the truth
    big = est[est["n_cycles"] == "400"].iloc[0]
    assert abs(big["p_HO"] - 0.1) < 0.04 and abs(big["p_HI"] - 0.1) < 0.04
    assert isinstance(res.section(), ReportSection)


def test_policy_costs_match_exact_reference():
    from analysis._study_common import policy_costs

    g = policy_costs(PAPER, synthetic_bank(seed=0))
    assert g["TBR"] == pytest.approx(evaluate_exact(PAPER, TBR(4)).cost_rate)
    assert g["TBI"] == pytest.approx(evaluate_exact(PAPER, TBI(1)).cost_rate)
