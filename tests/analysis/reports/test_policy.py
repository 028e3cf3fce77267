"""The policy report's library (:mod:`analysis.reports.policy`) on the pump example.

Checked against independent truth: the baseline's cost and the optimality of the POMDP bound by
exact evaluations of whole families of heuristics (not the report's own optimiser), the per-year
figure from the calendar, the Monte Carlo figures against the exact ones, and the preventive
money of the breakdown by two formulas that must agree.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from analysis.reports.policy import (
    COST_KINDS,
    cost_parts,
    default_horizon,
    policy_report,
    steps_per_year,
)
from cbm_common import InputError
from cbm_pomdp.case import MaintenanceCase, example
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle

CYCLES = 2000


@pytest.fixture(scope="module")
def pump():
    return example("pump")


@pytest.fixture(scope="module")
def report(pump):
    return policy_report(pump, mc_cycles=CYCLES, time_limit=20.0, seed=3, progress=False)


def test_steps_per_year_by_the_calendar():
    week = 365.25 / 7
    assert steps_per_year("1 week") == pytest.approx(week, rel=1e-15)
    assert steps_per_year("2 weeks") == pytest.approx(week / 2, rel=1e-15)
    assert steps_per_year("week") == pytest.approx(week, rel=1e-15)
    assert steps_per_year("1 day") == pytest.approx(365.25, rel=1e-15)
    assert steps_per_year("8 hours") == pytest.approx(3 * 365.25, rel=1e-15)
    assert steps_per_year("1 month") == pytest.approx(12.0, rel=1e-15)
    assert steps_per_year("3 Months") == pytest.approx(4.0, rel=1e-15)
    assert steps_per_year("1 year") == pytest.approx(1.0, rel=1e-15)
    assert steps_per_year("0.5 yr") == pytest.approx(2.0, rel=1e-15)
    for bad in ("", None, "fortnightly", "0 days", "1 parsec", "week 1", "-1 week", "1 week and 2 days"):
        assert steps_per_year(bad) is None, bad
    assert default_horizon("1 week") == 52
    assert default_horizon("1 month") == 12
    assert default_horizon(None) == default_horizon("fortnightly") == 100


@pytest.mark.slow
def test_baseline_is_the_cheaper_time_based_optimum(pump, report):
    p, bank = pump.problem, pump.bank
    best = min(min(evaluate_exact(p, cls(t), bank).cost_rate for t in range(1, 80)) for cls in (TBR, TBI))
    rec = report.recommendation
    assert rec["baseline_cost_per_step"] == pytest.approx(best, rel=1e-12)
    row = report.policies.loc[report.policies["baseline"]]
    assert len(row) == 1 and row["kind"].iloc[0] in ("TBR", "TBI")


def test_saving_is_baseline_minus_recommended(pump, report):
    rec, t = report.recommendation, report.policies
    base = evaluate_exact(pump.problem, TBI(3) if rec["baseline"] == "TBI(tau=3)" else TBR(7), pump.bank)
    assert rec["baseline"] in ("TBI(tau=3)", "TBR(tau=7)")
    chosen = t.loc[t["policy"] == rec["policy"]].iloc[0]
    assert rec["saving_per_step"] == pytest.approx(base.cost_rate - chosen["cost_per_step"], rel=1e-12)
    if rec["kind"] == "POMDP":  # the POMDP's cost is the solver's certified upper bound
        assert chosen["cost_per_step"] == pytest.approx(report.solve.upper, rel=1e-15)
    lo, hi = rec["saving_per_step_certified"]
    assert lo <= rec["saving_per_step"] <= hi
    assert lo == pytest.approx(base.cost_rate - report.solve.upper, rel=1e-12)
    assert hi == pytest.approx(base.cost_rate - report.solve.lower, rel=1e-12)
    mlo, mhi = rec["saving_per_step_mc95"]
    assert mlo == pytest.approx(base.cost_rate - chosen["mc_ci95_hi"], rel=1e-12)
    assert mhi == pytest.approx(base.cost_rate - chosen["mc_ci95_lo"], rel=1e-12)
    # horizon (one year of weeks, rounded) and per year (365.25 / 7 steps)
    assert rec["horizon_steps"] == 52
    assert rec["saving_horizon"] == pytest.approx(52 * rec["saving_per_step"], rel=1e-12)
    assert rec["saving_per_year"] == pytest.approx(rec["saving_per_step"] * 365.25 / 7, rel=1e-12)
    ylo, yhi = rec["saving_per_year_certified"]
    assert ylo <= rec["saving_per_year"] <= yhi


def test_pomdp_bound_beats_every_heuristic(pump, report):
    """Optimality: the certified upper bound <= the exact cost of whole families of heuristics."""
    p, bank = pump.problem, pump.bank
    lower, upper = report.solve.lower, report.solve.upper
    assert lower <= upper
    pols = [CBR0(), *(cls(t) for cls in (TBR, TBI) for t in range(1, 40))]
    pols += [cls(e) for cls in (CBR1, CBR2) for e in np.linspace(0.05, 1.0, 20)]
    costs = [evaluate_exact(p, pol, bank).cost_rate for pol in pols]
    assert upper <= min(costs) + 1e-12
    oracle = evaluate_exact(p, Oracle(), bank).cost_rate
    assert oracle <= lower + 1e-12
    b = report.bounds.set_index("quantity")
    assert b["value"].iloc[0] == pytest.approx(oracle, rel=1e-12)
    # the recommendation: the POMDP, because no heuristic is within the certified gap
    assert min(costs) - lower > upper - lower
    assert report.recommendation["kind"] == "POMDP"
    # the no-monitor optimum is a POMDP policy class too: it cannot beat the monitored optimum's lower bound
    assert report.no_monitor.upper >= lower - 1e-9


def test_monte_carlo_covers_the_exact_costs(report):
    """Every heuristic's Monte Carlo mean lies within 3.5 standard errors (1.8 half-widths) of its exact cost."""
    t = report.policies.loc[report.policies["kind"] != "POMDP"]
    z = (t["mc_cost_rate"] - t["cost_per_step"]).abs() / (t["mc_half_width"] / 1.959964)
    assert (z < 3.5).all(), z.to_dict()
    assert (t["mc_cycles"] == CYCLES).all()
    # the POMDP policy simulated: within 3.5 standard errors of its certified bracket
    pr = report.policies.loc[report.policies["kind"] == "POMDP"].iloc[0]
    gap = max(pr["cost_lo"] - pr["mc_cost_rate"], pr["mc_cost_rate"] - pr["cost_hi"], 0.0)
    assert gap / (pr["mc_half_width"] / 1.959964) < 3.5


