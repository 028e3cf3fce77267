"""Information bounds of the CBM problem: the state always seen, and the state seen only by inspection.

Both are semi-Markov MDPs with the timing of :mod:`cbm_pomdp.solvers.grid_lp` (one period = one Markov
move; replacements and inspections take no time; ``F`` and ``R`` as there) solved by the unichain
average-cost LP of :mod:`cbm_pomdp.finite.lp_mdp` with renewal state ``R``, on the ``m`` alive states
of any problem (canonical order, 0 = new; per-state ``cp``, operating costs ``op`` charged on arrival).

Full information (``full_information``)
    States: the alive states (the decision point of a step, state known), F, R; actions continue or
    PM. A lower bound on every policy's cost rate (``oracle <= POMDP optimum``). On the paper's case
    the optimum replaces at the first fault: ``g = c_p (1 - p_HH) = 2.5`` (:func:`oracle_rate`, the
    closed form of "replace at the first departure from new").

Inspection only (``inspection_only``: no diagnostics)
    Without observations the decision belief depends only on the age ``k`` (periods since the new
    component or the last clean inspection, under perfect inspection): ``b_k = e_new Q^k / |e_new Q^k|``
    with ``Q = P[:m, :m]``. States: ages ``1..K``, F, R. At age ``k``: continue (``k < K``), PM, IN
    (``c_i + b_k . (det cp)``: a reported defect is replaced, a clean report leaves a new component, the
    decision point ``R``) or IN+PM. ``K`` (default 200) caps the age at which the policy must act; run
    to failure (never acting) is added in closed form. This is the optimum of the POMDP with an
    uninformative observation model, at most the best time-based inspection schedule (TBI tau=1: 4.5
    on the paper's case). Under **imperfect** inspection a clean report does not reset the age (the
    belief after it depends on the history), so the model keeps only continue and PM (``extra
    ['inspections'] = False``): the best age-replacement schedule, still a realizable policy and hence
    an upper bound. ``extra['first_action_age']`` reports the age of the first action of the optimal
    policy (a value equal to ``K`` means the cap binds: increase ``horizon``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from cbm_common import InputError
from cbm_pomdp.finite.lp_mdp import SparseMDP, average_cost_lp
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.grid_lp import method_row
from cbm_pomdp.solvers.pbvi import require_average

__all__ = [
    "InformationBounds",
    "full_information",
    "full_information_mdp",
    "inspection_only",
    "inspection_only_mdp",
    "oracle_rate",
    "run_to_failure_rate",
]

def oracle_rate(problem: CBMProblem) -> float:
    """Cost rate of the oracle policy "replace at the first departure from new" with the state seen:
    ``Q[0, 0] op[0] + fail[0] c_c + Q[0, 1:] . (op[1:] + cp[1:])`` (``c_p (1 - p_HH)`` on the paper's case)."""
    m = problem.n_alive
    Q = problem.transition[0, :m]
    op, cp = problem.operating, problem.c_p
    return float(Q[0] * op[0] + problem.p_fail[0] * problem.c_c + Q[1:] @ (op[1:] + cp[1:]))


def run_to_failure_rate(problem: CBMProblem) -> float:
    """Cost rate of never acting: ``(c_c + E[operating cost]) / E[L]`` (renewal reward from a new component)."""
    m = problem.n_alive
    Q = problem.transition[:m, :m]
    life = problem.mean_life
    op = np.linalg.solve(np.eye(m) - Q, Q @ problem.operating)[0] if np.any(problem.operating) else 0.0
    return float((problem.c_c + op) / life)


def _mdp(n: int, rows: list[tuple[int, int, dict[int, float], float, float]]) -> SparseMDP:
    """A SparseMDP from ``(state, action, {next: prob}, cost, tau)`` rows (small models only)."""
    r, c, v = [], [], []
    for i, (_, _, nxt, _, _) in enumerate(rows):
        for j, p in nxt.items():
            if p > 0:
                r.append(i)
                c.append(j)
                v.append(p)
    P = sp.csr_matrix((v, (r, c)), shape=(len(rows), n))
    return SparseMDP(n, [x[0] for x in rows], [x[1] for x in rows], P, [x[3] for x in rows],
                     [x[4] for x in rows], tuple(a.name for a in Action))


def full_information_mdp(problem: CBMProblem) -> SparseMDP:
    """States ``0..m-1`` = the alive states (decision points), ``m`` = F, ``m + 1`` = R (renewal)."""
    m = problem.n_alive
    Pa = problem.Pa
    step_op = Pa[:, :m] @ problem.operating
    F, R = m, m + 1
    rows = []
    for s in range(m):
        rows.append((s, int(Action.NONE), {j: Pa[s, j] for j in range(m + 1)}, float(step_op[s]), 1.0))
        rows.append((s, int(Action.PM), {R: 1.0}, float(problem.c_p[s]), 0.0))
    rows.append((F, int(Action.PM), {R: 1.0}, problem.c_c, 0.0))
    rows.append((R, int(Action.NONE), {j: Pa[0, j] for j in range(m + 1)}, float(step_op[0]), 1.0))
    return _mdp(m + 2, rows)


def full_information(problem: CBMProblem) -> SolveResult:
    """The optimal cost rate when the state is observed (``method="lp-mdp"``).

    ``policy`` is an :class:`~cbm_pomdp.finite.lp_mdp.MDPPolicy` over the alive states, F, R; ``extra``
    adds ``actions`` (the action name at each alive state) and ``oracle`` (:func:`oracle_rate`).
    """
    t0 = time.perf_counter()
    m = problem.n_alive
    res = average_cost_lp(full_information_mdp(problem), renewal=m + 1, method="lp-mdp")
    if res.success:
        res.extra["actions"] = {n: Action(int(a)).name for n, a in zip(problem.alive, res.policy.actions[:m],
                                                                          strict=True)}
    res.extra["oracle"] = oracle_rate(problem)
    res.extra["model"] = "full information"
    return _timed(res, t0)


def _timed(res: SolveResult, t0: float) -> SolveResult:
    return replace(res, wall_time_s=time.perf_counter() - t0)


def inspection_only_mdp(problem: CBMProblem, horizon: int = 200) -> tuple[SparseMDP, np.ndarray]:
    """The age MDP (module docstring) and the ``(K, m)`` age beliefs ``b_1..b_K``.

    States: ``0..K-1`` = ages ``1..K``; ``K`` = F; ``K + 1`` = R. IN rows only under perfect inspection.
    """
    K = int(horizon)
    if K < 1:
        raise InputError("horizon", horizon, "must be an integer >= 1")
    m = problem.n_alive
    Pa = problem.Pa
    Q = Pa[:, :m]
    fail = Pa[:, m]
    step_op = Q @ problem.operating
    pi = np.zeros((K + 1, m))
    pi[0, 0] = 1.0
    for k in range(1, K + 1):
        pi[k] = pi[k - 1] @ Q
        pi[k] /= pi[k].sum()  # b_k: the decision belief at age k given no failure
    beliefs = pi[1:]
    F, R = K, K + 1
    c_i, cp, c_c = problem.c_i, problem.c_p, problem.c_c
    inspect = problem.perfect_inspection
    rows = []
    for k in range(K):
        b = beliefs[k]
        pf = float(b @ fail)
        if k + 1 < K:
            rows.append((k, int(Action.NONE), {k + 1: 1.0 - pf, F: pf}, float(b @ step_op), 1.0))
        rows.append((k, int(Action.PM), {R: 1.0}, float(b @ cp), 0.0))
        if inspect:  # a reported defect is replaced, a clean report leaves a new component: both renew
            rows.append((k, int(Action.IN), {R: 1.0}, float(c_i + b @ (problem.detection * cp)), 0.0))
        rows.append((k, int(Action.IN_PM), {R: 1.0}, float(c_i + b @ cp), 0.0))
    rows.append((F, int(Action.PM), {R: 1.0}, c_c, 0.0))
    p0 = float(fail[0])
    rows.append((R, int(Action.NONE), {0: 1.0 - p0, F: p0}, float(step_op[0]), 1.0))
    return _mdp(K + 2, rows), beliefs


def inspection_only(problem: CBMProblem, horizon: int = 200) -> SolveResult:
    """The optimal cost rate without diagnostics (state seen only through inspections).

    ``value`` = ``min(age-MDP optimum, run to failure)``; ``extra``: ``first_action_age``,
    ``first_action`` (the optimal policy's first non-continue age and action), ``run_to_failure``,
    ``horizon``.
    """
    t0 = time.perf_counter()
    mdp, _ = inspection_only_mdp(problem, horizon)
    K = int(horizon)
    res = average_cost_lp(mdp, renewal=K + 1, method="inspection-only")
    rtf = run_to_failure_rate(problem)
    if not res.success:
        return res
    acts = res.policy.actions[:K]
    first = int(np.argmax(acts != int(Action.NONE))) if np.any(acts != int(Action.NONE)) else K - 1
    extra = {**res.extra, "run_to_failure": rtf, "horizon": K, "first_action_age": first + 1,
             "first_action": Action(int(acts[first])).name, "model": "inspection only",
             "inspections": bool(problem.perfect_inspection)}
    if rtf < res.value:
        msg = "optimal: run to failure"
        extra["first_action"] = "none (run to failure)"
        out = replace(res, value=rtf, lower=min(res.lower, rtf), upper=rtf, message=msg, policy=None, extra=extra)
    else:
        out = replace(res, extra=extra)
    if first + 1 >= K and out.policy is not None:
        out = replace(out, message=out.message + f"; the age cap {K} binds (increase horizon)")
    return _timed(out, t0) if math.isfinite(out.value) else out


@dataclass(frozen=True)
class InformationBounds:
    """The information bracket of ``g*`` (method ``lp-mdp``; configuration only).

    ``solve(pomdp)``: ``value`` and ``lower`` = the full-information optimum (the state always seen;
    2.5 on the paper's case), ``upper`` = the inspection-only optimum (no diagnostics: a policy of the
    POMDP that ignores its observations). Both from the LPs above; the observation model is not used.

    Parameters
    ----------
    horizon : age cap ``K`` of the inspection-only MDP.
    """

    horizon: int = 200

    def solve(self, pomdp: MaintenancePOMDP | CBMProblem) -> SolveResult:
        problem = pomdp if isinstance(pomdp, CBMProblem) else pomdp.problem
        require_average(problem, "InformationBounds")
        t0 = time.perf_counter()
        full = full_information(problem)
        if not full.success:
            return full
        insp = inspection_only(problem, self.horizon)
        if not insp.success:
            return insp
        rows = [method_row(full, "lower"), method_row(replace(insp, method="inspection-only"), "upper")]
        extra = {"full_information": full.value, "inspection_only": insp.value, "methods": rows,
                 "full_information_actions": full.extra.get("actions"), "inspection_first_action":
                 f"{insp.extra.get('first_action')} at age {insp.extra.get('first_action_age')}"}
        return SolveResult(Status.OPTIMAL, "full-information optimum (lower) and inspection-only optimum (upper)",
                           full.policy, full.value, lower=full.lower, upper=insp.upper, method="lp-mdp",
                           wall_time_s=time.perf_counter() - t0, extra=extra)
