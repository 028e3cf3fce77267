"""Exact optimisation of the one-parameter policies: tau of TBR/TBI, eta of CBR1/CBR2.

tau (integer search). ``g(tau)`` is evaluated exactly for ``tau = 1, 2, ...`` and the search stops
at the first ``tau`` with ``LB(tau) >= min_{t < tau} g(t)``, where, for every ``tau' >= tau``,

    g(tau') >= LB(tau) = (min(C_P, C_C) + max(C_C - C_P, 0) * F(tau)) / E[T_F].

Why: ``T_F`` is the failure time of the unmaintained component and ``F(tau) = P(T_F <= tau)``. Under
TBR(tau') and TBI(tau') nothing can prevent a failure in the steps ``1..tau'`` (TBI's first
inspection comes in step ``tau'`` after the move), so ``P(CM) >= F(tau') >= F(tau)``; each cycle ends
with one replacement, so ``ECC >= C_P P(PM) + C_C P(CM)``; and a cycle ends no later than the failure,
so ``ECL <= E[T_F]``. If run-to-failure is optimal the bound never triggers and the search ends at
``tau_max`` (reported in ``stop_reason``).

eta (exact search). CBR1 replaces iff ``argmax`` is a fault and ``p_max > eta``; CBR2 inspects iff
``p_max < eta``. As ``eta`` moves, the action of a bank row changes only when ``eta`` crosses that
row's ``p_max``, so the exact cost (i.i.d. or persistent) is piecewise constant in ``eta`` with
breakpoints at the sorted distinct ``p_max`` values ``v_1 < ... < v_k`` (for CBR1 only the rows whose
argmax is a fault). The pieces are ``(0, v_1), [v_1, v_2), ..., [v_k, 1]`` for CBR1 and
``(0, v_1], (v_1, v_2], ..., (v_k, 1]`` for CBR2; one interior point of each is evaluated (the
shortest decimal inside it), which finds the global optimum over ``(0, 1]`` exactly. All pieces are
evaluated at once by the closed form of the memoryless chain (:func:`_memoryless_curve`); the
reported optimum is re-evaluated by :func:`~cbm_pomdp.evaluation.exact.evaluate_exact`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import Evaluation, chain_conditions, evaluate_exact
from cbm_pomdp.model import CBMProblem, State
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.policies.heuristics import CBR1, CBR2, TBI, TBR, RunToFailure
from cbm_pomdp.results import Status

__all__ = ["OPTIMIZE_KINDS", "OptimizeResult", "eta_pieces", "optimize"]

OPTIMIZE_KINDS = ("tbr", "tbi", "cbr1", "cbr2")
_EVAL_COLUMNS = ("cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective")


@dataclass(frozen=True, eq=False)
class OptimizeResult:
    """The optimum of a one-parameter policy family.

    Attributes
    ----------
    kind:
        ``"tbr"``, ``"tbi"``, ``"cbr1"`` or ``"cbr2"``.
    param:
        ``"tau"`` or ``"eta"``.
    value:
        The best parameter (int tau; for eta a point inside the best piece).
    interval:
        ``(lo, hi)`` of the best piece for eta (every eta in it gives the same policy); ``(tau, tau)``.
    policy:
        The best policy.
    evaluation:
        Its exact :class:`~cbm_pomdp.evaluation.exact.Evaluation`.
    curve:
        One row per evaluated parameter (``tau`` or ``eta, eta_lo, eta_hi``) with the evaluation columns.
    stop_reason:
        Why the search ended.
    status:
        ``OPTIMAL`` when the search proved its optimum (a lower bound on the rest, or every piece of
        eta tried); ``MAX_ITER`` when it stopped at ``tau_max`` (a larger tau might be better).
    """

    kind: str
    param: str
    value: Any
    interval: tuple[float, float]
    policy: Any
    evaluation: Evaluation
    curve: pd.DataFrame
    stop_reason: str
    status: Status = Status.OPTIMAL

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``cbm optimize``: policy, params, then the evaluation keys.

        Also ``optimal_interval`` (eta: the piece of equivalent etas) and ``search`` (the stopping
        reason, e.g. that ``tau_max`` was reached and a larger tau might be better).
        """
        d: dict[str, Any] = {"policy": self.policy.name, "params": {self.param: self.value}}
        d.update({k: v for k, v in self.evaluation.to_dict().items() if k != "policy"})
        if self.param == "eta":
            d["optimal_interval"] = list(self.interval)
        d["search"] = self.stop_reason
        d["status"] = self.status.value
        return d


