"""Unknown P: estimate the degradation model from maintenance logs, then pay for the estimation error.

The paper notes that P is unknown in practice. Here it is learnt from ``n`` simulated maintenance
cycles logged under a plain time-based field rule (inspect every ``inspect_every`` steps, replace
a defect found; failures are seen; the diagnostics are logged but not acted on). A rule that also
inspects on every diagnostic alarm finds most I and B defects at once and then leaves their failure
rates nearly unidentified (EM drifts to extreme values), so the log of a time-based regime is used.
The diagnostics are the
argmax symbols with the bank's confusion matrix ``Z`` (known from labelled data). EM
(:mod:`cbm_pomdp.observe.estimation`) gives ``P_hat``. Then, for each ``n``:

* the POMDP policy solved under ``P_hat`` is evaluated under the *true* P (Monte Carlo, 95 % CI);
* CBR1 and CBR2 with eta tuned under ``P_hat`` are evaluated exactly under the true P (their rule
  needs no P, only the tuning of eta does);
* references: the POMDP optimum and CBR1*/CBR2* tuned under the true P.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.studies.common import StudyOutput
from analysis.sweeps.figures import plot_lines
from cbm_common import spawn
from cbm_pomdp import (
    CBMProblem,
    MaintenanceCase,
    ObservationModel,
    PosteriorBank,
    default_bank,
    estimate_transition,
    evaluate,
    optimize,
    simulate_histories,
    solve,
)

__all__ = ["run_unknown_p", "unknown_p_study"]

_FREE = {"p_HO": (0, 1), "p_HI": (0, 2), "p_HB": (0, 3), "p_OF": (1, 4), "p_IF": (2, 4), "p_BF": (3, 4)}


def free_entries(problem: CBMProblem) -> dict[str, tuple[int, int]]:
    """The estimated entries, by name: the paper's six rates (``p_HO`` ...), or for any other chain every
    positive off-diagonal entry of a non-failed row (``P[worn][severe]``; the self-loops follow)."""
    if problem.is_paper_layout:
        return dict(_FREE)
    P, names = problem.transition, problem.states
    return {f"P[{names[i]}][{names[j]}]": (i, j) for i in range(problem.n_alive) for j in range(problem.n_states)
            if j != i and P[i, j] > 0}


def _start(problem: CBMProblem) -> CBMProblem | None:
    """EM's start: the paper's default (None), or the chain's zero pattern (what an analyst knows: which
    transitions can happen) with every allowed move of a row equally likely."""
    if problem.is_paper_layout:
        return None
    S = (problem.transition > 0).astype(float)
    return problem.replace(transition=S / S.sum(axis=1, keepdims=True))


def run_unknown_p(
    out_dir: str | Path,
    problem: CBMProblem | None = None,
    bank: PosteriorBank | None = None,
    sizes: Sequence[int] = (30, 100, 300, 1000),
    inspect_every: int = 3,
    cycles: int = 200_000,
    rel_gap: float = 0.01,
    seed: int = 0,
    obs: ObservationModel | None = None,
) -> StudyOutput:
    """Run the study; tables ``unknown_p`` (costs per log size) and ``unknown_p_estimates`` (P_hat).

    ``obs`` is the POMDP's observation model (default: estimated from ``bank``; a confusion-matrix
    config passes its own matrix). The logged diagnostics are the most likely labels, with the bank's
    confusion matrix."""

    true = problem or CBMProblem.paper()
    bnk = bank or default_bank()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    Z = bnk.confusion(normalize=True)
    Z = (Z + 1e-3) / (Z + 1e-3).sum(axis=1, keepdims=True)  # every symbol possible in every state
    seeds = spawn(seed, len(sizes))
    case = MaintenanceCase.from_problem(true, bnk, obs)  # the truth, observed through the bank

    def pomdp(problem: CBMProblem) -> Any:
        """The POMDP optimum for ``problem`` (the truth or an estimate), with the case's observations."""
        return solve(case.with_problem(problem), "pbvi", rel_gap=rel_gap, seed=seed)

    def true_mc(policy: Any) -> pd.Series:
        """The policy's Monte Carlo cost under the true P (common random numbers: the same seed)."""
        return evaluate(case, policy, "mc", cycles=cycles, seed=seed).iloc[0]

    free = free_entries(true)
    ref = pomdp(true)
    ref_mc = true_mc(ref.policy)
    ref_thr = {k: optimize(case, k).evaluation.cost_rate for k in ("cbr1", "cbr2")}
    rows, est_rows = [], []
    for n, ss in zip(sizes, seeds, strict=True):
        hist = simulate_histories(true, Z, int(n), inspect_every=inspect_every, seed=ss)
        em = estimate_transition(hist, Z, start=_start(true))
        p_hat = em.problem(true)
        sol = pomdp(p_hat)
        mc = true_mc(sol.policy)
        with warnings.catch_warnings():
            # a small log can give a nearly degenerate P_hat (a fault that "never fails"); tuning eta on it
            # is then ill-conditioned but still defined, and the tuned policy is evaluated under the true P
            warnings.simplefilter("ignore")
            tuned = {k: optimize(case.with_problem(p_hat), k).policy for k in ("cbr1", "cbr2")}
        thr = dict(zip(tuned, evaluate(case, list(tuned.values()))["cost_rate"], strict=True))
        rows.append({"n_cycles": int(n), "n_steps": hist.n_steps, "em_iter": em.n_iter,
                     "g_pomdp_hat": mc["cost_rate"], "hw_pomdp_hat": mc["cost_rate_half_width"],
                     "g_cbr1_hat": thr["cbr1"], "g_cbr2_hat": thr["cbr2"], "g_pomdp_true": ref_mc["cost_rate"],
                     "hw_pomdp_true": ref_mc["cost_rate_half_width"], "g_cbr1_true": ref_thr["cbr1"],
                     "g_cbr2_true": ref_thr["cbr2"], "g_pomdp_hat_believed": sol.upper})
        est_rows.append({"n_cycles": int(n), **{k: float(em.transition[i, j]) for k, (i, j) in free.items()}})
    est_rows.append({"n_cycles": "true", **{k: float(true.transition[i, j]) for k, (i, j) in free.items()}})
    frame, est = pd.DataFrame(rows), pd.DataFrame(est_rows)
    fig = plot_lines(
        frame, "n_cycles", ["g_pomdp_hat", "g_cbr1_hat", "g_cbr2_hat", "g_pomdp_true"], out / "unknown_p.png",
        labels=["POMDP with estimated P", "CBR1 (eta tuned on estimated P)", "CBR2 (eta tuned on estimated P)",
                "POMDP with the true P"],
        err={"g_pomdp_hat": "hw_pomdp_hat", "g_pomdp_true": "hw_pomdp_true"}, xlabel="maintenance cycles in the log",
        ylabel="cost rate under the true P", title="Learning P from maintenance logs (EM)", logx=True,
    )
    last = frame.iloc[-1]
    first = frame.iloc[0]
    best_thr_first = min(first["g_cbr1_hat"], first["g_cbr2_hat"])
    believed_word = "lower (optimistic)" if first["g_pomdp_hat_believed"] < first["g_pomdp_hat"] else \
        "higher (pessimistic)"
    text = (
        f"P is estimated by EM from n simulated maintenance cycles (inspection every {inspect_every} steps; "
        "failures observed) and the POMDP policy solved under the estimate is evaluated under "
        f"the true P ({cycles} Monte Carlo cycles, 95 % CI). With n = {int(first['n_cycles'])} cycles it costs "
        f"{first['g_pomdp_hat']:.4f} ± {first['hw_pomdp_hat']:.4f} against {best_thr_first:.4f} for the best "
        f"threshold policy tuned on the same estimate; with n = {int(last['n_cycles'])} it costs "
        f"{last['g_pomdp_hat']:.4f} ± {last['hw_pomdp_hat']:.4f}, against {last['g_pomdp_true']:.4f} with the true "
        f"P. `g_pomdp_hat_believed` is what the solver believes under the estimate: with n = {int(first['n_cycles'])} "
        f"it believes {first['g_pomdp_hat_believed']:.4f}, {believed_word} than the {first['g_pomdp_hat']:.4f} its "
        "policy costs under the true P (a fault that never failed in a short log is believed harmless, one that "
        "failed early believed worse than it is), so a P learnt from few cycles must not be trusted for cost "
        "forecasts even where its policy works. The second table lists the estimates."
    )
    return StudyOutput("Unknown P: learning the degradation model from maintenance logs", text,
                       {"unknown_p": frame, "unknown_p_estimates": est.astype({"n_cycles": str})},
                       {"unknown_p": fig},
                       {"pomdp_hat_small": float(first["g_pomdp_hat"]), "pomdp_hat_large": float(last["g_pomdp_hat"]),
                        "pomdp_true": float(last["g_pomdp_true"]), "threshold_hat_small": float(best_thr_first)})


def unknown_p_study(ctx):
    """``cbm reproduce`` extra study (``StudyContext`` -> ``ReportSection``)."""
    quick = ctx.config.name != "default"
    return run_unknown_p(ctx.work_dir, ctx.problem, ctx.bank, sizes=(50, 500) if quick else (30, 100, 300, 1000),
                         cycles=min(int(ctx.config.mc_cycles), 200_000), rel_gap=max(ctx.config.rel_gap, 5e-3),
                         seed=ctx.seed).section()
