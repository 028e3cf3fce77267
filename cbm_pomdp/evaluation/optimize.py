"""Exact optimisation of the one-parameter policies: tau of TBR/TBI, eta of CBR1/CBR2, on any problem.

Each search minimises the problem's objective (:attr:`Evaluation.value`): the long-run cost per step
``g`` (average) or the discounted cost from a new component ``V`` (discounted).

tau (integer search). The objective is evaluated exactly for ``tau = 1, 2, ...`` and the search stops
at the first ``tau`` with ``LB(tau) >= min_{t < tau} value(t)``, where ``LB(tau)`` bounds the objective
of every ``tau' >= tau`` from below. With ``T_F`` the failure time of the unmaintained component,
``F(tau) = P(T_F <= tau)``, ``c_min = min(cp)`` (the cheapest PM of any non-failed state),
``lo = min(c_min, C_C)`` and ``extra = max(C_C - c_min, 0)``:

    average:     LB(tau) = (lo + extra F(tau)) / E[T_F]
    discounted:  LB(tau) = (lo E[gamma^(T_F-1)] + extra E[gamma^(T_F-1); T_F <= tau]) / (1 - E[gamma^T_F])

Why: under TBR(tau') and TBI(tau') nothing acts before step ``tau'`` (TBI's first inspection comes in
step ``tau'`` after the move), so a cycle follows the unmaintained path and ends at ``L <= T_F``, with
a corrective replacement (``L = T_F``) whenever ``T_F <= tau'``, in particular when ``T_F <= tau``. Each
cycle ends with one replacement costing at least ``c_min`` (PM, whatever the state; an inspection that
reports a defect included, false alarms too) or ``C_C`` (CM), and inspection and operating costs are
``>= 0``. So ``ECC >= lo + extra F(tau)`` and ``ECL <= E[T_F]``; discounted, the replacement of a cycle
is paid at weight ``gamma^(L-1) >= gamma^(T_F-1)`` and ``1 - E[gamma^L] <= 1 - E[gamma^T_F]``, and
``V = ECC_gamma / (1 - E[gamma^L])``. Imperfect inspection changes none of this. If run-to-failure is
optimal the bound never triggers and the search ends at ``tau_max`` (reported in ``stop_reason``).

eta (exact search). CBR1 replaces iff the most likely label is a fault and ``p_max > eta``; CBR2
inspects iff ``p_max < eta``. As ``eta`` moves, the action of a bank row changes only when ``eta``
crosses that row's ``p_max``, so the exact objective (i.i.d. or persistent) is piecewise constant in
``eta`` with breakpoints at the sorted distinct ``p_max`` values ``v_1 < ... < v_k`` (for CBR1 only the
rows whose most likely label is a fault). The pieces are ``(0, v_1), [v_1, v_2), ..., [v_k, 1]`` for
CBR1 and ``(0, v_1], (v_1, v_2], ..., (v_k, 1]`` for CBR2; one interior point of each is evaluated
(the shortest decimal inside it), which finds the global optimum over ``(0, 1]`` exactly. All pieces
are evaluated at once on the memoryless chain (:func:`_memoryless_curve`, batched dense solves); the
reported optimum is re-evaluated by :func:`~cbm_pomdp.evaluation.exact.evaluate_exact`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import Evaluation, bound_bank, chain_conditions, evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.policies.heuristics import CBR1, CBR2, TBI, TBR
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


def _columns(problem: CBMProblem) -> tuple[str, ...]:
    """The evaluation columns of a curve: ``operating`` with operating costs, ``value`` when discounted."""
    cols = _EVAL_COLUMNS + (("operating",) if problem.operating.any() else ())
    return cols + (("value",) if problem.discount is not None else ())


def _row(ev: Evaluation, problem: CBMProblem) -> dict[str, float]:
    return {k: getattr(ev, k) for k in _columns(problem)}


def _tau_bounds(problem: CBMProblem):
    """A generator of ``LB(tau)`` for tau = 1, 2, ... (module docstring) and the objective's symbol."""
    m = problem.n_alive
    P, pf = problem.Pa[:, :m], problem.p_fail
    c_min = float(np.min(problem.c_p))
    lo, extra = min(c_min, problem.c_c), max(problem.c_c - c_min, 0.0)
    g = problem.discount

    def bounds():
        x = np.zeros(m)
        x[0] = 1.0  # P(alive in state s after t steps), unmaintained
        acc, w = 0.0, 1.0  # F(tau), or E[gamma^(T_F-1); T_F <= tau]; w = gamma^(t-1)
        if g is None:
            mean = problem.mean_life
            while True:
                acc += float(x @ pf)
                x = x @ P
                yield (lo + extra * acc) / mean
        e_tf = float(g * np.linalg.solve(np.eye(m) - g * P.T, np.eye(m)[0]) @ pf)  # E[gamma^T_F]
        while True:
            acc += w * float(x @ pf)
            x = x @ P
            w *= g
            yield (lo * e_tf / g + extra * acc) / (1.0 - e_tf)

    return bounds(), "g" if g is None else "V"


