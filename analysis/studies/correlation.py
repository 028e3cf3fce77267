"""Observation correlation: the POMDP policy on i.i.d. draws and on defect-persistent draws.

The POMDP treats diagnostic observations as independent given the state. Physically a defect keeps
its position and size for the whole episode, so its posteriors are correlated: an outer-race defect
outside the load zone keeps looking healthy step after step. The bank's defect ids let the evaluator
draw one defect per fault episode and then only that defect's rows (``persistent=True``).

The study solves the POMDP once (on the bank, i.e. with the i.i.d. model), then evaluates the same
policy by Monte Carlo in both modes with common random numbers, next to the threshold policies, whose
exact costs exist in both modes (each threshold policy is re-optimised per mode, the favourable case
for them). The difference ``g_persistent - g_iid`` of the POMDP policy is what the independence
assumption costs; its certified bounds hold for the i.i.d. model only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.studies.common import StudyOutput, policy_costs
from analysis.sweeps.figures import POLICY_COLORS, new_figure, save_png
from cbm_common import InputError
from cbm_pomdp import CBMProblem, MaintenanceCase, PosteriorBank, default_bank, evaluate, solve

__all__ = ["correlation_study", "run_correlation"]


def run_correlation(
    out_dir: str | Path,
    problem: CBMProblem | None = None,
    bank: PosteriorBank | None = None,
    cycles: int = 200_000,
    rel_gap: float = 0.01,
    seed: int = 0,
) -> StudyOutput:
    """Run the study; figures go to ``out_dir``.

    Returns a :class:`StudyOutput` with table ``correlation`` (one row per policy: ``g_iid``,
    ``g_persistent``, their half-widths for Monte Carlo rows, ``method``) and figure ``correlation``.
    """

    prob = problem or CBMProblem.paper()
    bnk = bank or default_bank()
    if not bnk.has_defects:
        raise InputError("--bank", bnk.source, "needs defect ids for defect-persistent draws")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    case = MaintenanceCase.from_problem(prob, bnk)
    res = solve(case, "pbvi", rel_gap=rel_gap, seed=seed)
    rows = []
    mc = {m: evaluate(case, res.policy, "mc", cycles=cycles, seed=seed, persistent=m).iloc[0] for m in (False, True)}
    rows.append({"policy": "POMDP", "method": "mc", "g_iid": mc[False]["cost_rate"],
                 "hw_iid": mc[False]["cost_rate_half_width"], "g_persistent": mc[True]["cost_rate"],
                 "hw_persistent": mc[True]["cost_rate_half_width"],
                 "pomdp_lower": res.lower, "pomdp_upper": res.upper})
    iid, per = policy_costs(prob, bnk, False), policy_costs(prob, bnk, True)
    for k in iid:
        rows.append({"policy": k if k == "CBR0" else f"{k}*", "method": "exact", "g_iid": iid[k], "hw_iid": 0.0,
                     "g_persistent": per[k], "hw_persistent": 0.0, "pomdp_lower": np.nan, "pomdp_upper": np.nan})
    frame = pd.DataFrame(rows)
    frame["change"] = frame["g_persistent"] - frame["g_iid"]
    frame["change_pct"] = 100 * frame["change"] / frame["g_iid"]

    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    x = np.arange(len(frame))
    ax.bar(x - 0.2, frame["g_iid"], 0.4, yerr=frame["hw_iid"], label="i.i.d. draws", color="#6c8ebf")
    ax.bar(x + 0.2, frame["g_persistent"], 0.4, yerr=frame["hw_persistent"], label="defect-persistent draws",
           color="#d6604d")
    ax.axhline(res.lower, color=POLICY_COLORS["POMDP"], ls="--", lw=0.8, label="POMDP lower bound (i.i.d. model)")
    ax.set_xticks(x, frame["policy"])
    ax.set_ylabel("cost rate per step")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title("The same policies on i.i.d. and on defect-persistent observations", fontsize=10)
    fig_path = save_png(fig, out / "correlation.png")

    pomdp = frame.iloc[0]
    best_per = frame.iloc[1:].sort_values("g_persistent").iloc[0]
    still = pomdp["g_persistent"] < best_per["g_persistent"]
    text = (
        f"POMDP policy (solved with the i.i.d. observation model, gap {rel_gap:g}): {pomdp['g_iid']:.4f} ± "
        f"{pomdp['hw_iid']:.4f} on i.i.d. draws, {pomdp['g_persistent']:.4f} ± {pomdp['hw_persistent']:.4f} on "
        f"defect-persistent draws ({pomdp['change_pct']:+.1f} %), {cycles} cycles each, common random numbers. "
        f"The best threshold policy re-optimised for persistent draws is {best_per['policy']} at "
        f"{best_per['g_persistent']:.4f}; the POMDP policy is "
        + ("still cheaper." if still else "**no longer cheaper**: the independence assumption costs more than the "
           "belief filter gains.")
        + f" Bank: {bnk.source}" + (" (**synthetic**, not from the diagnostics model)." if bnk.synthetic else ".")
    )
    findings = {"pomdp_iid": float(pomdp["g_iid"]), "pomdp_persistent": float(pomdp["g_persistent"]),
                "best_threshold_persistent": float(best_per["g_persistent"])}
    return StudyOutput("Observation correlation (i.i.d. vs defect-persistent draws)", text,
                       {"correlation": frame}, {"correlation": fig_path}, findings)


def correlation_study(ctx):
    """``cbm reproduce`` extra study (``StudyContext`` -> ``ReportSection``) on the run's own bank."""
    cycles = min(int(ctx.config.mc_cycles), 200_000)
    return run_correlation(ctx.work_dir, ctx.problem, ctx.bank, cycles=cycles, rel_gap=max(ctx.config.rel_gap, 5e-3),
                           seed=ctx.seed).section()
