"""The policy-comparison report for any maintenance problem (``cbm report``).

:func:`policy_report` takes a case (a problem and its observations, :func:`analysis.cli.inputs.load_case`)
and computes what an analyst hands a manager:

* every heuristic at its exact optimum (TBR*, TBI* over the period tau; CBR0; CBR1*, CBR2* over the
  threshold eta; :func:`cbm_pomdp.optimize`, cost curves kept), run-to-failure and the oracle as
  references, each evaluated exactly and by Monte Carlo (:func:`cbm_pomdp.evaluate`, ``"exact"`` and
  ``"mc"``: 95 % CI, common random numbers);
* the POMDP optimum with certified lower and upper bounds (:func:`cbm_pomdp.solve`, as ``cbm solve``),
  or a saved policy, and its Monte Carlo cost;
* the optimum without the condition monitor (the same POMDP with uninformative observations: what
  age and inspections alone achieve), so the monitor's worth per step;
* the recommendation: the POMDP optimum, unless a heuristic is certified within the solver's gap of
  it (then the simpler heuristic), with the saving against a baseline (the stated current practice,
  default: the cheaper of TBR* and TBI*) per step, over a horizon and per year when the config states
  its step length, each with its certified interval and its Monte Carlo CI.

Money is in the config's cost units; "per step" is the long-run average cost per step (the renewal
reward rate ``g = ECC / ECL``). A saving over ``N`` steps is ``N`` times the saving per step: the
long-run figure, not the transient of one fleet starting new. The year is 365.25 days (a week step:
365.25 / 7 = 52.18 steps per year; a month is a twelfth of that year).

:mod:`analysis.reports.policy_sections` turns the result into the report's sections, figures and
files (:func:`~analysis.reports.policy_sections.write_policy_report`); the file layout and every column
are described in ``docs/report.md``.

Discounted problems are refused: the recommendation and the savings are long-run cost rates, and the
saved belief policy is the average-cost one (use ``cbm evaluate`` and ``cbm solve`` for ``V``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from analysis.output.staging import OutputKind
from cbm_common import InputError, spawn
from cbm_common.version import package_version

if TYPE_CHECKING:
    from cbm_pomdp import MaintenanceCase

__all__ = [
    "POLICY_REPORT",
    "PolicyReport",
    "REPORT_KIND",
    "baseline_policy",
    "best_policy",
    "cost_parts",
    "default_horizon",
    "excess_table",
    "mc_cycles_for",
    "policy_report",
    "steps_per_year",
]

#: ``summary.json``'s ``kind``: how a later run recognises a directory it may replace.
REPORT_KIND = "cbm-pomdp policy report"
#: The report directory of ``cbm report``.
POLICY_REPORT = OutputKind("cbm report output", REPORT_KIND)
SCHEMA_VERSION = 1
#: Days in a year (Julian year): the convention of every per-year figure.
DAYS_PER_YEAR = 365.25
#: The cost kinds of the breakdown, in display order.
COST_KINDS = ("inspection", "preventive", "corrective", "operating")

_UNIT_DAYS = {
    "second": 1 / 86400, "minute": 1 / 1440, "hour": 1 / 24, "day": 1.0, "week": 7.0,
    "month": DAYS_PER_YEAR / 12, "year": DAYS_PER_YEAR,
}
_UNIT_ALIASES = {"s": "second", "sec": "second", "min": "minute", "h": "hour", "hr": "hour", "d": "day",
                 "wk": "week", "w": "week", "mo": "month", "y": "year", "yr": "year", "a": "year"}
_STEP = re.compile(r"^\s*(?:(\d+(?:\.\d*)?|\.\d+)\s*)?([A-Za-z]+)\s*$")


def steps_per_year(step: str | None) -> float | None:
    """Steps in a year (365.25 days) for a step length such as ``"1 week"``, ``"2 weeks"``, ``"8 hours"``,
    ``"1 month"`` (a twelfth of a year), ``"day"``; ``None`` when ``step`` is missing or not understood."""
    if not step or not isinstance(step, str):
        return None
    hit = _STEP.match(step)
    if hit is None:
        return None
    count = float(hit.group(1)) if hit.group(1) else 1.0
    word = hit.group(2).lower()
    unit = _UNIT_ALIASES.get(word, word[:-1] if word.endswith("s") and word[:-1] in _UNIT_DAYS else word)
    if unit not in _UNIT_DAYS or not count > 0:
        return None
    return DAYS_PER_YEAR / (count * _UNIT_DAYS[unit])


def default_horizon(step: str | None) -> int:
    """One year of steps (rounded; 52 for a week step) when the step length is known, else 100 steps."""
    per_year = steps_per_year(step)
    return 100 if per_year is None else max(1, int(round(per_year)))


# ---------------------------------------------------------------------- cost breakdown
def cost_parts(problem: Any, inspections: float, preventive: float, corrective: float, ecc: float, ecl: float,
               operating: float = 0.0) -> np.ndarray:
    """Money per step by kind, ``[inspection, preventive, corrective]`` (plus ``operating`` when the
    problem has operating costs), from the per-cycle figures of an evaluation.

    Inspection ``C_I x inspections / ECL``, corrective ``C_C x CM / ECL``, operating ``OP / ECL``;
    preventive ``C_P x PM / ECL`` when every state's C_P is the same, else the rest of the cycle cost
    ``(ECC - C_I x inspections - C_C x CM - OP) / ECL`` (the C_P of the state each replacement met).
    """
    cp = np.asarray(problem.c_p, dtype=float)
    has_op = bool(np.any(np.asarray(problem.operating) != 0))
    if np.all(cp == cp[0]):
        prev = cp[0] * preventive
    else:
        prev = ecc - problem.c_i * inspections - problem.c_c * corrective - (operating if has_op else 0.0)
    parts = [problem.c_i * inspections, prev, problem.c_c * corrective] + ([operating] if has_op else [])
    return np.array(parts) / ecl


def excess_table(problem: Any, rows: pd.DataFrame, reference: Mapping[str, Any], prefix: str = "exact",
                 ref_prefix: str = "mc") -> pd.DataFrame:
    """Excess cost per step of each row over ``reference``, split by cost kind (:func:`cost_parts`).

    ``rows`` and ``reference`` hold ``{prefix}_inspections``, ``_preventive``, ``_corrective``, ``_ecc``,
    ``_ecl`` (and ``_operating``) per cycle. Columns: ``policy``, one per cost kind, ``excess`` (their
    sum: the money per step the policy pays beyond the reference) and ``excess_pct`` (of the
    reference's cost per step; NaN when the reference costs nothing per step, as with ``preventive = 0``).
    """
    has_op = bool(np.any(np.asarray(problem.operating) != 0))
    kinds = list(COST_KINDS if has_op else COST_KINDS[:3])

    def parts(row: Mapping[str, Any], pre: str) -> np.ndarray:
        return cost_parts(problem, row[f"{pre}_inspections"], row[f"{pre}_preventive"], row[f"{pre}_corrective"],
                          row[f"{pre}_ecc"], row[f"{pre}_ecl"], row.get(f"{pre}_operating", 0.0))

    base = parts(reference, ref_prefix)
    out = []
    for _, row in rows.iterrows():
        d = parts(row, prefix) - base
        rec: dict[str, Any] = {"policy": row["policy"]}
        rec.update({k: d[j] for j, k in enumerate(kinds)})
        rec["excess"] = float(d.sum())
        total = float(base.sum())  # nothing to compare against when the reference costs nothing
        rec["excess_pct"] = 100.0 * float(d.sum()) / total if total > 0 else math.nan
        out.append(rec)
    return pd.DataFrame(out, columns=["policy", *kinds, "excess", "excess_pct"])


# ---------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class PolicyReport:
    """The outcome of :func:`policy_report` (the columns are described in ``docs/report.md``).

    Attributes
    ----------
    case:
        The problem and its observations.
    policies:
        One row per policy: exact (or certified) cost per step, Monte Carlo cost with its 95 % CI,
        the cost per step by kind, the events per cycle, the saving against the baseline.
    bounds:
        What brackets the optimal cost per step: oracle, POMDP lower and upper bound, its Monte Carlo
        cost, the optimum without the monitor, the best heuristic, the baseline.
    excess:
        Where each heuristic loses money: its excess cost per step over the POMDP policy, by kind.
    curves:
        The exact cost against each policy parameter (tau of TBR/TBI, eta of CBR1/CBR2).
    problem_table, observation_table:
        The problem's states (role, C_P, operating cost, detection) and labels (the state each stands
        for, the vendor's confusion matrix if any).
    recommendation:
        The recommended policy, why, and the savings with their intervals (``docs/report.md``).
    policy:
        The POMDP policy (solved, or read from ``--policy-file``); written as ``policy.json``.
    solve:
        The solver's :class:`~cbm_pomdp.results.SolveResult` (``None`` for a policy file).
    no_monitor:
        The solve without the monitor (``None`` when the case has no monitor).
    summary:
        The content of ``summary.json``.
    timings:
        Wall time of every stage (s).
    settings:
        The settings of the run (solver, limits, Monte Carlo cycles, seed, horizon, policy file).
    optimised:
        ``family -> OptimizeResult`` of TBR, TBI (tau) and CBR1, CBR2 (eta), with their cost curves.
    """

    case: MaintenanceCase
    policies: pd.DataFrame
    bounds: pd.DataFrame
    excess: pd.DataFrame
    curves: pd.DataFrame
    problem_table: pd.DataFrame
    observation_table: pd.DataFrame
    recommendation: Mapping[str, Any]
    policy: Any
    solve: Any
    no_monitor: Any
    summary: Mapping[str, Any]
    timings: pd.DataFrame
    settings: Mapping[str, Any] = field(default_factory=dict)
    optimised: Mapping[str, Any] = field(default_factory=dict)

    @property
    def problem(self) -> Any:
        return self.case.problem


# ---------------------------------------------------------------------- computation
_MC_FIELDS = ("cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective", "operating")
#: The columns of :attr:`PolicyReport.policies`, in order (``docs/report.md``).
POLICY_COLUMNS = (
    ["policy", "kind", "role", "baseline", "parameter", "cost_per_step", "cost_lo", "cost_hi", "saving_per_step",
     "mc_cost_rate", "mc_ci95_lo", "mc_ci95_hi", "mc_half_width", "mc_cycles"]
    + [f"{k}_per_step" for k in COST_KINDS] + ["breakdown_from"]
    + [f"{src}_{f}" for src in ("exact", "mc") for f in _MC_FIELDS[1:]]
)
_SEEDS = ("mc", "pomdp", "no_monitor")


#: Simulated steps per policy that a report's Monte Carlo may take (seconds for a heuristic, tens of
#: seconds for the belief policy: docs/report.md, "Timing"). A problem whose cycles are so long that the
#: asked cycles would exceed it gets fewer cycles (never fewer than :data:`MIN_MC_CYCLES`), and the
#: report says so.
MC_STEP_BUDGET = 5e7
#: The fewest Monte Carlo cycles per policy when the budget cuts them.
MIN_MC_CYCLES = 100
#: Simulated steps per second of the belief policy, the slowest (for the time a cut run would have taken).
MC_STEPS_PER_S = 2e6


def mc_cycles_for(life: float, asked: int) -> tuple[int, str]:
    """The Monte Carlo cycles per policy for a problem whose expected life (run-to-failure's cycle, the
    longest any policy's cycle can be on average) is ``life`` steps: ``asked``, or fewer when ``asked``
    cycles of that length would exceed :data:`MC_STEP_BUDGET` steps; with the note that says why."""
    if not math.isfinite(life) or life * asked <= MC_STEP_BUDGET:
        return int(asked), ""
    n = max(MIN_MC_CYCLES, min(int(asked), int(MC_STEP_BUDGET // life)))
    if n >= asked:
        return int(asked), ""
    hours = life * asked / MC_STEPS_PER_S / 3600.0
    return n, (f"Monte Carlo cut to {n:,} cycles per policy from the {int(asked):,} asked: a component lasts "
               f"{life:,.0f} steps on average, and {int(asked):,} cycles would simulate up to {life * asked:.3g} "
               f"steps per policy (about {hours:,.1f} h); the exact costs and the certified bounds are unaffected, "
               "the Monte Carlo intervals are wider")


def _seed(seed: int, what: str) -> int:
    child = spawn(seed, len(_SEEDS))[_SEEDS.index(what)]
    return int(child.generate_state(1, np.uint32)[0])


def _check_inputs(case: MaintenanceCase, horizon: Any, mc_cycles: Any, seed: Any, time_limit: Any,
                 rel_gap: Any) -> None:
    for name, v, lo in (("horizon", horizon, 1), ("mc_cycles", mc_cycles, 2), ("seed", seed, 0)):
        if v is None and name == "horizon":
            continue
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise InputError(name, v, f"must be an integer >= {lo}")
    for name, v in (("time_limit", time_limit), ("rel_gap", rel_gap)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InputError(name, v, "must be a number > 0")
    if case.problem.discount is not None:
        raise InputError("objective.kind", "discounted", "cbm report compares long-run costs per step (its savings "
                         "are rates); for the expected discounted cost use `cbm evaluate` and `cbm solve`")


def baseline_policy(baseline: Any) -> Any:
    """The baseline policy of a spec (or a policy object); refused when it has no exact cost."""
    if baseline is None or not isinstance(baseline, str):
        return baseline
    from cbm_pomdp import parse_policy_spec

    try:
        pol = parse_policy_spec(baseline)
    except InputError as exc:
        raise InputError("baseline", baseline, exc.problem) from None
    from cbm_pomdp.evaluation.exact import policy_uses_true_state

    if policy_uses_true_state(pol):
        raise InputError("baseline", baseline, "the oracle sees the true state: it is a bound, not a practice")
    if not hasattr(pol, "tables"):
        raise InputError("baseline", baseline, "must be a policy with an exact cost (tbr, tbi, cbr0, cbr1, cbr2, "
                         "rtf, oracle): the baseline is the current practice the savings are measured against")
    return pol


def _pomdp_model(case: MaintenanceCase, etas: Sequence[float]) -> Any:
    """The POMDP of the case. A bank is encoded as argmax x max-posterior bins whose edges include the
    optimised etas, without smoothing: every CBR policy of the report is then a policy of the POMDP and
    the POMDP optimum <= every heuristic exactly (as in ``cbm reproduce``)."""
    if case.source.kind != "bank":
        return case.pomdp
    from cbm_pomdp.observe.observation import ETA_GRID

    edges = sorted(set(ETA_GRID) | {float(e) for e in etas})
    return case.with_observation(kind="bins", edges=edges, smoothing=0.0).pomdp


def _load_policy(policy: Any, case: MaintenanceCase) -> Any:
    from cbm_pomdp import POMDPPolicy

    pol = POMDPPolicy.load(policy) if isinstance(policy, (str, os.PathLike)) else policy
    where = str(policy) if isinstance(policy, (str, os.PathLike)) else pol.name
    pol.check_problem(case.problem, "policy", where)
    # the labels the policy's encoder reads (a bank's posterior columns; the symbols it makes of them, such
    # as argmax x confidence bins, are the policy's own business)
    if tuple(pol.obs.label_names) != tuple(case.bank.labels):
        raise InputError("policy", where, f"its labels ({', '.join(pol.obs.label_names)}) are not this config's "
                         f"({', '.join(case.bank.labels)})")
    return pol


def _solve(model: Any, solver: str, time_limit: float, rel_gap: float, seed: int, progress: bool) -> Any:
    """``cbm_pomdp.solve`` with the report's stopping rule, seed and progress, where the method has them."""
    from cbm_pomdp import POMDPPolicy, solve, solver_settings

    known = solver_settings(solver, "maintenance")
    wanted = {"rel_gap": rel_gap, "time_limit": time_limit, "seed": seed, "progress": progress}
    res = solve(model, solver, **{k: v for k, v in wanted.items() if k in known})
    if res.failed or not isinstance(res.policy, POMDPPolicy):
        raise InputError("solver", solver, f"gave no belief policy (status {res.status.value}: {res.message}); use "
                         "pbvi")
    return res


def _row(name: str, kind: str, role: str, param: str, ex: Any, mc: Any, problem: Any) -> dict[str, Any]:
    """One row of the policies table from a policy's rows of :func:`cbm_pomdp.evaluate`: exact figures
    (``ex``; ``None`` for the POMDP) and Monte Carlo ones (``mc``)."""
    r: dict[str, Any] = {"policy": name, "kind": kind, "role": role, "parameter": param}
    for f in _MC_FIELDS:
        r[f"exact_{f}"] = math.nan if ex is None else float(ex.get(f, 0.0))
        r[f"mc_{f}"] = float(mc.get(f, 0.0))
    r.update(mc_ci95_lo=float(mc["cost_rate_lo"]), mc_ci95_hi=float(mc["cost_rate_hi"]),
             mc_half_width=float(mc["cost_rate_half_width"]), mc_cycles=int(mc["cycles"]))
    src, pre = ("exact", "exact") if ex is not None else ("mc", "mc")
    parts = cost_parts(problem, r[f"{pre}_inspections"], r[f"{pre}_preventive"], r[f"{pre}_corrective"],
                       r[f"{pre}_ecc"], r[f"{pre}_ecl"], r[f"{pre}_operating"])
    for j, k in enumerate(COST_KINDS):
        r[f"{k}_per_step"] = float(parts[j]) if j < len(parts) else 0.0
    r["breakdown_from"] = src
    return r


def policy_report(
    case: MaintenanceCase,
    *,
    baseline: Any = None,
    horizon: int | None = None,
    policy: Any = None,
    solver: str = "pbvi",
    time_limit: float = 60.0,
    rel_gap: float = 1e-3,
    mc_cycles: int = 100_000,
    seed: int = 0,
    mc_seed: int | None = None,
    pomdp_seed: int | None = None,
    progress: bool = True,
) -> PolicyReport:
    """Compare every policy on the case's problem and recommend one (module docstring).

    Parameters
    ----------
    case:
        A :class:`~cbm_pomdp.case.MaintenanceCase` (``analysis.cli.inputs.load_case(config, bank)``).
    baseline:
        The current practice the savings are measured against: a policy spec (``"tbr:tau=4"``,
        :func:`cbm_pomdp.specs.parse_policy_spec`) or a policy with an exact cost; default the cheaper
        of TBR* and TBI*.
    horizon:
        Steps over which the saving is also given in money; default :func:`default_horizon`.
    policy:
        A saved POMDP policy (path or :class:`~cbm_pomdp.policies.belief_policy.POMDPPolicy`) to use
        instead of solving; it must have been solved for this problem and these labels.
    solver, time_limit, rel_gap:
        The POMDP method of the registry (``pbvi``), its wall-time limit (s) and relative gap.
    mc_cycles:
        Monte Carlo renewal cycles per policy (common random numbers across the policies).
    seed:
        Seed of the Monte Carlo draws and of the solver.
    mc_seed, pomdp_seed:
        Seeds of the Monte Carlo draws and of the POMDP solver when they must be another study's
        (``cbm reproduce`` passes its own, so that its Table 3 and this report are one computation);
        default: derived from ``seed``.
    progress:
        One line per stage on stderr, and progress bars on a terminal.
    """
    from analysis.output.progress import StageProgress

    _check_inputs(case, horizon, mc_cycles, seed, time_limit, rel_gap)
    mc_seed = _seed(int(seed), "mc") if mc_seed is None else _checked_seed("mc_seed", mc_seed)
    pomdp_seed = _seed(int(seed), "pomdp") if pomdp_seed is None else _checked_seed("pomdp_seed", pomdp_seed)
    base_pol = baseline_policy(baseline)
    saved = None if policy is None else _load_policy(policy, case)  # a wrong file fails before any work
    has_monitor = case.source.kind != "none"
    prog = StageProgress(5 + has_monitor, progress)
    t_start = time.perf_counter()

    with prog.stage("optimise tau and eta (exact)"):
        opt = optimise_families(case)
        from cbm_pomdp import RunToFailure, evaluate

        life = float(evaluate(case, RunToFailure())["ecl"].iloc[0])
    asked, (mc_cycles, mc_note) = mc_cycles, mc_cycles_for(life, mc_cycles)
    if mc_note and progress:
        print(f"note: {mc_note}", file=sys.stderr, flush=True)
    with prog.stage("evaluate the heuristics (exact and Monte Carlo)"):
        entries = _heuristic_entries(opt)
        if base_pol is None:
            base_pol = min((opt["tbr"], opt["tbi"]), key=lambda r: r.evaluation.cost_rate).policy
        if base_pol.name not in [e.policy.name for e in entries]:
            entries.append(PolicyEntry(base_pol, base_pol.name.split("(")[0], "baseline"))
        rows = evaluate_policies(case, entries, mc_cycles=mc_cycles, mc_seed=mc_seed, progress=progress)
    with prog.stage("solve the POMDP" if saved is None else "read the POMDP policy"):
        if saved is None:
            model = _pomdp_model(case, [opt["cbr1"].value, opt["cbr2"].value])
            sol = _solve(model, solver, time_limit, rel_gap, pomdp_seed, progress)
            pomdp_pol, lower, upper, value = sol.policy, float(sol.lower), float(sol.upper), float(sol.value)
        else:
            sol, pomdp_pol = None, saved
            lower, upper = pomdp_pol.lower, pomdp_pol.upper
            value = upper if math.isfinite(upper) else pomdp_pol.rate
    with prog.stage("Monte Carlo of the POMDP policy"):
        from_file = isinstance(policy, (str, os.PathLike))
        name = f"POMDP ({pomdp_pol.name}, policy file)" if from_file else "POMDP optimum"
        prow = evaluate_policies(case, [PolicyEntry(pomdp_pol, "POMDP", "optimum")], mc_cycles=mc_cycles,
                                 mc_seed=mc_seed, progress=progress, exact=False)[0]
        prow.update(policy=name, exact_cost_rate=value)
        rows.append(prow)
    no_monitor = None
    if has_monitor:
        with prog.stage("POMDP without the monitor (age and inspections only)"):
            no_monitor = _no_monitor(case, time_limit, rel_gap, _seed(int(seed), "no_monitor"), progress)
    with prog.stage("tables and recommendation"):
        h = default_horizon(case.problem.step) if horizon is None else int(horizon)
        table = _policy_table(rows, base_pol.name, lower, upper)
        given = "policy file" if from_file else "given policy"
        rec = _recommend(table, base_pol.name, lower, upper, rel_gap, h, case.problem.step)
        rec["solver_status"] = sol.status.value if sol is not None else given
        rec["mc_note"] = mc_note or None
        if sol is not None and not sol.success:
            rec["reason"] += (f" (the solver stopped with status {sol.status.value} before its gap; its bounds are "
                              "still certified, only wider)")
        bounds = _bounds(table, lower, upper, sol, pomdp_pol, no_monitor, case.problem)
        excess = _certified_excess(case.problem, table, lower, upper)
    timings = pd.DataFrame(prog.timings)
    timings.loc[len(timings)] = {"stage": "total", "seconds": time.perf_counter() - t_start}
    settings = {"solver": solver if sol is not None else given, "time_limit_s": float(time_limit),
                "rel_gap": float(rel_gap), "mc_cycles": int(mc_cycles), "mc_cycles_asked": int(asked),
                "seed": int(seed), "horizon": h,
                "policy_file": str(policy) if from_file else None}
    out = PolicyReport(case=case, policies=table, bounds=bounds, excess=excess, curves=_curves(opt),
                       problem_table=_problem_table(case.problem), observation_table=_observation_table(case),
                       recommendation=rec, policy=pomdp_pol, solve=sol, no_monitor=no_monitor, summary={},
                       timings=timings, settings=settings, optimised=opt)
    return dataclasses.replace(out, summary=_summary(out))


@dataclass(frozen=True)
class PolicyEntry:
    """A policy to evaluate, with its row labels: ``kind`` (TBR, CBR0, POMDP, ...), ``role`` (optimised, no
    parameter, reference, bound, baseline, optimum, ...) and ``parameter`` (its optimised value, in words)."""

    policy: Any
    kind: str
    role: str
    parameter: str = ""


def optimise_families(case: MaintenanceCase) -> dict[str, Any]:
    """The exact optimum of each one-parameter family (``tbr``, ``tbi``: tau; ``cbr1``, ``cbr2``: eta),
    :func:`cbm_pomdp.optimize` with its cost curve."""
    from cbm_pomdp import optimize

    return {k: optimize(case, k) for k in ("tbr", "tbi", "cbr1", "cbr2")}


def _heuristic_entries(opt: Mapping[str, Any]) -> list[PolicyEntry]:
    from cbm_pomdp import CBR0, Oracle, RunToFailure

    return [PolicyEntry(opt["tbr"].policy, "TBR", "optimised", f"tau = {opt['tbr'].value}"),
            PolicyEntry(opt["tbi"].policy, "TBI", "optimised", f"tau = {opt['tbi'].value}"),
            PolicyEntry(CBR0(), "CBR0", "no parameter"),
            PolicyEntry(opt["cbr1"].policy, "CBR1", "optimised", _eta_text(opt["cbr1"])),
            PolicyEntry(opt["cbr2"].policy, "CBR2", "optimised", _eta_text(opt["cbr2"])),
            PolicyEntry(RunToFailure(), "RTF", "reference"), PolicyEntry(Oracle(), "Oracle", "bound")]


def evaluate_policies(case: MaintenanceCase, entries: Sequence[PolicyEntry], *, mc_cycles: int, mc_seed: int,
                      progress: bool = False, exact: bool = True) -> list[dict[str, Any]]:
    """Evaluate each policy once, exactly (unless ``exact`` is false: a belief policy has memory) and by
    Monte Carlo with common random numbers (every policy on the draws of ``mc_seed``); one row each
    (:func:`_row`: the figures per cycle, the cost per step and its breakdown by kind)."""
    from cbm_pomdp import evaluate

    rows = []
    for e in entries:
        ex = evaluate(case, e.policy).iloc[0] if exact else None
        mc = evaluate(case, e.policy, "mc", cycles=mc_cycles, seed=mc_seed, progress=progress).iloc[0]
        rows.append(_row(e.policy.name, e.kind, e.role, e.parameter, ex, mc, case.problem))
    return rows


def _no_monitor(case: MaintenanceCase, time_limit: float, rel_gap: float, seed: int, progress: bool) -> Any:
    """The optimum without the monitor: the POMDP with observations that carry no information."""
    from cbm_pomdp import ObservationModel

    blind = case.with_observation(ObservationModel.uninformative(case.problem.n_alive))
    return _solve(blind, "pbvi", time_limit, rel_gap, seed, progress)


def _policy_table(rows: list[dict[str, Any]], base_name: str, lower: float, upper: float) -> pd.DataFrame:
    """The policies table (:data:`POLICY_COLUMNS`): the POMDP's cost with its certified bounds, every other
    policy's exact cost, and the saving against the baseline."""
    table = pd.DataFrame(rows)
    table.insert(4, "cost_lo", np.where(table["kind"] == "POMDP", lower, table["exact_cost_rate"]))
    table.insert(5, "cost_hi", np.where(table["kind"] == "POMDP", upper, table["exact_cost_rate"]))
    table = table.rename(columns={"exact_cost_rate": "cost_per_step"})
    table.insert(3, "baseline", table["policy"] == base_name)
    base_cost = float(table.loc[table["baseline"], "cost_per_step"].iloc[0])
    table["saving_per_step"] = base_cost - table["cost_per_step"]
    return table[POLICY_COLUMNS]


def _certified_excess(problem: Any, table: pd.DataFrame, lower: float, upper: float) -> pd.DataFrame:
    """:func:`excess_table` of the heuristics over the POMDP policy, with the certified excess beside it."""
    heur = table.loc[table["role"].isin(["optimised", "no parameter"])]
    ref = table.loc[table["kind"] == "POMDP"].iloc[0]
    excess = excess_table(problem, heur.rename(columns={"cost_per_step": "exact_cost_rate"}), ref)
    excess.insert(len(excess.columns), "excess_certified_lo", heur["cost_per_step"].to_numpy() - upper)
    excess.insert(len(excess.columns), "excess_certified_hi", heur["cost_per_step"].to_numpy() - lower)
    return excess


def _curves(opt: Mapping[str, Any]) -> pd.DataFrame:
    """Every family's cost curve in one frame (columns ``policy``, ``param``, then the curve's)."""
    curves = []
    for k, res in opt.items():
        c = res.curve.copy()
        c.insert(0, "param", res.param)
        c.insert(0, "policy", k.upper())
        curves.append(c)
    return pd.concat(curves, ignore_index=True)


def _checked_seed(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InputError(name, value, "must be an integer >= 0")
    return int(value)


def _eta_text(res: Any) -> str:
    lo, hi = res.interval
    return f"eta = {res.value:g} (any eta in [{lo:.4g}, {hi:.4g}])"


def _bounds(table: pd.DataFrame, lower: float, upper: float, sol: Any, pol: Any, no_monitor: Any,
            problem: Any) -> pd.DataFrame:
    def pick(kind: str) -> pd.Series:
        return table.loc[table["kind"] == kind].iloc[0]

    o, p = pick("Oracle"), pick("POMDP")
    rows = [{"quantity": "oracle (sees the true state): a lower bound on every policy", "method": "exact",
             "value": o["cost_per_step"], "lower": o["cost_per_step"], "upper": o["cost_per_step"], "status": "exact",
             "seconds": math.nan}]
    rows.append({"quantity": "POMDP optimum (certified bounds)", "method": sol.method if sol else "policy file",
                 "value": p["cost_per_step"], "lower": lower, "upper": upper,
                 "status": sol.status.value if sol else "from file",
                 "seconds": float(sol.wall_time_s) if sol else math.nan})
    rows.append({"quantity": "POMDP policy, Monte Carlo (95 % CI)", "method": "mc", "value": p["mc_cost_rate"],
                 "lower": p["mc_ci95_lo"], "upper": p["mc_ci95_hi"], "status": "estimate", "seconds": math.nan})
    if no_monitor is not None:
        rows.append({"quantity": "optimum without the monitor (age and inspections only)",
                     "method": no_monitor.method, "value": float(no_monitor.value), "lower": float(no_monitor.lower),
                     "upper": float(no_monitor.upper), "status": no_monitor.status.value,
                     "seconds": float(no_monitor.wall_time_s)})
    heur = table.loc[table["role"].isin(["optimised", "no parameter"])]
    best, tied = best_policy(heur)
    what = f"best heuristic: {best['policy']}" + (f" (tied with {', '.join(tied[1:])})" if len(tied) > 1 else "")
    rows.append({"quantity": what, "method": "exact", "value": best["cost_per_step"],
                 "lower": best["cost_per_step"], "upper": best["cost_per_step"], "status": "exact",
                 "seconds": math.nan})
    b = table.loc[table["baseline"]].iloc[0]
    rows.append({"quantity": f"baseline: {b['policy']}", "method": "exact", "value": b["cost_per_step"],
                 "lower": b["cost_per_step"], "upper": b["cost_per_step"], "status": "exact", "seconds": math.nan})
    return pd.DataFrame(rows)


#: Policies whose costs per step differ by at most this much (relative) tie: the simpler one is named.
TIE_RTOL = 1e-9
#: The heuristics from the simplest to run to the most demanding: run-to-failure needs nothing, an age
#: replacement a clock, a periodic inspection a clock and an inspector, the condition rules the monitor.
SIMPLICITY = ("RTF", "TBR", "TBI", "CBR0", "CBR1", "CBR2")


def best_policy(rows: pd.DataFrame) -> tuple[pd.Series, list[str]]:
    """The cheapest row of ``rows`` (``cost_per_step``), ties going to the simpler policy.

    Costs within :data:`TIE_RTOL` (relative) of the cheapest tie: where run-to-failure is optimal, a TBR
    with a period longer than any life costs the same to 1e-15, and the rule that needs nothing is the
    one to run. Returns the row and the names of every tied policy (the row's first; one name: no tie).
    """
    cost = rows["cost_per_step"].to_numpy(dtype=float)
    g = float(np.nanmin(cost))
    tied = rows.loc[np.abs(cost - g) <= TIE_RTOL * abs(g)]
    rank = [SIMPLICITY.index(k) if k in SIMPLICITY else len(SIMPLICITY) for k in tied["kind"]]
    order = np.argsort(rank, kind="stable")
    names = list(dict.fromkeys(str(n) for n in tied["policy"].iloc[order]))
    return tied.iloc[int(order[0])], names


def _tie_note(names: list[str]) -> str:
    if len(names) < 2:
        return ""
    return (f"; a tie: {', '.join(names)} cost the same per step (to {TIE_RTOL:g} relative), and the simplest, "
            f"{names[0]}, is named")


def _recommend(table: pd.DataFrame, base_name: str, lower: float, upper: float, rel_gap: float, horizon: int,
               step: str | None) -> dict[str, Any]:
    """The recommended policy and the savings against the baseline (see ``docs/report.md``)."""
    base = table.loc[table["policy"] == base_name].iloc[0]
    p = table.loc[table["kind"] == "POMDP"].iloc[0]
    heur = table.loc[~table["kind"].isin(["POMDP", "Oracle"])]  # every rule one could run instead, RTF included
    best, tied = best_policy(heur)
    g_best = float(best["cost_per_step"])
    tol = max(upper - lower, rel_gap * abs(upper)) if math.isfinite(upper) and math.isfinite(lower) else -math.inf
    simple = math.isfinite(lower) and g_best - lower <= tol
    if simple:
        rec, kind = best, str(best["kind"])
        why = (f"{best['policy']} costs {g_best:.4f} per step, within the certified gap of the optimum "
               f"(optimal cost in [{lower:.4f}, {upper:.4f}]): the belief policy cannot be shown to save more, "
               f"and a fixed rule is simpler to run{_tie_note(tied)}")
        cert = (float(base["cost_per_step"]) - g_best,) * 2
    else:
        rec, kind = p, "POMDP"
        why = (f"the POMDP policy's certified cost is at most {upper:.4f} per step; the best heuristic, "
               f"{best['policy']}, costs {g_best:.4f}, which is {g_best - upper:.4f} more than that bound"
               f"{_tie_note(tied)}")
        cert = (float(base["cost_per_step"]) - upper, float(base["cost_per_step"]) - lower)
    b = float(base["cost_per_step"])
    s = b - float(rec["cost_per_step"])
    mc = (b - float(rec["mc_ci95_hi"]), b - float(rec["mc_ci95_lo"]))
    per_year = steps_per_year(step)
    out: dict[str, Any] = {
        "policy": str(rec["policy"]), "kind": kind, "reason": why, "baseline": base_name,
        "baseline_cost_per_step": b, "cost_per_step": float(rec["cost_per_step"]),
        "saving_per_step": s, "saving_per_step_certified": list(cert), "saving_per_step_mc95": list(mc),
        "saving_pct": 100.0 * s / b if b else math.nan,
        "horizon_steps": int(horizon), "saving_horizon": s * horizon,
        "saving_horizon_certified": [c * horizon for c in cert], "saving_horizon_mc95": [c * horizon for c in mc],
        "step": step, "steps_per_year": per_year, "optimal_cost_bounds": [lower, upper],
        "best_heuristic": str(best["policy"]), "best_heuristic_cost_per_step": g_best,
        "best_heuristic_tie": tied if len(tied) > 1 else [],
    }
    if per_year is not None:
        out.update(saving_per_year=s * per_year, saving_per_year_certified=[c * per_year for c in cert],
                   saving_per_year_mc95=[c * per_year for c in mc], per_year_note=None)
    else:
        out.update(saving_per_year=None, saving_per_year_certified=None, saving_per_year_mc95=None,
                   per_year_note="not available: " + (
                       "the config states no step length ([model] step = \"1 week\")" if not step else
                       f"the step length {step!r} is not understood (e.g. \"1 week\", \"8 hours\")"))
    return out


def _problem_table(problem: Any) -> pd.DataFrame:
    roles = {problem.states[0]: "new", **{s: "degraded" for s in problem.degraded},
             **{s: "failed" for s in problem.failed}}
    rows = []
    alive = list(problem.alive)
    for s in problem.states:
        k = alive.index(s) if s in alive else None
        row = {"state": s, "role": roles[s]}
        row["preventive_cost"] = float(problem.c_p[k]) if k is not None else math.nan
        row["operating_cost_per_step"] = float(problem.operating[k]) if k is not None else math.nan
        row["corrective_cost"] = float(problem.c_c) if k is None else math.nan
        det = float(problem.detection[k]) if k is not None else math.nan
        row["inspection_reports_defect"] = det
        rows.append(row)
    frame = pd.DataFrame(rows)
    P = np.asarray(problem.transition, dtype=float)
    for j, s in enumerate(problem.states):
        frame[f"P(next = {s})"] = P[:, j]
    return frame


def _observation_table(case: MaintenanceCase) -> pd.DataFrame:
    bank, src = case.bank, case.source
    names = bank.state_names
    rows = []
    for j, (lab, k) in enumerate(zip(bank.labels, bank.label_states, strict=True)):
        row = {"label": lab, "stands_for": names[int(k)], "alarm": bool(int(k) != 0)}
        if src.kind == "confusion":
            Z = np.asarray(src.matrix, dtype=float)
            for i, s in enumerate(names):
                row[f"P(label | {s})"] = float(Z[i, j])
        rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------- summary and sections
def _num(x: Any) -> Any:
    if isinstance(x, (list, tuple)):
        return [_num(v) for v in x]
    if x is None or isinstance(x, (str, bool)):
        return x
    x = float(x)
    return x if math.isfinite(x) else None


def _summary(r: PolicyReport) -> dict[str, Any]:
    p, case = r.problem, r.case
    pols = {}
    for _, row in r.policies.iterrows():
        pols[row["policy"]] = {
            "kind": row["kind"], "role": row["role"], "baseline": bool(row["baseline"]),
            "parameter": row["parameter"], "cost_per_step": _num(row["cost_per_step"]),
            "cost_bounds": [_num(row["cost_lo"]), _num(row["cost_hi"])], "mc": _num(row["mc_cost_rate"]),
            "mc_ci95": [_num(row["mc_ci95_lo"]), _num(row["mc_ci95_hi"])],
            "breakdown_per_step": {k: _num(row[f"{k}_per_step"]) for k in COST_KINDS},
            "breakdown_from": row["breakdown_from"], "saving_per_step": _num(row["saving_per_step"]),
        }
    rec = {k: _num(v) if not isinstance(v, str) else v for k, v in r.recommendation.items()}
    out: dict[str, Any] = {
        "kind": REPORT_KIND, "schema_version": SCHEMA_VERSION, "version": package_version(),
        "case": case.name, "problem": p.to_dict(), "states": list(p.alive), "labels": list(case.bank.labels),
        "observation": case.source.kind, "settings": dict(r.settings), "recommendation": rec, "policies": pols,
    }
    prow = r.policies.loc[r.policies["kind"] == "POMDP"].iloc[0]
    out["pomdp"] = {"status": r.solve.status.value if r.solve else "from file", "value": _num(prow["cost_per_step"]),
                    "lower": _num(prow["cost_lo"]), "upper": _num(prow["cost_hi"]),
                    "method": r.solve.method if r.solve else "policy file",
                    "seconds": _num(r.solve.wall_time_s) if r.solve else None}
    if r.no_monitor is not None:
        nm = r.no_monitor
        out["no_monitor"] = {"status": nm.status.value, "value": _num(nm.value), "lower": _num(nm.lower),
                             "upper": _num(nm.upper), "monitor_worth_per_step": _num(nm.value - prow["cost_per_step"])}
    out["seconds"] = _num(float(r.timings["seconds"].iloc[-1]))
    return out