def test_breakdown_sums_to_the_cost_and_preventive_money_agrees(pump, report):
    t = report.policies.loc[report.policies["breakdown_from"] == "exact"]
    total = sum(t[f"{k}_per_step"] for k in COST_KINDS)
    np.testing.assert_allclose(total, t["cost_per_step"], rtol=1e-12)
    rtf = t.loc[t["kind"] == "RTF"].iloc[0]
    assert rtf["preventive_per_step"] == pytest.approx(0.0, abs=1e-12) and rtf["inspection_per_step"] == 0
    # with one C_P for every state, C_P x PM / ECL (direct) and the rest of the cycle cost (residual) agree
    p1 = pump.problem.replace(c_p=15.0)
    same = pump.problem.replace(c_p=[15.0, 15.0, 15.0 + 1e-9])
    ev = evaluate_exact(p1, TBI(3), pump.bank)
    direct = cost_parts(p1, ev.inspections, ev.preventive, ev.corrective, ev.ecc, ev.ecl, ev.operating)
    residual = cost_parts(same, ev.inspections, ev.preventive, ev.corrective, ev.ecc, ev.ecl, ev.operating)
    np.testing.assert_allclose(direct, residual, rtol=1e-8)


def test_excess_is_cost_minus_the_pomdp_policy(report):
    t, ex = report.policies, report.excess
    pr = t.loc[t["kind"] == "POMDP"].iloc[0]
    for _, row in ex.iterrows():
        h = t.loc[t["policy"] == row["policy"]].iloc[0]
        assert row["excess"] == pytest.approx(h["cost_per_step"] - pr["mc_cost_rate"], rel=1e-9, abs=1e-12)
        assert row["excess_certified_lo"] == pytest.approx(h["cost_per_step"] - pr["cost_hi"], rel=1e-12)
        parts = sum(row[k] for k in COST_KINDS)
        assert parts == pytest.approx(row["excess"], rel=1e-12, abs=1e-12)
    assert set(ex["policy"]) == set(t.loc[t["role"].isin(["optimised", "no parameter"]), "policy"])


