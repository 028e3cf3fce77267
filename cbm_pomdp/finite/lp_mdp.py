"""Linear programs for finite MDPs (average cost and discounted), in cvxpy + Clarabel.

The model (:class:`SparseMDP`, in :mod:`cbm_pomdp.finite.sparse_mdp` with the exact policy evaluation and
the certificates; re-exported here) is *flat*: one row per available (state, action) pair, so that
actions may differ between states and large models stay sparse. Row ``r`` has its state
``row_state[r]``, action label ``row_action[r]``, cost ``cost[r]`` (minimised; rewards are passed
negated, see ``sense``), duration ``tau[r]`` (periods; 1 for an ordinary MDP, 0 for an
instantaneous action such as the CBM inspection) and next-state distribution ``P[r, :]`` (a
``scipy.sparse`` CSR matrix of shape ``(n_rows, n_states)``). Every matrix of the LPs is built from
these arrays with sparse algebra (no Python loop over rows).

Average cost (semi-Markov, occupation measures; Puterman 1994, sections 8.8, 9.3, 11.4)
------------------------------------------------------------------------------------------
Unichain form, used when a *renewal state* ``r0`` is given and :func:`check_renewal` proves that
every stationary policy reaches it with probability 1 (then every policy has a single recurrent
class, the one containing ``r0``)::

    min  c.x   s.t.  sum_{a} x(j, a) - sum_{rows} P(j | row) x(row) = 0   for j != r0
                     tau.x = 1,   x >= 0.

``x(row)`` is the long-run number of times the row is used per period, so ``c.x`` is the cost per
period ``g*``. (The balance equation of ``r0`` is implied by the others and dropped; this fixes the
bias at ``h(r0) = 0``.) The dual variables give ``(g, h)`` of ``g tau + h(s) <= c + P h``.

Multichain form (no renewal state, or the check fails; ``tau`` must then be 1): the dual LP of
Puterman's Theorem 9.3.8 with weights ``alpha > 0``::

    min  c.x   s.t.  E x = 0,   D x + E y = alpha,   x, y >= 0,

``E = D - P^T`` (``D`` the row-to-state incidence). Its optimum is ``alpha . g*`` and its duals give
the optimal gain vector ``g*(s)``.

Discounted (``tau`` = 1)::

    min  c.x   s.t.  sum_a x(j, a) - discount * sum_{rows} P(j | row) x(row) = alpha_j,   x >= 0,

optimum ``alpha . v*``; the duals are ``v*``.

Reading the policy off the solution
-----------------------------------
In each state the row with the largest occupation ``x`` (multichain: ``x``, then ``y`` where ``x``
vanishes) is chosen. States with (numerically) zero occupation take the greedy row of the dual
values (``argmin c - g tau + P h``, resp. ``c + discount P v``). The policy is then evaluated
exactly (sparse linear solve); if it is worse than the LP value by more than the tolerance,
policy-iteration steps improve it (rarely more than zero or one).

Certified bounds (independent of the interior-point tolerance)
--------------------------------------------------------------
* upper: the exact cost of the extracted policy;
* lower, average cost: for any ``h``, ``min_rows (c + P h - h(s)) / tau`` (over ``tau > 0``,
  after lowering ``h`` so that the instantaneous rows satisfy ``h(s) <= c + P h``) is a lower bound
  on ``g*``: summing ``c - g tau + P h - h >= 0`` against any policy's occupation measure gives
  ``cost >= g * time``. The LP's ``h`` makes it tight to the solver's tolerance.
* lower, discounted: with ``delta = max_rows (v(s) - c - discount P v)_+``,
  ``v - delta / (1 - discount)`` is a sub-solution, hence below ``v*``.

A status other than optimal is returned as such (``Status.INACCURATE``, ``INFEASIBLE`` or ``ERROR``
with ``value = nan`` and no policy); it is never read as a result.

Why our own code: cvxpy is the modelling layer; no package builds occupation-measure LPs from a
sparse flat MDP with instantaneous actions, policy read-off and certificates (mdptoolbox's LP is
dense, discounted only and needs cvxopt).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.finite.sparse_mdp import (  # the model and exact evaluation; re-exported (public API of this module)
    _MAX_PI_STEPS,
    POLICY_TOL,
    MDPPolicy,
    SparseMDP,
    _argmax_rows,
    _check_instant_acyclic,
    _improve_average,
    _multichain_pi,
    average_certificate,
    cesaro_gain,
    check_renewal,
    evaluate_average,
    evaluate_discounted,
)
from cbm_pomdp.results import CBMWarning, SolveResult, Status

__all__ = [
    "MDPPolicy",
    "SparseMDP",
    "average_certificate",
    "average_cost_lp",
    "cesaro_gain",
    "check_renewal",
    "discounted_lp",
    "evaluate_average",
    "evaluate_discounted",
]

#: Occupation below this (times the largest) counts as zero when reading the policy.
OCC_TOL = 1e-9
#: Largest state count for which the multichain policy is verified by a dense Cesaro limit.
DENSE_EVAL_MAX = 2000


@dataclass(frozen=True)
class _LPOut:
    status: Status
    message: str
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    duals: tuple = ()
    objective: float = math.nan
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------- LP back end
def _status_of(status: str) -> Status:
    import cvxpy as cp

    if status == cp.OPTIMAL:
        return Status.OPTIMAL
    if status in (cp.OPTIMAL_INACCURATE, cp.USER_LIMIT):
        return Status.INACCURATE
    if status in (cp.INFEASIBLE, cp.UNBOUNDED, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED_INACCURATE):
        return Status.INFEASIBLE
    return Status.ERROR


def _solve(build, solver_opts: dict | None) -> _LPOut:
    """Build (``build()`` -> problem, primal vars, constraints) and solve with Clarabel."""
    import cvxpy as cp

    t0 = time.perf_counter()
    prob, xs, cons = build()
    opts = {"solver": cp.CLARABEL}
    opts.update(solver_opts or {})
    try:
        with warnings.catch_warnings():  # an inaccurate solve is reported through the status instead
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            prob.solve(**opts)
    except cp.error.SolverError as exc:
        return _LPOut(Status.ERROR, f"Clarabel failed: {exc}", seconds=time.perf_counter() - t0)
    status = _status_of(prob.status)
    dt = time.perf_counter() - t0
    stats = prob.solver_stats
    extra = {"solver": "CLARABEL", "cvxpy_status": prob.status,
             "solver_iterations": int(getattr(stats, "num_iters", 0) or 0)}
    if status != Status.OPTIMAL:
        return _LPOut(status, f"LP status {prob.status!r}", seconds=dt, extra=extra)
    vals = [np.asarray(v.value, dtype=float) for v in xs]
    duals = tuple(-np.atleast_1d(np.asarray(c.dual_value, dtype=float)) for c in cons)
    return _LPOut(status, f"LP {prob.status}", vals[0], vals[1] if len(vals) > 1 else None, duals,
                  float(prob.value), dt, extra)


# ---------------------------------------------------------------------- average cost
def average_cost_lp(
    mdp: SparseMDP,
    renewal: int | None = None,
    weights: np.ndarray | None = None,
    solver_opts: dict | None = None,
    method: str = "lp-mdp",
) -> SolveResult:
    """Optimal average cost per period of ``mdp`` by the occupation-measure LP.

    Parameters
    ----------
    mdp:
        The model (costs are minimised).
    renewal:
        A state that every policy reaches with probability 1 (checked by :func:`check_renewal`);
        gives the unichain LP, certified bounds and ``g`` independent of the start. Without it
        (or if the check fails) the multichain LP is solved (requires ``tau == 1``).
    weights:
        ``(S,)`` start distribution for the multichain value ``weights . g*`` (default uniform).

    Returns
    -------
    SolveResult
        ``value`` = the LP optimum (``weights . g*`` for multichain), ``lower``/``upper`` the
        certificates (unichain only), ``policy`` an :class:`MDPPolicy`; ``extra`` holds ``gain``
        (``(S,)``), ``bias``, ``occupation``, ``unichain``, ``lp_seconds``.
    """
    t0 = time.perf_counter()
    _check_instant_acyclic(mdp)
    unichain = renewal is not None and check_renewal(mdp, int(renewal))
    if unichain:
        out = _average_unichain(mdp, int(renewal), solver_opts)
    else:
        if np.any(mdp.tau != 1):
            raise InputError("mdp.tau", "non-unit", "the multichain LP needs tau = 1 (give a valid renewal state)")
        out = _average_multichain(mdp, weights, solver_opts)
    base = {"unichain": unichain, "lp_seconds": out.seconds, "n_states": mdp.n_states, "n_rows": mdp.n_rows,
            "nnz": int(mdp.P.nnz), **out.extra}
    if out.status != Status.OPTIMAL:
        return SolveResult(out.status, out.message, None, math.nan, method=method,
                           wall_time_s=time.perf_counter() - t0, extra=base)
    if unichain:
        r0 = int(renewal)
        g_lp = out.objective
        h = np.zeros(mdp.n_states)
        keep = np.arange(mdp.n_states) != r0
        h[keep] = out.duals[0]
        rows = _argmax_rows(mdp, out.x)
        occ = np.bincount(mdp.row_state, weights=out.x, minlength=mdp.n_states)
        cold = occ <= OCC_TOL * max(occ.max(), 1e-300)
        if cold.any():
            q = mdp.cost - g_lp * mdp.tau + mdp.P @ h
            rows[cold] = _argmax_rows(mdp, -q)[cold]
        upper, h_pi, rows, n_pi = _improve_average(mdp, rows, r0, g_lp)
        lower = max(average_certificate(mdp, h), average_certificate(mdp, h_pi))
        gain = np.full(mdp.n_states, g_lp)
        base.update(gain=gain, bias=h, occupation=out.x, policy_iterations=n_pi)
        pol = MDPPolicy(rows, mdp.row_action[rows])
        return SolveResult(Status.OPTIMAL, "optimal (unichain LP)", pol, g_lp, lower, upper, method, n_pi,
                           time.perf_counter() - t0, extra=base)
    x, y = out.x, out.y
    gain, h = out.duals[1], out.duals[0]
    occ = np.bincount(mdp.row_state, weights=x, minlength=mdp.n_states)
    rows = _argmax_rows(mdp, x)
    # a state counts as recurrent when it has occupation and its chosen row is tight in the dual
    # (an interior-point solution leaves ~1e-8 on suboptimal rows)
    slack = mdp.cost - gain[mdp.row_state] + mdp.P @ h - h[mdp.row_state]
    tight = np.abs(slack[rows]) <= 1e-6 * max(1.0, np.abs(mdp.cost).max())
    cold = (occ <= OCC_TOL * max(occ.max(), 1e-300)) | ~tight
    # transient states: the row carrying the most transient flow *out* of the state (a self-loop's y
    # is a free variable of the LP and carries none)
    stay = np.asarray(mdp.P[np.arange(mdp.n_rows), mdp.row_state]).ravel()
    rows[cold] = _argmax_rows(mdp, y * (1.0 - stay))[cold]
    base.update(gain=gain, bias=h, occupation=x)
    pol = MDPPolicy(rows, mdp.row_action[rows])
    upper, message = math.nan, "optimal (multichain LP)"
    if mdp.n_states <= DENSE_EVAL_MAX:
        w = _weights(mdp, weights, positive=False)
        rows, g_pol, n_pi = _multichain_pi(mdp, rows)
        pol = MDPPolicy(rows, mdp.row_action[rows])
        base["policy_iterations"] = n_pi
        upper = float(w @ g_pol)
        base.update(policy_gain=g_pol, gain_lp=gain)
        if n_pi >= _MAX_PI_STEPS:
            message += f"; policy iteration stopped after {n_pi} steps (policy may be suboptimal)"
            warnings.warn(message, CBMWarning, stacklevel=2)
        else:  # policy iteration converged: the policy is optimal, its exact gain is g* (the duals of
            base["gain"] = g_pol  # transient states are only as accurate as the interior point)
    return SolveResult(Status.OPTIMAL, message, pol, out.objective, upper=upper, method=method,
                       wall_time_s=time.perf_counter() - t0, extra=base)


def _average_unichain(mdp: SparseMDP, r0: int, solver_opts: dict | None) -> _LPOut:
    import cvxpy as cp

    def build():
        E = (mdp.incidence() - mdp.P.T).tocsr()
        keep = np.arange(mdp.n_states) != r0
        x = cp.Variable(mdp.n_rows, nonneg=True)
        cons = [E[keep] @ x == 0, mdp.tau @ x == 1]
        return cp.Problem(cp.Minimize(mdp.cost @ x), cons), [x], cons

    return _solve(build, solver_opts)


def _average_multichain(mdp: SparseMDP, weights: np.ndarray | None, solver_opts: dict | None) -> _LPOut:
    import cvxpy as cp

    alpha = _weights(mdp, weights, positive=True)

    def build():
        D = mdp.incidence()
        E = (D - mdp.P.T).tocsr()
        x = cp.Variable(mdp.n_rows, nonneg=True)
        y = cp.Variable(mdp.n_rows, nonneg=True)
        cons = [E @ x == 0, D @ x + E @ y == alpha]
        return cp.Problem(cp.Minimize(mdp.cost @ x), cons), [x, y], cons

    return _solve(build, solver_opts)


def _weights(mdp: SparseMDP, weights: np.ndarray | None, positive: bool) -> np.ndarray:
    S = mdp.n_states
    if weights is None:
        return np.full(S, 1.0 / S)
    w = np.asarray(weights, dtype=float)
    if w.shape != (S,) or not np.all(np.isfinite(w)) or w.min() < 0 or abs(w.sum() - 1) > 1e-9:
        raise InputError("weights", w.tolist() if w.size < 20 else w.shape, "must be a distribution over states")
    if positive and w.min() <= 0:
        w = 0.5 * w + 0.5 / S  # every state needs weight to receive a policy; value reported from the gain
    return w


# ---------------------------------------------------------------------- discounted
def discounted_lp(
    mdp: SparseMDP,
    discount: float,
    weights: np.ndarray | None = None,
    solver_opts: dict | None = None,
    method: str = "lp-mdp",
) -> SolveResult:
    """Optimal discounted cost by the occupation-measure LP (``tau`` must be 1).

    ``value`` is ``weights . v*`` (default weights uniform); ``lower`` a certified sub-solution,
    ``upper`` the exact cost of the extracted policy, both weighted by ``weights``; ``extra['values']``
    is ``v*`` ``(S,)`` from the duals, ``extra['policy_values']`` the policy's cost vector.
    """
    t0 = time.perf_counter()
    d = float(discount)
    if not 0.0 <= d < 1.0:
        raise InputError("discount", discount, "the discounted LP needs 0 <= discount < 1 (use the average-cost LP)")
    if np.any(mdp.tau != 1):
        raise InputError("mdp.tau", "non-unit", "the discounted LP needs tau = 1")
    alpha_report = _weights(mdp, weights, positive=False)
    alpha = _weights(mdp, weights, positive=True)
    import cvxpy as cp

    def build():
        E = (mdp.incidence() - d * mdp.P.T).tocsr()
        x = cp.Variable(mdp.n_rows, nonneg=True)
        cons = [E @ x == alpha]
        return cp.Problem(cp.Minimize(mdp.cost @ x), cons), [x], cons

    out = _solve(build, solver_opts)
    base = {"lp_seconds": out.seconds, "n_states": mdp.n_states, "n_rows": mdp.n_rows, "nnz": int(mdp.P.nnz),
            "discount": d, **out.extra}
    if out.status != Status.OPTIMAL:
        return SolveResult(out.status, out.message, None, math.nan, method=method,
                           wall_time_s=time.perf_counter() - t0, extra=base)
    v = out.duals[0]
    rows = _argmax_rows(mdp, out.x)
    occ = np.bincount(mdp.row_state, weights=out.x, minlength=mdp.n_states)
    cold = occ <= OCC_TOL * max(occ.max(), 1e-300)
    q = mdp.cost + d * (mdp.P @ v)
    rows[cold] = _argmax_rows(mdp, -q)[cold]
    v_pi = evaluate_discounted(mdp, rows, d)
    n_pi = 0
    while alpha @ v_pi > alpha @ v + POLICY_TOL * max(1.0, abs(alpha @ v)) and n_pi < _MAX_PI_STEPS:
        q = mdp.cost + d * (mdp.P @ v_pi)
        best = _argmax_rows(mdp, -q)
        better = q[best] < q[rows] - 1e-12 * max(1.0, np.abs(q).max())
        if not better.any():
            break
        rows = np.where(better, best, rows)
        v_pi = evaluate_discounted(mdp, rows, d)
        n_pi += 1
    delta = max(0.0, float(np.max(v[mdp.row_state] - mdp.cost - d * (mdp.P @ v))))
    v_lo = v - delta / (1.0 - d)
    base.update(values=v, policy_values=v_pi, occupation=out.x, policy_iterations=n_pi)
    pol = MDPPolicy(rows, mdp.row_action[rows])
    return SolveResult(Status.OPTIMAL, "optimal (discounted LP)", pol, float(alpha_report @ v),
                       float(alpha_report @ v_lo), float(alpha_report @ v_pi), method, n_pi,
                       time.perf_counter() - t0, extra=base)


def _dense_mdp_lp(
    P: np.ndarray,
    r: np.ndarray,
    discount: float | None = None,
    sense: str = "cost",
    start: np.ndarray | None = None,
    solver_opts: dict | None = None,
) -> SolveResult:
    """Convenience front end for dense arrays ``P[a, s, s']`` ``(A, S, S)`` and ``r[a, s]`` ``(A, S)``.

    ``sense="reward"`` maximises ``r`` (the LP minimises ``-r``; values, bounds and the policy are
    reported in the reward sense, so ``lower``/``upper`` swap). ``discount=None`` or ``1`` solves the
    average criterion (multichain LP, weights ``start``), otherwise the discounted LP weighted by
    ``start`` (default uniform).
    """
    if sense not in ("cost", "reward"):
        raise InputError("sense", sense, "must be 'cost' or 'reward'")
    sign = 1.0 if sense == "cost" else -1.0
    mdp = SparseMDP.from_arrays(P, sign * np.asarray(r, dtype=float))
    if discount is None or float(discount) >= 1.0:
        res = average_cost_lp(mdp, weights=start, solver_opts=solver_opts)
        if res.success:
            w = _weights(mdp, start, positive=False)
            res = _with(res, value=float(w @ res.extra["gain"]))
    else:
        res = discounted_lp(mdp, float(discount), weights=start, solver_opts=solver_opts)
    return res if sign > 0 else _flip(res)


def _with(res: SolveResult, **changes: Any) -> SolveResult:
    from dataclasses import replace

    return replace(res, **changes)


def _flip(res: SolveResult) -> SolveResult:
    """A cost-sense result reported in the reward sense (values negated, bounds swapped)."""
    extra = dict(res.extra)
    for k in ("gain", "bias", "values", "policy_values"):
        if k in extra:
            extra[k] = -np.asarray(extra[k])
    return _with(res, value=-res.value, lower=-res.upper, upper=-res.lower, extra=extra)
