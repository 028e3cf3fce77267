"""The sections, text and summary of the ``cbm reproduce`` report (internal; see :mod:`analysis.studies.reproduce`).

Everything here formats results that the stages computed (:mod:`analysis.studies.reproduce_stages`); the
files are written by :func:`analysis.output.render.write_report`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.render import Report, ReportSection, format_value, write_report
from analysis.reports.policy_sections import report_sections as policy_sections
from analysis.studies.paper import SCHEMA_VERSION, SUMMARY_KIND
from cbm_common import atomic_output
from cbm_common.version import package_version

__all__ = ["report_sections", "summary", "timing_section", "write_outputs"]


def _v(x: Any, d: int = 4) -> str:
    return format_value(x, d)


def _with_paper(x: float, paper: float, d: int = 4) -> str:
    s = _v(x, d)
    return s if not np.isfinite(paper) else f"{s} ({paper:g})"


def table3_display(t3: pd.DataFrame) -> pd.DataFrame:
    """Table 3 as shown: exact and Monte Carlo cost rates side by side, the paper's numbers in brackets."""
    rows = []
    for _, r in t3.iterrows():
        pomdp = r["kind"] == "POMDP"
        src = "mc" if pomdp else "exact"
        rows.append({
            "policy": r["policy"] + (" *" if r["role"] == "optimised" else ""),
            "g exact": _v(r["exact_cost_rate"]) + (" †" if pomdp else ""),
            "g Monte Carlo ± 95 % CI": f"{_v(r['mc_cost_rate'])} ± {_v(r['mc_half_width'], 3)}",
            "g paper": _v(r["paper_cost_rate"], 2),
            "inspections": _with_paper(r[f"{src}_inspections"], r["paper_inspections"], 3),
            "prev. rep.": _with_paper(r[f"{src}_preventive"], r["paper_preventive"], 3),
            "corr. rep.": _with_paper(r[f"{src}_corrective"], r["paper_corrective"], 3),
            "ECC": _with_paper(r[f"{src}_ecc"], r["paper_ecc"], 3),
            "ECL": _with_paper(r[f"{src}_ecl"], r["paper_ecl"], 3),
        })
    return pd.DataFrame(rows)


def _rank_text(t3: pd.DataFrame) -> str:
    paper_rows = t3.loc[np.isfinite(t3["paper_cost_rate"])]
    if len(paper_rows) < 2:
        return ""
    ours = _ranking(paper_rows, "exact_cost_rate")
    theirs = _ranking(paper_rows, "paper_cost_rate")
    verdict = "the same as" if ours == theirs else "different from"
    return (f"Ranking of the paper's five policies at the paper's parameters, cheapest first: "
            f"{ours} here, {theirs} in the paper ({verdict} the paper's order).")


def _ranking(rows: pd.DataFrame, col: str, tol: float = 1e-9) -> str:
    """``"A < B = C < D"``: policies by ``col``, equal costs (within ``tol``) joined by ``=``."""
    r = rows.sort_values([col, "kind"])
    out, prev = [], None
    for kind, v in zip(r["kind"], r[col], strict=True):
        if prev is not None:
            out.append(" = " if abs(v - prev) <= tol * max(1.0, abs(v)) else " < ")
        out.append(str(kind))
        prev = v
    return "".join(out)


def _summary_text(run: Any) -> str:
    t3 = run.tables["table3"]
    b = run.tables["bounds"]
    bank = run.bank
    lines = []
    pomdp = run.report.solve
    grid = run.grid
    heur = t3.loc[t3["role"].isin(["optimised", "no parameter"])]
    best = heur.loc[heur["exact_cost_rate"].idxmin()]
    oracle = float(b.loc[b["quantity"].str.startswith("oracle"), "value"].iloc[0])
    lines.append(f"- Posterior bank of the decision layer: **{bank.source}**, {bank.n} rows"
                 + (" (**synthetic**)" if bank.synthetic else "") + ".")
    healthy = bank.probs[bank.states == 0]
    false_alarm = float(np.mean(np.argmax(healthy, axis=1) > 0)) if len(healthy) else math.nan
    conf_o = bank.confusion(normalize=True)[1]
    missed_o = float(1.0 - conf_o[1])
    as_h = f" ({100 * conf_o[0] / missed_o:.0f} % of those as healthy)" if missed_o > 0 else ""
    lines.append(f"- Diagnostics on that bank: {100 * false_alarm:.1f} % of healthy rows read as a fault (each one "
                 f"makes CBR0 replace a healthy bearing); {100 * missed_o:.1f} % of outer-race rows read as "
                 f"another state{as_h}.")
    lines.append(f"- Best heuristic: **{best['policy']}** at g = {best['exact_cost_rate']:.4f} per step (exact).")
    if pomdp is not None:
        gap = best["exact_cost_rate"] - pomdp.value
        lines.append(
            f"- POMDP optimum: g\\* = **{pomdp.value:.4f}** (bounds [{pomdp.lower:.4f}, {pomdp.upper:.4f}], "
            f"status {pomdp.status.value}); the best heuristic pays {gap:+.4f} per step "
            f"({100 * gap / pomdp.value:+.1f} %) more."
        )
    if grid is not None:
        lines.append(f"- Belief-grid LP lower bound (m = {run.config.grid_resolution}): {grid.lower:.4f} "
                     f"(status {grid.status.value}).")
    lines.append(f"- Oracle (perfect information): {oracle:.4f}, a lower bound on every policy.")
    nodiag = run.no_diagnostics
    if nodiag is not None and pomdp is not None:
        lines.append(f"- Without diagnostics (inspections only, optimal): {nodiag.value:.4f}; the CNN's posteriors, "
                     f"used optimally, are worth {nodiag.value - pomdp.value:.4f} per step.")
    rank = _rank_text(t3)
    if rank:
        lines.append(f"- {rank}")
    return "\n".join(lines)


