"""The sections, figures and files of the policy report (``cbm report``; :mod:`analysis.reports.policy`
computes what they show).

:func:`report_sections` gives the report's sections (the recommendation first, so that another report,
``cbm reproduce``'s, can embed it), :func:`make_figures` its PNG figures, and :func:`write_policy_report`
the report directory (``report.html``, ``report.md``, ``tables/*.csv|parquet``, ``figures/*.png``,
``summary.json``, ``policy.json``), written beside the target and published in one step. The file
layout and every column are described in ``docs/report.md``.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.output.render import Report, ReportSection, format_value, write_report
from analysis.reports.policy import (
    COST_KINDS,
    POLICY_REPORT,
    PolicyReport,
)
from cbm_common import InputError, atomic_output
from cbm_common.version import package_version

__all__ = ["make_figures", "report_sections", "write_policy_report"]


def _money(x: float) -> str:
    return f"{x:,.2f}"


def _interval(v: Sequence[float], f=_money) -> str:
    return f"[{f(v[0])}, {f(v[1])}]"


def _recommendation_text(r: PolicyReport) -> str:
    rec, p = r.recommendation, r.problem
    unit = "step" if not p.step else f"step ({p.step})"
    lines = [f"- **Recommended policy: {rec['policy']}.** Why: {rec['reason']}."]
    if rec["policy"] == rec["baseline"]:
        lines.append(f"- **The baseline {rec['baseline']} is already optimal** within the certified gap "
                     f"({rec['baseline_cost_per_step']:.4f} per {unit}): keep it; no policy saves measurably more.")
    else:
        lines.append(f"- **Against the baseline {rec['baseline']}** ({rec['baseline_cost_per_step']:.4f} per {unit}), "
                     f"it costs {rec['cost_per_step']:.4f} per step: it saves **{rec['saving_per_step']:.4f} per "
                     f"step** ({rec['saving_pct']:.1f} % of the baseline's cost).")
    lines.append(f"- Over {rec['horizon_steps']} steps: **{_money(rec['saving_horizon'])}** (certified "
                 f"{_interval(rec['saving_horizon_certified'])}; Monte Carlo 95 % CI "
                 f"{_interval(rec['saving_horizon_mc95'])}).")
    if rec["saving_per_year"] is not None:
        lines.append(f"- Per year ({rec['steps_per_year']:.2f} steps of {p.step}, a year of 365.25 days): "
                     f"**{_money(rec['saving_per_year'])}** (certified {_interval(rec['saving_per_year_certified'])}; "
                     f"Monte Carlo 95 % CI {_interval(rec['saving_per_year_mc95'])}).")
    else:
        lines.append(f"- Per year: {rec['per_year_note']}.")
    lo, hi = rec["optimal_cost_bounds"]
    lines.append(f"- **How sure:** the saving per step lies in {_interval(rec['saving_per_step_certified'], _f4)} "
                 f"for certain (the optimal cost is certified in [{lo:.4f}, {hi:.4f}], the heuristics' costs are "
                 f"exact); as a check by simulation, the baseline's exact cost minus the recommended policy's "
                 f"simulated cost gives the 95 % CI {_interval(rec['saving_per_step_mc95'], _f4)} "
                 f"({r.settings['mc_cycles']:,} renewal cycles per policy).")
    if rec.get("mc_note"):
        lines.append(f"- Note: {rec['mc_note']}.")
    if r.no_monitor is not None:
        worth = r.no_monitor.value - r.policies.loc[r.policies["kind"] == "POMDP", "cost_per_step"].iloc[0]
        lines.append(f"- Without the condition monitor, the best any policy can do is {r.no_monitor.value:.4f} per "
                     f"step: used optimally, the monitor is worth {worth:.4f} per step.")
    lines.append("")
    lines.append("Money is in the config's cost units. A saving over a horizon is the saving per step times the "
                 "steps: the long-run average, not the transient of a fleet starting new.")
    return "\n".join(lines)


def _f4(x: float) -> str:
    return f"{x:.4f}"


def _problem_text(r: PolicyReport) -> str:
    from analysis.output.describe import observation_note, problem_line

    p, case = r.problem, r.case
    alarms = [lab for lab, k in zip(case.bank.labels, case.bank.label_states, strict=True) if int(k) != 0]
    lines = [f"- {problem_line(p)}", f"- {observation_note(case)}",
             f"- Non-failed states (every belief, observation and per-state cost ranges over them): "
             f"{', '.join(p.alive)}; failed: {', '.join(p.failed)}.",
             f"- Alarm labels (a label standing for a degraded state; CBR0-2 replace on them): "
             f"{', '.join(alarms) or 'none'}."]
    if case.bank.synthetic:
        lines.append("- The bank is **synthetic**: the CBR and POMDP costs illustrate the method, not real "
                     "diagnostics.")
    return "\n".join(lines)


_POLICIES_TEXT = """\
Every policy on this problem. *cost per step*: exact long-run cost (renewal-reward evaluation of the
absorbing chain, no sampling error); for the POMDP policy the solver's certified upper bound (a
realisable plan's cost), with its lower bound in *certified*. *Monte Carlo*: {cycles:,} simulated
renewal cycles per policy, the same cycles for every policy (common random numbers), mean and 95 % CI.
The breakdown splits the cost per step into inspection, preventive replacement (the C_P of the state
met), corrective replacement and operating cost; exact for the heuristics, Monte Carlo for the POMDP
policy (it has memory). *saving*: the baseline's cost per step minus the policy's. TBR* and TBI* have
their period tau, CBR1* and CBR2* their threshold eta optimised exactly. RTF (run to failure) and the
oracle (sees the true state) are references.
"""

_BOUNDS_TEXT = """\
What brackets the optimal cost per step. The oracle sees the true state: no policy can beat it. The
POMDP optimum is bracketed by the solver's certified lower and upper bounds (the upper bound is the
cost of the plan it returns). "Without the monitor" is the POMDP solved with observations that carry no
information: the best that age and inspections achieve; the difference to the POMDP optimum is what
the monitor is worth. Expected order: oracle <= POMDP lower <= POMDP upper <= best heuristic <=
baseline (when the baseline is a heuristic of this report).
"""

_EXCESS_TEXT = """\
The money per step each heuristic pays beyond the POMDP policy, by what it is spent on: inspections
(C_I x inspections / ECL), preventive replacement (C_P of the state met, per step), corrective
replacement (C_C x failures / ECL){op}. Positive: spent beyond the optimum; negative: saved there and
paid for elsewhere. Heuristics use their exact figures, the POMDP policy its Monte Carlo ones (95 %
half-width of its cost: {hw:.4f}); *excess certified* is the heuristic's exact cost minus the POMDP's
certified upper and lower bound.
"""

_CURVES_TEXT = """\
The exact cost per step against each policy's parameter: the period tau (steps) of TBR and TBI, the
threshold eta of CBR1 and CBR2 (a step function: the cost changes only where eta crosses a posterior
value the monitor gives). Each optimum is marked; the horizontal lines are the POMDP's certified
bounds and the oracle.
"""


def _display_policies(t: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for _, r in t.iterrows():
        pomdp = r["kind"] == "POMDP"
        star = " *" if r["role"] == "optimised" else ""
        rows.append({
            "policy": r["policy"] + star + (" (baseline)" if r["baseline"] else ""),
            "parameter": r["parameter"] or "–",
            "cost per step": _f4(r["cost_per_step"]),
            "certified": f"[{_f4(r['cost_lo'])}, {_f4(r['cost_hi'])}]" if pomdp else "exact",
            "Monte Carlo ± 95 %": f"{_f4(r['mc_cost_rate'])} ± {format_value(r['mc_half_width'], 3)}",
            **{k: format_value(r[f"{k}_per_step"], 4) for k in COST_KINDS},
            "saving": format_value(r["saving_per_step"], 4),
        })
    return pd.DataFrame(rows)


def _recommendation_table(r: PolicyReport) -> pd.DataFrame:
    rec = r.recommendation
    rows = [("recommended policy", rec["policy"]), ("baseline", rec["baseline"]),
            ("cost per step (recommended)", _f4(rec["cost_per_step"])),
            ("cost per step (baseline)", _f4(rec["baseline_cost_per_step"])),
            ("saving per step", _f4(rec["saving_per_step"])),
            ("saving per step, certified", _interval(rec["saving_per_step_certified"], _f4)),
            ("saving per step, Monte Carlo 95 % CI", _interval(rec["saving_per_step_mc95"], _f4)),
            (f"saving over {rec['horizon_steps']} steps", _money(rec["saving_horizon"])),
            ("saving per year", _money(rec["saving_per_year"]) if rec["saving_per_year"] is not None
             else "not available")]
    return pd.DataFrame(rows, columns=["item", "value"])


def report_sections(result: PolicyReport, figures: Mapping[str, Path] | None = None,
                    extra_sections: Sequence[ReportSection] = ()) -> list[ReportSection]:
    """The report's sections: the recommendation, then ``extra_sections`` (for example the optimal
    policy explained), the problem, every policy's cost, the bounds, the excess and the cost curves.

    ``figures`` are the PNGs of :func:`make_figures` (``name -> path``; an embedding report makes them in
    its own scratch directory); without them the sections carry tables only.
    """
    figs = dict(figures or {})
    t = result.policies
    rec_tables = {"recommendation": pd.DataFrame([{k: (json.dumps(v) if isinstance(v, list) else v)
                                                   for k, v in result.recommendation.items()}])}
    secs = [ReportSection("Recommendation", _recommendation_text(result), tables=rec_tables,
                          display={"recommendation": _recommendation_table(result)},
                          captions={"recommendation": "The recommendation in figures (the CSV has every field)"})]
    secs.extend(extra_sections)
    secs.append(ReportSection(
        "The problem", _problem_text(result),
        tables={"states": result.problem_table, "labels": result.observation_table},
        display={"states": _states_view(result.problem_table)},
        captions={"states": "States: role, preventive cost C_P, operating cost per step, corrective cost C_C, "
                            "probability that an inspection reports a defect, and the transition probability to "
                            "each state (→ state)",
                  "labels": "The monitor's labels and the state each stands for"},
    ))
    secs.append(ReportSection(
        "Every policy's cost", _POLICIES_TEXT.format(cycles=result.settings["mc_cycles"]),
        tables={"policies": t}, display={"policies": _display_policies(t)},
        figures={k: figs[k] for k in ("policy_costs",) if k in figs},
        captions={"policies": "Cost per step of every policy, with its breakdown by cost kind",
                  "policy_costs": "Cost per step of every policy: exact (bar), Monte Carlo with 95 % CI (point)"},
    ))
    secs.append(ReportSection("Bounds on the optimal cost", _BOUNDS_TEXT, tables={"bounds": result.bounds},
                              captions={"bounds": "Bounds on the optimal cost per step"}))
    ex = result.excess
    hw = float(t.loc[t["kind"] == "POMDP", "mc_half_width"].iloc[0])
    has_op = "operating" in ex.columns
    secs.append(ReportSection(
        "Where each heuristic loses money",
        _EXCESS_TEXT.format(hw=hw, op=", operating cost (per step run in a costly state)" if has_op else ""),
        tables={"excess": ex}, figures={k: figs[k] for k in ("excess",) if k in figs},
        captions={"excess": "Excess cost per step over the POMDP policy, by cost kind"},
    ))
    cv = result.curves
    secs.append(ReportSection(
        "Cost against each policy parameter", _CURVES_TEXT, tables={"curves": cv},
        display={"curves": _curve_view(cv)},
        figures={k: figs[k] for k in ("cost_vs_tau", "cost_vs_eta") if k in figs},
        captions={"curves": "Exact cost per step against tau (TBR, TBI) and eta (CBR1, CBR2); the distinct "
                            "values of each curve (the CSV has every evaluation)",
                  "cost_vs_tau": "Cost per step against the period tau",
                  "cost_vs_eta": "Cost per step against the threshold eta"},
    ))
    secs.append(ReportSection("Run", "Settings and wall time of every stage of this run.",
                              tables={"timings": result.timings,
                                      "settings": pd.DataFrame([{k: str(v) for k, v in result.settings.items()}])}))
    return secs


def _states_view(states: pd.DataFrame) -> pd.DataFrame:
    """The states table with short headers (the CSV keeps the long ones)."""
    names = {"preventive_cost": "C_P", "operating_cost_per_step": "operating / step", "corrective_cost": "C_C",
             "inspection_reports_defect": "P(inspection reports a defect)"}
    view = states.rename(columns=names)
    return view.rename(columns={c: "→ " + c[len("P(next = "):-1] for c in view.columns if c.startswith("P(next = ")})


def _curve_view(cv: pd.DataFrame, max_rows: int = 15) -> pd.DataFrame:
    parts = []
    for _, g in cv.groupby("policy", sort=False):
        x = "tau" if g["param"].iloc[0] == "tau" else "eta"
        g = g.sort_values(x)
        g = g.loc[g["cost_rate"].diff().abs().fillna(1.0) > 1e-12]
        if len(g) > max_rows:
            keep = np.unique(np.r_[np.linspace(0, len(g) - 1, max_rows - 1).round().astype(int),
                                   int(np.argmin(g["cost_rate"].to_numpy()))])
            g = g.iloc[keep]
        parts.append(pd.DataFrame({"policy": g["policy"], "parameter": x,
                                   "value": [f"{v:g}" for v in g[x]],
                                   "cost per step": [_f4(v) for v in g["cost_rate"]]}))
    return pd.concat(parts, ignore_index=True)


def make_figures(result: PolicyReport, fig_dir: Path) -> dict[str, Path]:
    """The report's figures as PNGs in ``fig_dir``: policy costs, excess, cost against tau and eta."""
    from analysis.output import figures as plots

    fig_dir.mkdir(parents=True, exist_ok=True)
    t = result.policies
    lo, hi = result.recommendation["optimal_cost_bounds"]
    oracle = float(t.loc[t["kind"] == "Oracle", "cost_per_step"].iloc[0])
    lines = {"POMDP upper bound": hi, "POMDP lower bound": lo, "oracle": oracle}
    cv = result.curves
    figs = {}
    costs = pd.DataFrame({"policy": t["policy"], "exact": t["cost_per_step"], "mc": t["mc_cost_rate"],
                          "mc_lo": t["mc_ci95_lo"], "mc_hi": t["mc_ci95_hi"]})
    figs["policy_costs"] = plots.plot_policy_costs(costs, fig_dir / "policy_costs.png",
                                                   bounds={"POMDP lower bound": lo, "oracle": oracle})
    if not result.excess.empty:
        figs["excess"] = plots.plot_excess(result.excess, fig_dir / "excess.png", reference="POMDP policy")
    tau = cv.loc[cv["param"] == "tau"]
    if not tau.empty:
        figs["cost_vs_tau"] = plots.plot_tau_curves(tau, fig_dir / "cost_vs_tau.png", bounds=lines)
    eta = cv.loc[cv["param"] == "eta"]
    if not eta.empty:
        figs["cost_vs_eta"] = plots.plot_eta_curves(eta, fig_dir / "cost_vs_eta.png", bounds=lines)
    return figs


