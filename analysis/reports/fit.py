"""The report of ``cbm fit``: the estimates with their intervals, and how robust a policy solved on them is.

**Robustness.** The policy an analyst would deploy is solved on the estimate: the best of the
optimisable heuristics (TBR, TBI and, with condition monitoring, CBR1 and CBR2), each at its exact
optimum (:func:`cbm_pomdp.optimize`). Each bootstrap resample ``b`` gives another
plausible model ``P_b`` (and ``Z_b`` when the confusion matrix was fitted). Under it the deployed
policy costs ``g_b`` (exact evaluation) while the best heuristic of the same families solved on
``P_b`` costs ``g*_b``: the regret ``g_b - g*_b >= 0`` is what the estimation error costs if ``P_b``
is the truth. The report gives its distribution (mean, quantiles, ``P(regret > 1 % of g*_b)``) and
the resamples' costs of the deployed policy (the uncertainty of its cost forecast). The costs are
the problem's objective: the long-run cost per step, or the expected discounted cost.

**The POMDP** (:func:`pomdp_robustness`, ``cbm fit --pomdp-draws N``): the POMDP solved on the estimate
(PBVI to a 1 % certified gap) is simulated under each of the first ``N`` resamples (Monte Carlo, 95 %
half-width; its belief filter keeps the estimate, as a deployed policy would) and compared with the
upper bound of the POMDP solved on that resample: each regret is known to within the gap and the
Monte Carlo error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.figures import new_figure, save_png
from analysis.output.render import Report, ReportSection
from cbm_common.progress import progress_bar
from cbm_pomdp import MaintenanceCase, ObservationSource, PosteriorBank, evaluate, optimize, solve
from cbm_pomdp.observe.fit import FitResult

__all__ = ["estimate_tables", "fit_report", "pomdp_robustness", "robustness", "weak_rows"]

#: ``P(regret > REGRET_TOL * own optimum)`` is reported.
REGRET_TOL = 0.01
#: A row whose state is left fewer times than this (expected transitions out of it) is flagged as poorly determined.
FEW_TRANSITIONS = 10.0


def weak_rows(fit: FitResult) -> dict[str, float]:
    """``state -> expected transitions out of it`` for the non-failed states left fewer than
    :data:`FEW_TRANSITIONS` times in the log: their rows (and intervals) rest on little data."""
    p = fit.problem
    out = fit.em.counts[: p.n_alive].sum(axis=1)
    return {p.states[i]: float(x) for i, x in enumerate(out) if x < FEW_TRANSITIONS}


def weak_inspections(fit: FitResult) -> dict[str, float]:
    """``state -> expected inspections in it`` for the working states inspected fewer than
    :data:`FEW_TRANSITIONS` times in the log when the inspection quality is fitted: their false-alarm
    or detection probabilities rest on little data (none without ``fit_detect``)."""
    if not fit.fit_detect:
        return {}
    seen = fit.em.detect_counts.sum(axis=1)
    return {fit.problem.states[i]: float(x) for i, x in enumerate(seen) if x < FEW_TRANSITIONS}


def estimate_tables(fit: FitResult) -> dict[str, pd.DataFrame]:
    """``fit_transition`` (one row per allowed entry of a non-failed row) and, when fitted,
    ``fit_confusion`` (one row per state and label) and ``fit_inspection`` (the false-alarm and detection
    probabilities, one row per non-failed state): estimate, interval, expected count."""
    p = fit.problem
    names, m = p.states, p.n_alive
    allowed = fit.problem.transition > 0
    start = fit.em.transition > 0
    rows = [{"from": names[i], "to": names[j], "estimate": float(fit.transition[i, j]), "lo": float(fit.lo[i, j]),
             "hi": float(fit.hi[i, j]), "expected_count": float(fit.em.counts[i, j])}
            for i in range(m) for j in range(p.n_states) if allowed[i, j] or start[i, j]]
    out = {"fit_transition": pd.DataFrame(rows)}
    if fit.fit_confusion:
        labels = _labels(fit)
        out["fit_confusion"] = pd.DataFrame([
            {"state": names[s], "label": labels[k], "estimate": float(fit.emission[s, k]),
             "lo": float(fit.emission_lo[s, k]), "hi": float(fit.emission_hi[s, k]),
             "expected_count": float(fit.em.emission_counts[s, k])}
            for s in range(m) for k in range(fit.emission.shape[1])])
    if fit.fit_detect:
        dc = fit.em.detect_counts
        out["fit_inspection"] = pd.DataFrame([
            {"state": names[s], "quantity": ("false alarm" if s == 0 else "detection") + f" ({names[s]})",
             "estimate": float(fit.detect[s]), "lo": float(fit.detect_lo[s]), "hi": float(fit.detect_hi[s]),
             "expected_inspections": float(dc[s].sum()), "expected_defect_reports": float(dc[s, 1])}
            for s in range(m)])
    return out


def _labels(fit: FitResult) -> tuple[str, ...]:
    return tuple(fit.labels) if fit.labels else tuple(f"o{k}" for k in range(fit.emission.shape[1]))


def _families(case: MaintenanceCase) -> tuple[str, ...]:
    return ("tbr", "tbi") if case.source.kind == "none" else ("tbr", "tbi", "cbr1", "cbr2")


def _value(row: Any) -> float:
    """The objective of an evaluation row (the cost rate, or the expected discounted cost)."""
    return float(row["value"] if "value" in row else row["cost_rate"])


def _regret_task(args: tuple) -> tuple[float, dict[str, float]]:
    """One resample (a worker's task): the deployed policy's exact cost and each family's optimum."""
    resampled, policy, fams = args
    return (_value(evaluate(resampled, policy).iloc[0]),
            {k: optimize(resampled, k).evaluation.value for k in fams})


def _confusion_case(problem: Any, Z: np.ndarray, case: MaintenanceCase) -> MaintenanceCase:
    """``problem`` observed through the confusion matrix ``Z`` over the case's labels."""
    bank = PosteriorBank.from_confusion(Z, case.bank.labels, problem.alive, case.bank.label_states)
    return MaintenanceCase(problem, ObservationSource("confusion", bank, matrix=Z), case.name)


def robustness(fit: FitResult, case: MaintenanceCase, progress: bool = True,
               workers: int = 1) -> tuple[dict[str, Any], pd.DataFrame]:
    """The deployed policy (best heuristic on the estimate) and its regret under each resample (module
    docstring): ``(summary, frame)`` with one row per resample (``resample, cost, optimum,
    best_policy, regret, relative_regret``). ``workers`` processes share the resamples (exact
    evaluations: the result does not depend on it)."""
    from concurrent.futures import ProcessPoolExecutor

    fams = _families(case)
    estimate = (_confusion_case(fit.problem, fit.emission, case) if fit.fit_confusion
                else case.with_problem(fit.problem))
    opts = {k: optimize(estimate, k) for k in fams}
    best_kind = min(opts, key=lambda k: opts[k].evaluation.value)
    policy = opts[best_kind].policy
    cases = {b: _resample_case(fit, case, b) for b in range(fit.bootstrap)}
    skipped = sum(rc is None for rc in cases.values())  # a chain that never fails from some state: no finite cost
    valid = [b for b, rc in cases.items() if rc is not None]
    tasks = [(cases[b], policy, fams) for b in valid]
    bar = progress_bar(total=len(tasks), enabled=progress, desc="robustness", unit="resample")
    results = []
    try:
        if int(workers) <= 1 or len(tasks) < 2:
            for t in tasks:
                results.append(_regret_task(t))
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=int(workers)) as pool:
                for r in pool.map(_regret_task, tasks, chunksize=max(1, len(tasks) // (4 * int(workers)))):
                    results.append(r)
                    bar.update(1)
    finally:
        bar.close()
    rows = []
    for b, (cost, own) in zip(valid, results, strict=True):
        k_own = min(own, key=own.get)
        opt = own[k_own]
        rows.append({"resample": b, "cost": cost, "optimum": opt, "best_policy": k_own.upper(),
                     "regret": max(cost - opt, 0.0), "relative_regret": max(cost - opt, 0.0) / opt if opt else 0.0})
    frame = pd.DataFrame(rows, columns=["resample", "cost", "optimum", "best_policy", "regret", "relative_regret"])
    summary: dict[str, Any] = {"policy": policy.name, "family": best_kind.upper(),
                               "cost_on_estimate": float(opts[best_kind].evaluation.value),
                               "objective": fit.problem.objective, "resamples": int(len(frame)),
                               "resamples_skipped": skipped}
    if len(frame):
        r = frame["regret"].to_numpy()
        summary.update(
            regret_mean=float(r.mean()), regret_median=float(np.quantile(r, 0.5)),
            regret_q90=float(np.quantile(r, 0.9)), regret_q95=float(np.quantile(r, 0.95)), regret_max=float(r.max()),
            p_regret_over_1pct=float(np.mean(frame["relative_regret"].to_numpy() > REGRET_TOL)),
            cost_lo=float(np.quantile(frame["cost"], (1 - fit.level) / 2)),
            cost_hi=float(np.quantile(frame["cost"], (1 + fit.level) / 2)),
            same_family_share=float(np.mean(frame["best_policy"] == best_kind.upper())))
    return summary, frame


def _resample_case(fit: FitResult, case: MaintenanceCase, b: int) -> MaintenanceCase | None:
    """The case of resample ``b``: its problem, bank and belief model (``None`` if its chain is invalid)."""
    from cbm_common import InputError

    m = fit.problem.n_alive
    P = np.array(fit.boot_transition[b])
    P[:m] /= P[:m].sum(axis=1, keepdims=True)
    extra = {"detection": np.clip(fit.boot_detect[b], 0.0, 1.0)} if fit.fit_detect else {}
    try:
        prob = fit.problem.replace(transition=P, name=f"resample-{b}", **extra)
    except InputError:
        return None
    if fit.fit_confusion:
        return _confusion_case(prob, fit.boot_emission[b], case)
    return case.with_problem(prob)


def pomdp_robustness(fit: FitResult, case: MaintenanceCase, draws: int, gap: float = 0.01, time_limit: float = 30.0,
                     cycles: int = 100_000, seed: int = 0,
                     progress: bool = True) -> tuple[dict[str, Any], pd.DataFrame]:
    """The POMDP policy solved on the estimate (PBVI to ``gap``) and its regret under the first ``draws``
    resamples: its Monte Carlo cost under resample ``b`` (``cycles`` cycles, the same streams for every
    resample) minus the upper bound of the POMDP solved on ``b`` (its own optimum, within ``gap``)."""
    def solved(c: MaintenanceCase):
        return solve(c, "pbvi", rel_gap=gap, time_limit=time_limit, seed=seed)

    estimate = (_confusion_case(fit.problem, fit.emission, case) if fit.fit_confusion
                else case.with_problem(fit.problem))
    sol = solved(estimate)
    rows, skipped = [], 0
    for b in progress_bar(range(min(int(draws), fit.bootstrap)), enabled=progress, desc="POMDP robustness",
                          unit="resample"):
        rc = _resample_case(fit, case, b)
        if rc is None:
            skipped += 1
            continue
        mc = evaluate(rc, sol.policy, "mc", cycles=cycles, seed=seed).iloc[0]
        head = "value" if "value" in mc else "cost_rate"
        cost, hw = float(mc[head]), float(mc[f"{head}_half_width"])
        own = solved(rc)
        rows.append({"resample": b, "cost": cost, "cost_half_width": hw,
                     "optimum_lower": own.lower, "optimum_upper": own.upper, "regret": cost - own.upper,
                     "relative_regret": (cost - own.upper) / own.upper})
    frame = pd.DataFrame(rows, columns=["resample", "cost", "cost_half_width", "optimum_lower", "optimum_upper",
                                        "regret", "relative_regret"])
    summary: dict[str, Any] = {"policy": "POMDP", "cost_on_estimate_lower": float(sol.lower),
                               "cost_on_estimate_upper": float(sol.upper), "gap": gap, "mc_cycles": cycles,
                               "resamples": int(len(frame)), "resamples_skipped": skipped}
    if len(frame):
        r = frame["regret"].to_numpy()
        summary.update(regret_mean=float(r.mean()), regret_q90=float(np.quantile(r, 0.9)), regret_max=float(r.max()),
                       p_regret_over_1pct=float(np.mean(frame["relative_regret"].to_numpy() > REGRET_TOL)))
    return summary, frame


def _plot_regret(frame: pd.DataFrame, path: Path, policy: str) -> Path:
    fig = new_figure(6.4, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    r = frame["relative_regret"].to_numpy() * 100.0
    ax.hist(r, bins=min(30, max(5, len(r) // 5)), color="#6c8ebf", edgecolor="white")
    ax.axvline(REGRET_TOL * 100, color="#d6604d", linestyle="--", label="1 %")
    ax.set_xlabel("regret, % of the resample's own optimum")
    ax.set_ylabel("bootstrap resamples")
    ax.set_title(f"Regret of {policy} under the bootstrap resamples")
    ax.legend()
    return save_png(fig, path)


def fit_report(fit: FitResult, case: MaintenanceCase, figure_dir: Path, robust: tuple[dict, pd.DataFrame] | None,
               config_name: str, pomdp: tuple[dict, pd.DataFrame] | None = None) -> Report:
    """The report: summary, estimates, robustness (``robust`` from :func:`robustness`, ``pomdp`` from
    :func:`pomdp_robustness`, or ``None``)."""
    c = fit.censoring
    pct = f"{fit.level * 100:g} %"
    summary = pd.DataFrame([
        {"quantity": "log", "value": fit.logs},
        {"quantity": "assets", "value": fit.n_assets},
        {"quantity": "cycles", "value": fit.n_cycles},
        {"quantity": "steps", "value": fit.n_steps},
        {"quantity": "cycles ended by a failure (corrective)", "value": c.get("corrective", 0)},
        {"quantity": "cycles ended by a preventive replacement (censored)", "value": c.get("preventive", 0)},
        {"quantity": "  of which after a reported defect", "value": c.get("defect", 0)},
        {"quantity": "cycles still running at the end of the log (censored)", "value": c.get("running", 0)},
        {"quantity": "log-likelihood", "value": f"{fit.log_likelihood:.6f}"},
        {"quantity": "EM starts (best)", "value": f"{fit.starts} (start {fit.em.best_start})"},
        {"quantity": "EM iterations (converged)", "value": f"{fit.em.n_iter} ({fit.em.converged})"},
        {"quantity": "bootstrap resamples of assets", "value": fit.bootstrap},
        {"quantity": "seed", "value": fit.seed},
    ]).astype({"value": str})
    lls = ", ".join(f"{x:.4f}" for x in fit.em.start_log_likelihoods)
    fitted = "".join([" and the confusion matrix" if fit.fit_confusion else "",
                      " and the inspection quality" if fit.fit_detect else ""])
    sections = [ReportSection("Fit", (
        f"EM fitted the transition matrix{fitted} of "
        f"`{config_name}` to the log `{fit.logs}`. Final log-likelihood of each start: {lls}. The intervals are "
        f"{pct} bootstrap percentile intervals over {fit.bootstrap} resamples of the assets "
        "(docs/fitting.md)."), tables={"fit_summary": summary})]
    tables = estimate_tables(fit)
    weak = weak_rows(fit)
    caution = "" if not weak else (" **Poorly determined:** " + ", ".join(
        f"`{s}` (left {x:.1f} times)" for s, x in weak.items()) + f": fewer than {FEW_TRANSITIONS:g} expected "
        "transitions out of the state, so its row rests on little data (an estimate at 0 or 1 may only mean that "
        "the move was never seen); more logs, or inspections that find this state, would pin it down.")
    sections.append(ReportSection("Transition estimates", (
        f"Every allowed transition of a working state: the estimate, its {pct} interval and the expected number of "
        "such transitions in the log (few expected transitions mean a wide interval)." + caution),
        tables={"fit_transition": tables["fit_transition"]}))
    if "fit_confusion" in tables:
        sections.append(ReportSection("Confusion-matrix estimates", (
            f"P(label | state) re-estimated from the expected state occupancy; {pct} intervals."),
            tables={"fit_confusion": tables["fit_confusion"]}))
    if "fit_inspection" in tables:
        rare = weak_inspections(fit)
        sections.append(ReportSection("Inspection-quality estimates", (
            "P(an inspection reports a defect | state): the false-alarm probability of the new state and the "
            f"detection probability of each degraded state, from the expected state at each clean or defect "
            f"inspection outcome; {pct} intervals. Few expected inspections of a state mean a wide interval."
            + ("" if not rare else " **Poorly determined:** " + ", ".join(
                f"`{st}` (inspected {x:.1f} times)" for st, x in rare.items())
               + f": fewer than {FEW_TRANSITIONS:g} expected inspections of the state.")),
            tables={"fit_inspection": tables["fit_inspection"]}))
    if robust is not None:
        s, frame = robust
        if len(frame):
            fig = _plot_regret(frame, figure_dir / "fit_regret.png", s["policy"])
            unit = "(expected discounted total)" if s["objective"] == "discounted" else "per step"
            text = (
                f"The policy solved on the estimate is **{s['policy']}** (the best of "
                f"{', '.join(k.upper() for k in _families(case))} by exact evaluation), expected cost "
                f"{s['cost_on_estimate']:.4f} {unit}. Under the {s['resamples']} bootstrap resamples its cost lies in "
                f"[{s['cost_lo']:.4f}, {s['cost_hi']:.4f}] "
                f"({pct}); its regret against each resample's own best heuristic has mean {s['regret_mean']:.4g}, "
                f"median {s['regret_median']:.4g}, 90 % quantile {s['regret_q90']:.4g}, maximum {s['regret_max']:.4g}; "
                f"P(regret > 1 %) = {s['p_regret_over_1pct']:.3f}. The same family is best in "
                f"{s['same_family_share'] * 100:.0f} % of the resamples.")
            if s["resamples_skipped"]:
                text += (f" Left out: {s['resamples_skipped']} resample(s) whose chain cannot fail from some state "
                         "(no finite cost).")
            stab = pd.DataFrame([{"quantity": k, "value": v} for k, v in s.items()]).astype({"value": str})
            sections.append(ReportSection("Robustness", text, tables={"robustness_summary": stab,
                                                                      "robustness_regret": frame},
                                          figures={"fit_regret": fig},
                                          display={"robustness_regret": frame.head(20)}))
        else:
            sections.append(ReportSection("Robustness", "No bootstrap resamples (`--bootstrap 0`): no regret "
                                          "distribution."))
    if pomdp is not None and len(pomdp[1]):
        s, frame = pomdp
        sections.append(ReportSection("Robustness of the POMDP policy", (
            f"The POMDP solved on the estimate (PBVI, certified gap {s['gap'] * 100:g} %: optimum in "
            f"[{s['cost_on_estimate_lower']:.4f}, {s['cost_on_estimate_upper']:.4f}]) is simulated under "
            f"{s['resamples']} resamples ({s['mc_cycles']} Monte Carlo cycles each, `cost_half_width` the 95 % "
            "half-width) and compared with each resample's own POMDP optimum (its upper bound): each regret is "
            "known to within the gap and the Monte Carlo error, so a slightly negative one is noise. Regret: mean "
            f"{s['regret_mean']:.4g}, 90 % quantile {s['regret_q90']:.4g}, maximum {s['regret_max']:.4g}; "
            f"P(regret > 1 %) = {s['p_regret_over_1pct']:.3f}."),
            tables={"robustness_pomdp": frame}))
    return Report("cbm fit", sections, {"config": config_name, "logs": fit.logs})
