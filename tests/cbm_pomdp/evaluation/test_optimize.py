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


@pytest.mark.slow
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


# ---------------------------------------------------------------------- the general model
def _general_cases():
    from cbm_pomdp.case import example

    pump, comp = example("pump"), example("competing")
    return [(pump.problem, pump.bank), (pump.problem.replace(discount=0.95), pump.bank),
            (comp.problem, comp.bank), (comp.problem.replace(discount=0.9), comp.bank)]


@pytest.mark.slow
@pytest.mark.parametrize("kind,cls", [("tbr", TBR), ("tbi", TBI)])
@pytest.mark.parametrize("case", range(4), ids=["pump", "pump-discounted", "competing", "competing-discounted"])
def test_general_tau_search_equals_brute_force(kind, cls, case):
    problem, _ = _general_cases()[case]
    r = optimize(problem, kind, tau_max=300)
    values = [evaluate_exact(problem, cls(t)).value for t in range(1, 121)]
    assert r.evaluation.value == pytest.approx(min(values), rel=1e-12)
    assert r.value == int(np.argmin(values)) + 1
    assert r.stop_reason.startswith("lower bound")  # the bound holds and ends the search


@pytest.mark.slow
@pytest.mark.parametrize("kind,cls", [("cbr1", CBR1), ("cbr2", CBR2)])
@pytest.mark.parametrize("case", range(4), ids=["pump", "pump-discounted", "competing", "competing-discounted"])
def test_general_eta_search_is_exact(kind, cls, case):
    problem, bank = _general_cases()[case]
    r = optimize(problem, kind, bank)
    grid = np.unique(np.r_[np.linspace(0.01, 1.0, 200), bank.probs.max(axis=1)])
    values = np.array([evaluate_exact(problem, cls(e), bank).value for e in grid])
    assert r.evaluation.value == pytest.approx(values.min(), rel=1e-12)
    for row in r.curve.itertuples():
        ev = evaluate_exact(problem, cls(row.eta), bank)
        got = (row.cost_rate, row.ecl, row.inspections) + ((row.value,) if problem.discount else ())
        want = (ev.cost_rate, ev.ecl, ev.inspections) + ((ev.value,) if problem.discount else ())
        assert got == pytest.approx(want, rel=1e-10, abs=1e-12)


@pytest.mark.slow
def test_discounted_tau_bound_is_below_every_later_tau():
    from cbm_pomdp.evaluation.optimize import _tau_bounds

    problem = _general_cases()[1][0]
    bounds, _ = _tau_bounds(problem)
    lb = [next(bounds) for _ in range(40)]
    for tau in range(1, 41):
        later = min(evaluate_exact(problem, cls(t)).value for cls in (TBR, TBI) for t in range(tau, 60))
        assert lb[tau - 1] <= later * (1 + 1e-12)


class _Bar:
    """A stand-in for the tqdm bar: what was asked of it."""

    made: list[_Bar] = []

    def __init__(self, iterable=None, *, enabled=True, **options):
        self.iterable, self.enabled, self.options, self.updates, self.closed = iterable, enabled, options, 0, False
        _Bar.made.append(self)

    def __iter__(self):
        for x in self.iterable:
            yield x
            self.updates += 1

    def update(self, n=1):
        self.updates += n

    def set_postfix_str(self, *a, **k):
        pass

    def close(self):
        self.closed = True


def test_the_tau_search_counts_its_taus_on_a_bar_when_asked(monkeypatch):
    from cbm_common import progress

    monkeypatch.setattr(progress, "progress_bar", _Bar)
    _Bar.made.clear()
    quiet = optimize(PAPER, "tbr", tau_max=200)
    loud = optimize(PAPER, "tbr", tau_max=200, progress=True)
    assert [b.enabled for b in _Bar.made] == [False, True]  # off unless asked (and then a terminal decides)
    bar = _Bar.made[1]
    assert bar.updates == len(loud.curve) and bar.closed and bar.options["total"] == 200
    assert loud.value == quiet.value and loud.curve.equals(quiet.curve)  # the bar changes nothing