def _row(ev: Evaluation) -> dict[str, float]:
    return {k: getattr(ev, k) for k in _EVAL_COLUMNS}


def _failure_time(problem: CBMProblem) -> tuple[float, Any]:
    """``E[T_F]`` and a generator of ``F(tau)`` for tau = 1, 2, ... (no maintenance)."""
    mean = evaluate_exact(problem, RunToFailure()).ecl
    P = problem.transition

    def cdf():
        x = np.zeros(5)
        x[State.H] = 1.0
        while True:
            x = x @ P
            yield float(x[State.F])

    return mean, cdf()


def _optimize_tau(problem: CBMProblem, kind: str, tau_max: int) -> OptimizeResult:
    cls = TBR if kind == "tbr" else TBI
    mean_tf, cdf = _failure_time(problem)
    lo_cost, extra = min(problem.c_p, problem.c_c), max(problem.c_c - problem.c_p, 0.0)
    rows, best, best_ev = [], None, None
    reason = f"reached tau_max={tau_max} (run to failure may be optimal)"
    for tau in range(1, tau_max + 1):
        bound = (lo_cost + extra * next(cdf)) / mean_tf
        if best_ev is not None and bound >= best_ev.cost_rate:
            reason = f"lower bound {bound:.6g} on g(tau >= {tau}) >= best {best_ev.cost_rate:.6g}"
            break
        ev = evaluate_exact(problem, cls(tau))
        rows.append({"tau": tau, **_row(ev)})
        if best_ev is None or ev.cost_rate < best_ev.cost_rate:
            best, best_ev = tau, ev
    status = Status.MAX_ITER if reason.startswith("reached tau_max") else Status.OPTIMAL
    return OptimizeResult(kind, "tau", best, (best, best), cls(best), best_ev, pd.DataFrame(rows), reason, status)


def _shortest_inside(lo: float, hi: float) -> float:
    """The shortest decimal strictly inside ``(lo, hi)`` (``hi`` itself if the piece is ``[1, 1]``)."""
    if hi <= lo:
        return hi
    for digits in range(1, 17):
        x = round(0.5 * (lo + hi), digits)
        if lo < x < hi:
            return x
    return 0.5 * (lo + hi)


def eta_pieces(kind: str, bank: PosteriorBank) -> list[tuple[float, float]]:
    """The ``(lo, hi)`` pieces of (0, 1] on which CBR1/CBR2's action table is constant (see module)."""
    s_hat = np.argmax(bank.probs, axis=1)
    p_max = bank.probs[np.arange(bank.n), s_hat]
    v = np.unique(p_max[s_hat > 0] if kind == "cbr1" else p_max)
    edges = [0.0, *v.tolist()]
    if edges[-1] < 1.0:
        edges.append(1.0)
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    if kind == "cbr1" and v.size and v[-1] >= 1.0:
        pieces.append((1.0, 1.0))  # [1, 1]: no replacement at all
    return pieces