_TABLE3_TEXT = """\
The paper's Table 3, rebuilt on this run's posterior bank. Rows marked * have their parameter
optimised here (tau by integer search, eta by exact search over the bank's breakpoints); rows at the
paper's own parameter are added where the optimum differs. *exact*: renewal-reward evaluation of the
absorbing Markov chain (no sampling error); *Monte Carlo*: {cycles:,} simulated renewal cycles per
policy with common random numbers, mean ± 95 % half-width (ratio estimator, delta method).
Inspections, preventive and corrective replacements are per cycle; ECC is the expected cycle cost,
ECL the expected cycle length (steps); cost rate g = ECC / ECL. Numbers in brackets are the paper's
(from 100 simulated cycles, so with large sampling error). † the POMDP policy has memory (a belief),
so its "exact" value is the solver's value and its event counts are Monte Carlo estimates. The
paper's percentage column is not reproduced: it does not match its own TBR row
(see `docs/reading-the-report.md`).
"""

_BOUNDS_TEXT = """\
The optimal policy combines the whole history since the last renewal through the belief. Its cost
rate g\\* is computed by Dinkelbach iterations over point-based value iteration (upper bound: the
cost of a realisable plan), and bracketed from below by the belief-grid LP (Freudenthal grid over
{H, O, I, B}, barycentric interpolation; a lower bound because the optimal value is concave). The
grid policy, run as a controller on the same draws, gives a second achievable cost (Monte Carlo).
The oracle sees the true state and is a lower bound on every policy. "No diagnostics" is the optimal
policy that sees the state only through inspections (no CNN): the difference to g\\* is the value of
the diagnostics. Expected order: oracle ≤ grid lower bound ≤ g\\* ≤ every heuristic, and
g\\* ≤ no diagnostics.
"""

_EXCESS_TEXT = """\
Excess cost per step of each heuristic over the POMDP optimum, split by what the money is spent on:
inspection (C_I × inspections / ECL), preventive (C_P × PM / ECL) and corrective replacement
(C_C × CM / ECL). A positive entry is money the heuristic spends on that item beyond the optimum; a
negative one is where it saves compared with the optimum (and pays for it elsewhere). Heuristics use
their exact figures, the POMDP policy its Monte Carlo figures (half-width of its cost rate:
{hw:.4f}).
"""

_CURVES_TEXT = """\
The exact cost rate as a function of each policy's parameter. The eta curves are step functions:
the exact cost changes only where eta crosses a posterior value in the bank. The optimum of each
curve is marked; the horizontal lines are the POMDP optimum and the bounds.
"""

_DIAG_TEXT = """\
Diagnostics of the CNN with MC dropout (K = {k} passes) on the test set and on the held-out set that
forms the decision bank: accuracy of the point estimate (eq. 12), negative log-likelihood, Brier
score, expected calibration error (15 bins) and recall per state.
"""


def report_sections(run: Any) -> list[ReportSection]:
    """The built-in sections of the reproduce report."""
    t3 = run.tables["table3"]
    secs = []
    # the recommendation, as `cbm report` gives it for any problem
    secs.append(policy_sections(run.report)[0])
    secs.append(ReportSection("Summary", _summary_text(run)))
    secs.append(ReportSection(
        "Table 3 rebuilt", _TABLE3_TEXT.format(cycles=run.config.mc_cycles),
        tables={"table3": t3}, display={"table3": table3_display(t3)},
        figures={"policy_costs": run.figures["policy_costs"]},
        captions={"table3": "Maintenance cost rate of every policy (cost per step)",
                  "policy_costs": "Cost rate of every policy: exact (bar), Monte Carlo with 95 % CI (point)"},
    ))
    secs.append(ReportSection("Optimal policy and bounds", _BOUNDS_TEXT, tables={"bounds": run.tables["bounds"]},
                              captions={"bounds": "Bounds on the optimal cost rate"}))
    ex = run.tables["excess"]
    if not ex.empty:
        pomdp_row = t3.loc[t3["kind"] == "POMDP"].iloc[0]
        secs.append(ReportSection(
            "Where each heuristic loses money", _EXCESS_TEXT.format(hw=pomdp_row["mc_half_width"]),
            tables={"excess": ex}, figures={"excess": run.figures["excess"]},
            captions={"excess": "Excess cost per step over the POMDP optimum, by cost kind"},
        ))
    secs.append(ReportSection(
        "Cost against the policy parameters", _CURVES_TEXT,
        tables={"tau_curves": run.tables["tau_curves"], "eta_curves": run.tables["eta_curves"]},
        display={"eta_curves": _thin_curve(run.tables["eta_curves"]),
                 "tau_curves": _tau_view(run.tables["tau_curves"])},
        figures={"cost_vs_tau": run.figures["cost_vs_tau"], "cost_vs_eta": run.figures["cost_vs_eta"]},
        captions={"tau_curves": "Exact cost rate against tau (columns TBR, TBI); the CSV has every evaluation column",
                  "eta_curves": "Cost rate against eta (CBR1, CBR2); one row per step of the curve, "
                                "the full curve is in the CSV",
                  "cost_vs_tau": "Cost rate against the period tau", "cost_vs_eta": "Cost rate against eta"},
    ))
    figs = {k: run.figures[k] for k in ("confusion", "posteriors") if k in run.figures}
    secs.append(ReportSection(
        "Diagnostics", _DIAG_TEXT.format(k=run.config.mc_passes), tables={"diagnostics": run.tables["diagnostics"]},
        figures=figs, captions={"confusion": "Confusion matrix of the test set (the paper's Fig. 6)",
                                "posteriors": "Posterior of every test sample (the paper's Fig. 7)"},
    ))
    return secs