def test_curves_hold_the_optima(report):
    cv, t = report.curves, report.policies
    for kind in ("TBR", "TBI", "CBR1", "CBR2"):
        best = cv.loc[cv["policy"] == kind, "cost_rate"].min()
        assert best == pytest.approx(t.loc[t["kind"] == kind, "cost_per_step"].iloc[0], rel=1e-12)


def test_user_names_everywhere(report):
    assert list(report.problem_table["state"]) == ["new", "worn", "severe", "failed"]
    assert list(report.observation_table["label"]) == ["ok", "warning", "alarm"]
    assert list(report.observation_table["stands_for"]) == ["new", "worn", "severe"]
    assert report.summary["states"] == ["new", "worn", "severe"]


@pytest.mark.slow
def test_explicit_baseline_and_a_saved_policy(pump, report):
    """A baseline spec and a saved policy: no solve; the step length does not matter for the policy."""
    case = MaintenanceCase(pump.problem.replace(step="fortnightly"), pump.source, "pump")
    r = policy_report(case, baseline="tbr:tau=3", policy=report.policy, mc_cycles=CYCLES, progress=False)
    rec = r.recommendation
    assert rec["baseline"] == "TBR(tau=3)"
    base = evaluate_exact(pump.problem, TBR(3), pump.bank).cost_rate
    assert rec["baseline_cost_per_step"] == pytest.approx(base, rel=1e-12)
    assert rec["saving_per_step"] == pytest.approx(base - report.solve.upper, rel=1e-12)
    assert rec["saving_per_year"] is None and "fortnightly" in rec["per_year_note"]
    assert rec["horizon_steps"] == 100
    assert r.solve is None and r.policy is report.policy
    row = r.policies.loc[r.policies["policy"] == "TBR(tau=3)"].iloc[0]
    assert row["kind"] == "TBR" and row["role"] == "baseline" and row["baseline"]
    assert row["cost_per_step"] == pytest.approx(base, rel=1e-12)


def test_bad_inputs_are_refused(pump, report):
    with pytest.raises(InputError, match="baseline"):
        policy_report(pump, baseline="tbr:tau=0", progress=False)
    with pytest.raises(InputError, match="exact cost"):
        policy_report(pump, baseline="pomdp", progress=False)
    with pytest.raises(InputError) as err:
        policy_report(example("competing"), policy=report.policy, mc_cycles=CYCLES, progress=False)
    assert err.value.field == "policy" and "another problem" in str(err.value)
    disc = MaintenanceCase(pump.problem.replace(discount=0.95), pump.source, "pump")
    with pytest.raises(InputError) as err:
        policy_report(disc, progress=False)
    assert err.value.field == "objective.kind"
    for kw in ({"mc_cycles": 1}, {"horizon": 0}, {"time_limit": -1.0}, {"seed": -1}):
        with pytest.raises(InputError):
            policy_report(pump, progress=False, **kw)
    assert math.isfinite(report.recommendation["saving_per_step"])


NO_MONITOR = """
[model]
states = ["new", "worn", "severe", "failed"]
new = "new"
failed = ["failed"]
step = "8 hours"
transition = [[0.92, 0.08, 0.00, 0.00], [0.00, 0.85, 0.12, 0.03], [0.00, 0.00, 0.75, 0.25], [0.0, 0.0, 0.0, 1.0]]

[costs]
inspection = 2.0
preventive = {new = 15.0, worn = 15.0, severe = 25.0}
corrective = 120.0

[observation]
kind = "none"
"""