# ---------------------------------------------------------------------- files
def write_policy_report(result: PolicyReport, out: str | os.PathLike, *,
                        extra_sections: Sequence[ReportSection] = (), explain_depth: int = 6,
                        progress: bool = False) -> dict[str, Path]:
    """Write the report directory ``out`` (replaced only when everything was written; a directory that is
    not a previous ``cbm report`` output is refused). Returns ``{relative name: path}``.

    ``explain_depth`` > 0 adds the section "The optimal policy, explained" right after the recommendation
    (:func:`analysis.reports.explain.explain_sections`: the decision table of the beliefs reachable within
    that many steps, the controller, the plain rule with its certified cost distance, the belief-space
    pictures); 0 leaves it out. ``extra_sections`` follow it (:func:`report_sections`).
    """
    from analysis.output.staging import check_output_dir, staged_dir

    if isinstance(explain_depth, bool) or not isinstance(explain_depth, int) or explain_depth < 0:
        raise InputError("explain_depth", explain_depth, "must be an integer >= 0 (0: no explanation)")
    target = check_output_dir(out, POLICY_REPORT)
    with staged_dir(target, "--out", "cbm report") as (tmp, scratch):
        figs = make_figures(result, scratch / "figures")
        if explain_depth > 0:
            from analysis.reports.explain import explain_sections

            if progress:
                print("explaining the optimal policy", file=sys.stderr)
            explained = explain_sections(result.policy, depth=explain_depth, figure_dir=scratch / "figures",
                                         case=result.case)
            extra_sections = (*explained, *extra_sections)
        secs = report_sections(result, figs, extra_sections)
        case = result.case
        meta = {"config": case.name, "observations": case.source.kind, "seed": str(result.settings["seed"]),
                "cbm-pomdp": package_version()}
        files = write_report(Report(f"Maintenance policy report: {case.name}", secs, meta), tmp)
        with atomic_output(tmp / "summary.json") as f:
            f.write_text(json.dumps(result.summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        files["summary.json"] = tmp / "summary.json"
        files["policy.json"] = result.policy.save(tmp / "policy.json")
    files = {k: target / Path(v).relative_to(tmp) for k, v in files.items()}
    if progress:
        print(f"report written to {target / 'report.html'}", file=sys.stderr)
    return files