def _tau_view(curves: pd.DataFrame) -> pd.DataFrame:
    """The tau curves side by side: one row per tau, one cost-rate column per policy."""
    wide = curves.pivot(index="tau", columns="policy", values="cost_rate")
    wide = wide[list(curves["policy"].unique())].reset_index()
    wide.columns.name = None
    wide["tau"] = wide["tau"].astype(int)
    return wide


def _thin_curve(curves: pd.DataFrame, max_rows: int = 12) -> pd.DataFrame:
    """A short view of the eta curves for the report: the distinct plateaus, at most ``max_rows`` per policy."""
    parts = []
    for _, g in curves.groupby("policy", sort=False):
        g = g.sort_values("eta")
        change = g["cost_rate"].diff().abs().fillna(1.0) > 1e-12
        g = g.loc[change]
        if len(g) > max_rows:
            keep = np.unique(np.r_[np.linspace(0, len(g) - 1, max_rows - 1).round().astype(int),
                                   int(np.argmin(g["cost_rate"].to_numpy()))])
            g = g.iloc[keep]
        parts.append(g)
    cols = [c for c in ("policy", "eta_lo", "eta_hi", "eta", "cost_rate", "inspections", "preventive", "corrective")
            if c in curves.columns]
    return pd.concat(parts, ignore_index=True)[cols]


def timing_section(timings: pd.DataFrame) -> ReportSection:
    return ReportSection("Run", "Wall time of every stage of this run.", tables={"timings": timings})


def summary(run: Any, timings: pd.DataFrame) -> dict[str, Any]:
    """The JSON summary (``summary.json``)."""

    t3 = run.tables["table3"]
    policies = {}
    for _, r in t3.iterrows():
        policies[r["policy"]] = {
            "kind": r["kind"], "role": r["role"], "exact": _num(r["exact_cost_rate"]),
            "mc": _num(r["mc_cost_rate"]), "mc_ci95": [_num(r["mc_ci95_lo"]), _num(r["mc_ci95_hi"])],
            "paper": _num(r["paper_cost_rate"]),
        }
    out: dict[str, Any] = {
        "kind": SUMMARY_KIND, "schema_version": SCHEMA_VERSION, "version": package_version(),
        "seed": run.seed, "config": run.config.to_dict(), "problem": run.problem.to_dict(),
        "bank": {"source": run.bank.source, "rows": run.bank.n, "synthetic": bool(run.bank.synthetic)},
        "datasets": run.datasets_info, "training": run.training,
        "policies": policies,
        "seconds": _num(float(timings["seconds"].iloc[-1])),
    }
    out["recommendation"] = run.report.summary["recommendation"]
    for key, res in (("pomdp", run.report.solve), ("grid", run.grid), ("no_diagnostics", run.no_diagnostics)):
        if res is not None:
            out[key] = {"status": res.status.value, "value": _num(res.value), "lower": _num(res.lower),
                        "upper": _num(res.upper), "method": res.method, "seconds": _num(res.wall_time_s)}
    return out


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def write_outputs(run: Any, sections: list[ReportSection], summary_obj: dict[str, Any]) -> dict[str, Path]:
    """Write the report, the tables, the figures and ``summary.json`` into ``run.out``."""
    meta = {
        "seed": str(run.seed), "configuration": run.config.name, "bank": run.bank.source,
        "cbm-pomdp": package_version(),
    }
    report = Report("cbm-pomdp: the paper's case study, reproduced", sections, meta)
    files = write_report(report, run.out)
    target = run.out / "summary.json"
    with atomic_output(target) as tmp:
        tmp.write_text(json.dumps(summary_obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    files["summary.json"] = target
    for sub in ("model", "data"):
        for p in sorted((run.out / sub).glob("*")) if (run.out / sub).is_dir() else ():
            files[f"{sub}/{p.name}"] = p
    return files
