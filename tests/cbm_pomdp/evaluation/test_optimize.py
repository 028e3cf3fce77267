"""Optimisers: the paper's optima, the tau stopping rule, the exactness of the eta search."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.evaluation.optimize import eta_pieces, optimize
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, synthetic_bank
from cbm_pomdp.policies.heuristics import CBR1, CBR2, TBI, TBR

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank() -> PosteriorBank:
    return synthetic_bank(seed=0)


def test_paper_optima():
    r = optimize(PAPER, "tbr")
    assert r.value == 4 and r.policy == TBR(4)
    assert r.evaluation.cost_rate == pytest.approx(5.6653, abs=1e-4)
    assert optimize(PAPER, "tbi").value == 1
    assert r.to_dict()["params"] == {"tau": 4}


@pytest.mark.parametrize("kind,cls", [("tbr", TBR), ("tbi", TBI)])
@pytest.mark.parametrize(
    "problem",
    [PAPER, PAPER.replace(c_c=400.0), PAPER.replace(c_i=0.3, c_c=30.0), PAPER.replace(c_i=5.0, c_p=25.0, c_c=120.0)],
    ids=["paper", "costly-failure", "cheap-inspection", "costly-pm"],
)
def test_tau_search_equals_brute_force(kind, cls, problem):
    r = optimize(problem, kind, tau_max=200)
    costs = [evaluate_exact(problem, cls(t)).cost_rate for t in range(1, 61)]
    assert r.evaluation.cost_rate == pytest.approx(min(costs), rel=1e-12)
    assert r.value == int(np.argmin(costs)) + 1
    assert r.curve["tau"].tolist() == list(range(1, len(r.curve) + 1))


def test_tau_search_stops_at_tau_max_when_run_to_failure_wins():
    cheap_failure = PAPER.replace(c_p=10.0, c_c=10.5)  # replacing early never pays
    r = optimize(cheap_failure, "tbr", tau_max=30)
    assert "tau_max" in r.stop_reason and r.value == 30


@pytest.mark.parametrize("kind,cls", [("cbr1", CBR1), ("cbr2", CBR2)])
@pytest.mark.parametrize("persistent", [False, True], ids=["iid", "persistent"])
def test_eta_search_is_exact(kind, cls, persistent):
    bank = synthetic_bank(n_defects=4, rows_per_defect=6, n_healthy=30, seed=2)
    r = optimize(PAPER, kind, bank, persistent=persistent)
    lo, hi = r.interval
    assert lo <= r.value <= hi and 0 < r.value <= 1
    # the optimum beats a fine grid and every breakpoint itself
    p_max = np.unique(bank.probs.max(axis=1))
    grid = np.unique(np.r_[np.linspace(0.01, 1.0, 400), p_max, np.minimum(p_max + 1e-9, 1.0)])
    costs = np.array([evaluate_exact(PAPER, cls(e), bank, persistent).cost_rate for e in grid])
    assert r.evaluation.cost_rate <= costs.min() + 1e-12
    assert r.evaluation.cost_rate == pytest.approx(costs.min(), rel=1e-12)
    # piecewise constant: every eta inside the best piece gives the same cost
    for e in np.linspace(lo, hi, 7)[1:-1]:
        assert evaluate_exact(PAPER, cls(e), bank, persistent).cost_rate == pytest.approx(r.evaluation.cost_rate,
                                                                                         rel=1e-12)
    assert r.to_dict()["params"] == {"eta": r.value}
    # the batched closed-form curve equals the general chain on every piece
    for row in r.curve.itertuples():
        ev = evaluate_exact(PAPER, cls(row.eta), bank, persistent)
        assert (row.cost_rate, row.ecl, row.inspections, row.corrective) == pytest.approx(
            (ev.cost_rate, ev.ecl, ev.inspections, ev.corrective), rel=1e-10, abs=1e-12)


def test_eta_pieces_cover_the_unit_interval(bank):
    for kind in ("cbr1", "cbr2"):
        pieces = eta_pieces(kind, bank)
        assert pieces[0][0] == 0.0 and pieces[-1][1] == 1.0
        assert all(a[1] == b[0] for a, b in zip(pieces[:-1], pieces[1:], strict=True))


def test_default_bank_optima_beat_the_paper_thresholds(bank):
    for kind, cls in (("cbr1", CBR1), ("cbr2", CBR2)):
        r = optimize(PAPER, kind, bank)
        assert r.evaluation.cost_rate <= evaluate_exact(PAPER, cls(0.4), bank).cost_rate


def test_bad_kind():
    for bad in ("cbr0", "rtf", "tbr:tau=3"):
        with pytest.raises(InputError, match="policy"):
            optimize(PAPER, bad)
    with pytest.raises(InputError, match="tau_max"):
        optimize(PAPER, "tbr", tau_max=0)