def test_a_heuristic_within_the_certified_gap_is_recommended(tmp_path):
    """No monitor and perfect inspection: a clean inspection proves the state new, so every policy acts at one
    age and the best of TBR/TBI/RTF is optimal; the solver certifies it and the simpler rule is recommended."""
    from analysis.cli.inputs import load_case

    cfg = tmp_path / "blind.toml"
    cfg.write_text(NO_MONITOR)
    case = load_case(cfg)
    r = policy_report(case, mc_cycles=CYCLES, time_limit=20.0, progress=False)
    p = case.problem
    best = min(min(evaluate_exact(p, cls(t), case.bank).cost_rate for t in range(1, 80)) for cls in (TBR, TBI))
    rec = r.recommendation
    assert rec["kind"] in ("TBR", "TBI") and rec["cost_per_step"] == pytest.approx(best, rel=1e-12)
    lo, hi = rec["optimal_cost_bounds"]
    assert lo <= best + 1e-12 and best - lo <= max(hi - lo, 1e-3 * hi)
    assert rec["saving_per_step_certified"] == [rec["saving_per_step"]] * 2
    assert rec["policy"] == rec["baseline"] and rec["saving_per_step"] == 0.0
    assert rec["steps_per_year"] == pytest.approx(3 * 365.25, rel=1e-15) and rec["horizon_steps"] == 1096
    assert r.no_monitor is None  # the case has no monitor: nothing to compare it with


@pytest.mark.slow
def test_a_saved_bank_policy_is_read_back_for_its_bank(tmp_path):
    """On a bank-driven case the policy's symbols are confidence bins of the bank's labels: its saved
    file is accepted for that case (the labels compared are the posterior columns it reads), and gives
    the same certified cost without a solve; a policy over other labels is refused."""
    from cbm_pomdp.case import load_case
    from cbm_pomdp.observe.belief import MaintenancePOMDP
    from cbm_pomdp.policies.belief_policy import POMDPPolicy

    paper = load_case(None)
    first = policy_report(paper, mc_cycles=CYCLES, time_limit=20.0, progress=False)
    assert first.policy.obs.kind == "bins" and first.policy.obs.labels != paper.bank.labels
    path = first.policy.save(tmp_path / "policy.json")
    again = policy_report(paper, policy=path, mc_cycles=CYCLES, progress=False)
    assert again.solve is None
    assert again.recommendation["cost_per_step"] == pytest.approx(first.recommendation["cost_per_step"], rel=1e-12)
    other = dataclasses.replace(first.policy.obs, label_names=("H", "O", "I", "X"))
    foreign = POMDPPolicy(MaintenancePOMDP(paper.problem, other), first.policy.cost[:, :], first.policy.length,
                          first.policy.actions, first.policy.rate)
    with pytest.raises(InputError) as err:
        policy_report(paper, policy=foreign, mc_cycles=CYCLES, progress=False)
    assert err.value.field == "policy" and "labels" in str(err.value)