def _memoryless_curve(problem: CBMProblem, kind: str, bank: PosteriorBank, persistent: bool,
                      etas: np.ndarray) -> dict[str, np.ndarray]:
    """Exact figures of CBR1/CBR2 at every ``etas`` at once (memoryless chain in closed form).

    Without an age the chain of :mod:`cbm_pomdp.evaluation.exact` is triangular: H loops on itself and feeds
    the fault conditions, each of which loops on itself. With ``c_k`` the probability of going on
    after entering ``k``, the expected visits per cycle are ``x_H = 1 / (1 - T_HH c_H)`` and
    ``x_k = x_H T_Hk c_k / (1 - T_kk c_k)``; the figures follow as in ``evaluate_tables``.
    """
    if persistent:
        bank.require_defects()
    st, T, rows = chain_conditions(problem, bank, persistent)
    s_hat = np.argmax(bank.probs, axis=1)
    p_max = bank.probs[np.arange(bank.n), s_hat]
    n_pts, K = len(etas), len(st)
    p_none, p_pm, p_in = np.zeros((n_pts, K)), np.zeros((n_pts, K)), np.zeros((n_pts, K))
    for k, r in enumerate(rows):
        n = len(r)
        fault_rows = np.sort(p_max[r][s_hat[r] > 0])
        if kind == "cbr1":  # PM iff argmax is a fault and p_max > eta
            p_pm[:, k] = (len(fault_rows) - np.searchsorted(fault_rows, etas, side="right")) / n
        else:  # IN iff p_max < eta; otherwise PM iff argmax is a fault
            p_in[:, k] = np.searchsorted(np.sort(p_max[r]), etas, side="left") / n
            p_pm[:, k] = (len(fault_rows) - np.searchsorted(fault_rows, etas, side="left")) / n
        p_none[:, k] = 1.0 - p_pm[:, k] - p_in[:, k]
    fault = st > 0
    cont = p_none + np.where(fault, 0.0, p_in)
    end_pm = p_pm + np.where(fault, p_in, 0.0)
    x_h = 1.0 / (1.0 - T[0, 0] * cont[:, 0])
    kf = np.arange(1, K)
    x_f = x_h[:, None] * T[0, kf] * cont[:, kf] / (1.0 - T[kf, kf] * cont[:, kf])
    ecl = x_h + x_f.sum(axis=1)
    cm = x_f @ T[kf, K]
    pm = x_h * (T[0, :K] * end_pm).sum(axis=1) + (x_f * T[kf, kf] * end_pm[:, kf]).sum(axis=1)
    insp = x_h * (T[0, :K] * p_in).sum(axis=1) + (x_f * T[kf, kf] * p_in[:, kf]).sum(axis=1)
    ecc = problem.c_c * cm + problem.c_p * pm + problem.c_i * insp
    return {"cost_rate": ecc / ecl, "ecc": ecc, "ecl": ecl, "inspections": insp, "preventive": pm,
            "corrective": cm}


def _optimize_eta(problem: CBMProblem, kind: str, bank: PosteriorBank, persistent: bool) -> OptimizeResult:
    cls = CBR1 if kind == "cbr1" else CBR2
    pieces = eta_pieces(kind, bank)
    etas = np.array([_shortest_inside(lo, hi) for lo, hi in pieces])
    figures = _memoryless_curve(problem, kind, bank, persistent, etas)
    curve = pd.DataFrame({"eta": etas, "eta_lo": [p[0] for p in pieces], "eta_hi": [p[1] for p in pieces],
                          **figures})
    j = int(np.argmin(figures["cost_rate"]))  # first minimum: the smallest optimal eta
    eta = float(etas[j])
    ev = evaluate_exact(problem, cls(eta), bank, persistent)  # the general chain, for the reported figures
    reason = f"exhaustive over {len(pieces)} pieces of (0, 1] (breakpoints at the bank's max posteriors)"
    return OptimizeResult(kind, "eta", eta, pieces[j], cls(eta), ev, curve, reason)


def optimize(
    problem: CBMProblem,
    kind: str,
    bank: PosteriorBank | None = None,
    persistent: bool = False,
    tau_max: int = 1000,
) -> OptimizeResult:
    """Optimal parameter of the policy family ``kind`` (exact cost rates; see the module docstring).

    Parameters
    ----------
    problem:
        The maintenance problem.
    kind:
        ``"tbr"``, ``"tbi"`` (integer tau >= 1) or ``"cbr1"``, ``"cbr2"`` (eta in (0, 1]).
    bank:
        Observation source of CBR1/CBR2 (default: the embedded bank); TBR/TBI ignore it.
    persistent:
        Defect-persistent observations for CBR1/CBR2.
    tau_max:
        Largest tau tried if the stopping rule has not ended the search before.
    """
    k = str(kind).strip().lower()
    if k not in OPTIMIZE_KINDS:
        raise InputError("policy", kind, f"cannot optimise this policy (choose from {', '.join(OPTIMIZE_KINDS)})")
    if k in ("tbr", "tbi"):
        if isinstance(tau_max, bool) or not isinstance(tau_max, (int, np.integer)) or tau_max < 1:
            raise InputError("tau_max", tau_max, "must be an integer >= 1")
        return _optimize_tau(problem, k, int(tau_max))
    return _optimize_eta(problem, k, bank if bank is not None else default_bank(), persistent)