def _optimize_tau(problem: CBMProblem, kind: str, tau_max: int, progress: bool = False) -> OptimizeResult:
    from cbm_common.progress import progress_bar

    cls = TBR if kind == "tbr" else TBI
    bounds, which = _tau_bounds(problem)
    rows, best, best_ev = [], None, None
    reason = f"reached tau_max={tau_max} (run to failure may be optimal)"
    # the search stops at the bound, usually long before tau_max: the bar counts taus, its total is the cap
    bar = progress_bar(total=tau_max, enabled=progress, desc=f"optimising {kind.upper()} tau", unit="tau")
    try:
        for tau in range(1, tau_max + 1):
            bound = next(bounds)
            if best_ev is not None and bound >= best_ev.value:
                reason = f"lower bound {bound:.6g} on {which}(tau >= {tau}) >= best {best_ev.value:.6g}"
                break
            ev = evaluate_exact(problem, cls(tau))
            rows.append({"tau": tau, **_row(ev, problem)})
            if best_ev is None or ev.value < best_ev.value:
                best, best_ev = tau, ev
            bar.update()
            bar.set_postfix_str(f"best tau={best}, stops when the bound {bound:.4g} reaches {best_ev.value:.4g}",
                                refresh=False)
    finally:
        bar.close()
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


def _row_stats(bank: PosteriorBank) -> tuple[np.ndarray, np.ndarray]:
    """Per row: ``p_max`` and whether the most likely label (ties to the lower index) is a fault."""
    l_hat = np.argmax(bank.probs, axis=1)
    return bank.probs[np.arange(bank.n), l_hat], np.asarray(bank.fault_labels)[l_hat]


def eta_pieces(kind: str, bank: PosteriorBank) -> list[tuple[float, float]]:
    """The ``(lo, hi)`` pieces of (0, 1] on which CBR1/CBR2's action table is constant (see module)."""
    p_max, fault = _row_stats(bank)
    v = np.unique(p_max[fault] if kind == "cbr1" else p_max)
    edges = [0.0, *v.tolist()]
    if edges[-1] < 1.0:
        edges.append(1.0)
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    if kind == "cbr1" and v.size and v[-1] >= 1.0:
        pieces.append((1.0, 1.0))  # [1, 1]: no replacement at all
    return pieces


def _weight_above(values: np.ndarray, w: np.ndarray, etas: np.ndarray, side: str) -> np.ndarray:
    """``sum(w[values > eta])`` (side "right") or ``sum(w[values >= eta])`` (side "left") for every eta."""
    order = np.argsort(values, kind="stable")
    v, cw = values[order], np.r_[0.0, np.cumsum(w[order])]
    return cw[-1] - cw[np.searchsorted(v, etas, side=side)]


#: Most matrix entries one batch of :func:`_memoryless_curve` holds (about 64 MB).
_BATCH_ENTRIES = 8_000_000