def test_a_tie_goes_to_the_simpler_policy_and_is_said():
    """Replacing costs the same before and after failure (C_P = C_C, no operating cost): run-to-failure is
    optimal, and a TBR or TBI with a period beyond any life costs the same to round-off. The exact
    optimiser lands on such a period; the report must name RTF, and say that it is a tie."""
    from analysis.reports.policy import _recommend, best_policy
    from cbm_pomdp.evaluation.optimize import optimize
    from cbm_pomdp.policies.heuristics import RunToFailure

    case = example("pump")
    prob = case.problem.replace(c_p=case.problem.c_c, operating=0.0)
    rtf = evaluate_exact(prob, RunToFailure(), case.bank).cost_rate
    rows = [{"policy": "RTF", "kind": "RTF", "cost_per_step": rtf}]
    for k in ("tbr", "tbi"):
        o = optimize(prob, k, case.bank)
        assert abs(o.evaluation.cost_rate - rtf) <= 1e-12 * rtf and o.value > 100  # the degenerate optimum
        rows.insert(0, {"policy": o.policy.name, "kind": k.upper(), "cost_per_step": o.evaluation.cost_rate})
    rows.append({"policy": "CBR0", "kind": "CBR0", "cost_per_step": rtf * 1.2})
    table = pd.DataFrame(rows)
    best, tied = best_policy(table)
    assert best["policy"] == "RTF" and tied[0] == "RTF" and set(tied) == {"RTF", rows[0]["policy"], rows[1]["policy"]}
    # a genuinely cheaper policy is no tie, even when it is the less simple one
    cheaper = table.assign(cost_per_step=np.where(table["kind"] == "TBI", rtf * (1 - 1e-6), table["cost_per_step"]))
    best, tied = best_policy(cheaper)
    assert best["kind"] == "TBI" and len(tied) == 1
    full = table.assign(mc_ci95_lo=table["cost_per_step"], mc_ci95_hi=table["cost_per_step"])
    full = pd.concat([full, pd.DataFrame([{"policy": "POMDP optimum", "kind": "POMDP", "cost_per_step": rtf,
                                           "mc_ci95_lo": rtf, "mc_ci95_hi": rtf}])], ignore_index=True)
    rec = _recommend(full, rows[0]["policy"], rtf * (1 - 1e-4), rtf, 1e-3, 52, "1 week")
    assert rec["policy"] == "RTF" and "a tie" in rec["reason"] and rec["best_heuristic_tie"][0] == "RTF"


def test_excess_percentages_against_a_free_reference_are_nan():
    from analysis.reports.policy import excess_table

    prob = example("pump").problem.replace(c_p=0.0, operating=0.0)
    ref = {f"mc_{k}": v for k, v in dict(inspections=0.0, preventive=1.0, corrective=0.0, ecc=0.0, ecl=1.0).items()}
    rows = pd.DataFrame([{"policy": "RTF", **{f"exact_{k}": v for k, v in dict(
        inspections=0.0, preventive=0.0, corrective=1.0, ecc=prob.c_c, ecl=20.0).items()}}])
    with np.errstate(all="raise"):
        out = excess_table(prob, rows, ref)
    assert out["excess"].iloc[0] == pytest.approx(prob.c_c / 20.0) and np.isnan(out["excess_pct"].iloc[0])


def test_monte_carlo_cycles_are_cut_only_for_long_lives():
    from analysis.reports.policy import MC_STEP_BUDGET, MIN_MC_CYCLES, mc_cycles_for
    from cbm_pomdp.policies.heuristics import RunToFailure

    for name in ("paper", "pump", "competing"):  # the shipped cases (and reproduce) keep every cycle asked
        case = example(name)
        life = evaluate_exact(case.problem, RunToFailure(), case.bank).ecl
        assert mc_cycles_for(life, 100_000) == (100_000, "")
    # a life of 600,000 steps (closed form: 1/2e-6 + 1/1e-5): 5e7 / 6e5 = 83 cycles, raised to the floor
    n, note = mc_cycles_for(600_000.0, 100_000)
    assert n == MIN_MC_CYCLES and "cut to 100 cycles" in note and "600,000 steps" in note
    n, note = mc_cycles_for(1000.0, 100_000)
    assert n == int(MC_STEP_BUDGET // 1000) and "from the 100,000 asked" in note


@pytest.mark.slow
def test_a_report_on_a_long_life_says_it_cut_the_cycles(pump, monkeypatch):
    import analysis.reports.policy as R

    monkeypatch.setattr(R, "MC_STEP_BUDGET", 500.0)  # the pump's cycles (about 20 steps) count as long now
    res = policy_report(pump, mc_cycles=CYCLES, time_limit=5.0, seed=3, progress=False)
    assert res.settings["mc_cycles_asked"] == CYCLES and res.settings["mc_cycles"] == R.MIN_MC_CYCLES
    assert "Monte Carlo cut to 100 cycles" in res.recommendation["mc_note"]
    assert set(res.policies["mc_cycles"]) == {R.MIN_MC_CYCLES}