def _memoryless_curve(problem: CBMProblem, kind: str, bank: PosteriorBank, persistent: bool,
                      etas: np.ndarray) -> dict[str, np.ndarray]:
    """Exact figures of CBR1/CBR2 at every ``etas`` at once, on the memoryless chain of
    :mod:`cbm_pomdp.evaluation.exact` (one condition per state or defect, no age).

    Per condition ``k`` the action probabilities are weighted counts of its rows, read off sorted
    ``p_max``; with ``cont_k`` the probability of going on after entering ``k`` (NONE, or IN that
    reports nothing), ``Q = T[:, :K] diag(cont)`` and the visits ``x = e_new (I - Q)^{-1}`` (discounted:
    ``I - gamma Q``) give the figures as in ``evaluate_tables``; the solves are batched over ``etas``.
    """
    if persistent:
        bank.require_defects()
    cond = chain_conditions(problem, bank, persistent)
    st, T = cond.state, cond.T
    p_max, fault = _row_stats(bank)
    n_pts, K = len(etas), len(st)
    p_pm, p_in = np.zeros((n_pts, K)), np.zeros((n_pts, K))
    for k, (r, w) in enumerate(zip(cond.rows, cond.weights, strict=True)):
        if not len(r):
            continue  # a state without rows: unreachable, it continues
        f = fault[r]
        w = np.ones(len(r)) if bank.weights is None else w  # counts / rows: exact frequencies unweighted
        tot = w.sum()
        if kind == "cbr1":  # PM iff the label is a fault and p_max > eta
            p_pm[:, k] = _weight_above(p_max[r][f], w[f], etas, "right") / tot
        else:  # IN iff p_max < eta; otherwise PM iff the label is a fault
            p_in[:, k] = (tot - _weight_above(p_max[r], w, etas, "left")) / tot
            p_pm[:, k] = _weight_above(p_max[r][f], w[f], etas, "left") / tot
    p_none = 1.0 - p_pm - p_in
    det = problem.detection[st][None, :]
    cont = p_none + p_in * (1.0 - det)
    end_pm = p_pm + p_in * det
    Tk = T[:, :K]
    r_cm, r_op = T[:, K], Tk @ problem.operating[st]
    r_pm, r_in = end_pm @ Tk.T, p_in @ Tk.T  # (n_pts, K)
    r_cost = problem.c_c * r_cm + (end_pm * problem.c_p[st][None, :]) @ Tk.T + problem.c_i * r_in + r_op
    gammas = (1.0,) if problem.discount is None else (1.0, problem.discount)
    visits = [np.empty((n_pts, K)) for _ in gammas]
    step = max(1, _BATCH_ENTRIES // (K * K))
    eye = np.eye(K)
    for a in range(0, n_pts, step):
        Q = Tk[None, :, :] * cont[a:a + step, None, :]
        rhs = np.broadcast_to(eye[0][:, None], (len(Q), K, 1))
        for x, g in zip(visits, gammas, strict=True):
            x[a:a + step] = np.linalg.solve(eye[None] - g * np.swapaxes(Q, 1, 2), rhs)[:, :, 0]
    x = visits[0]
    ecl = x.sum(axis=1)
    cm, pm, insp = x @ r_cm, (x * r_pm).sum(axis=1), (x * r_in).sum(axis=1)
    ecc = (x * r_cost).sum(axis=1)
    out = {"cost_rate": ecc / ecl, "ecc": ecc, "ecl": ecl, "inspections": insp, "preventive": pm, "corrective": cm}
    if problem.operating.any():
        out["operating"] = x @ r_op
    if problem.discount is not None:
        xg, g = visits[1], problem.discount
        out["value"] = (xg * r_cost).sum(axis=1) / (1.0 - g * (xg @ r_cm + (xg * r_pm).sum(axis=1)))
    return out


def _optimize_eta(problem: CBMProblem, kind: str, bank: PosteriorBank, persistent: bool) -> OptimizeResult:
    cls = CBR1 if kind == "cbr1" else CBR2
    pieces = eta_pieces(kind, bank)
    etas = np.array([_shortest_inside(lo, hi) for lo, hi in pieces])
    figures = _memoryless_curve(problem, kind, bank, persistent, etas)
    curve = pd.DataFrame({"eta": etas, "eta_lo": [p[0] for p in pieces], "eta_hi": [p[1] for p in pieces],
                          **figures})
    j = int(np.argmin(figures.get("value", figures["cost_rate"])))  # first minimum: the smallest optimal eta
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
    progress: bool = False,
) -> OptimizeResult:
    """Optimal parameter of the policy family ``kind`` (exact cost rates; see the module docstring).

    Parameters
    ----------
    problem:
        The maintenance problem.
    kind:
        ``"tbr"``, ``"tbi"`` (integer tau >= 1) or ``"cbr1"``, ``"cbr2"`` (eta in (0, 1]).
    bank:
        Observation source of CBR1/CBR2 (default: the embedded bank), bound to the problem here if it is
        not yet; TBR/TBI ignore it.
    persistent:
        Defect-persistent observations for CBR1/CBR2.
    tau_max:
        Largest tau tried if the stopping rule has not ended the search before.
    progress:
        TBR/TBI: a bar on stderr counting the taus tried (:func:`cbm_common.progress.progress_bar`:
        shown on a terminal only).
    """
    k = str(kind).strip().lower()
    if k not in OPTIMIZE_KINDS:
        raise InputError("policy", kind, f"cannot optimise this policy (choose from {', '.join(OPTIMIZE_KINDS)})")
    if k in ("tbr", "tbi"):
        if isinstance(tau_max, bool) or not isinstance(tau_max, (int, np.integer)) or tau_max < 1:
            raise InputError("tau_max", tau_max, "must be an integer >= 1")
        return _optimize_tau(problem, k, int(tau_max), bool(progress))
    return _optimize_eta(problem, k, bound_bank(problem, bank), persistent)


