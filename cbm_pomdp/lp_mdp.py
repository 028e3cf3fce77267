"""Linear programs for finite MDPs (average cost and discounted), in cvxpy + Clarabel.

The model (:class:`SparseMDP`) is *flat*: one row per available (state, action) pair, so that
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
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cbm_common import InputError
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
    "solve_mdp_lp",
]

#: Relative tolerance for accepting the extracted policy as LP-optimal.
POLICY_TOL = 1e-7
#: Occupation below this (times the largest) counts as zero when reading the policy.
OCC_TOL = 1e-9
_MAX_PI_STEPS = 50
#: Largest state count for which the multichain policy is verified by a dense Cesaro limit.
DENSE_EVAL_MAX = 2000


@dataclass(frozen=True, eq=False)
class SparseMDP:
    """A finite (semi-)MDP in flat row form (see the module docstring).

    Attributes
    ----------
    n_states:
        Number of states ``S``.
    row_state:
        ``(n_rows,)`` int, the state of each row (every state needs at least one row).
    row_action:
        ``(n_rows,)`` int, the action label of each row (for reporting and the policy).
    P:
        ``(n_rows, S)`` CSR matrix, rows sum to 1.
    cost:
        ``(n_rows,)`` cost of a row (minimised).
    tau:
        ``(n_rows,)`` duration of a row in periods (>= 0; default 1).
    action_names:
        Optional names of the action labels.
    """

    n_states: int
    row_state: np.ndarray
    row_action: np.ndarray
    P: sp.csr_matrix
    cost: np.ndarray
    tau: np.ndarray | None = None
    action_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        S = int(self.n_states)
        rs = np.asarray(self.row_state, dtype=np.int64)
        ra = np.asarray(self.row_action, dtype=np.int64)
        n = rs.shape[0]
        P = sp.csr_matrix(self.P, dtype=float)
        P.sum_duplicates()
        c = np.asarray(self.cost, dtype=float)
        tau = np.ones(n) if self.tau is None else np.asarray(self.tau, dtype=float)
        if S < 1 or n < 1:
            raise InputError("mdp", (S, n), "needs at least one state and one row")
        for name, arr in (("row_action", ra), ("cost", c), ("tau", tau)):
            if arr.shape != (n,):
                raise InputError(f"mdp.{name}", arr.shape, f"must have shape ({n},) like row_state")
        if P.shape != (n, S):
            raise InputError("mdp.P", P.shape, f"must have shape (n_rows, n_states) = ({n}, {S})")
        if rs.min() < 0 or rs.max() >= S:
            raise InputError("mdp.row_state", int(rs.max()), f"must index states 0..{S - 1}")
        missing = np.flatnonzero(np.bincount(rs, minlength=S) == 0)
        if missing.size:
            raise InputError("mdp.row_state", int(missing[0]), "every state needs at least one row")
        if not np.all(np.isfinite(c)):
            raise InputError("mdp.cost", "non-finite", "costs must be finite")
        if not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise InputError("mdp.tau", float(tau.min()), "durations must be finite and >= 0")
        if P.nnz and (not np.all(np.isfinite(P.data)) or P.data.min() < 0):
            raise InputError("mdp.P", float(P.data.min()), "transition probabilities must be >= 0")
        sums = np.asarray(P.sum(axis=1)).ravel()
        bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-9)
        if bad.size:
            raise InputError(f"mdp.P[row {bad[0]}]", float(sums[bad[0]]), "row must sum to 1")
        for name, arr in (("row_state", rs), ("row_action", ra), ("cost", c), ("tau", tau)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "n_states", S)

    @classmethod
    def from_arrays(cls, P: np.ndarray, cost: np.ndarray, available: np.ndarray | None = None,
                    action_names: tuple[str, ...] = ()) -> SparseMDP:
        """From dense ``P[a, s, s']`` ``(A, S, S)`` and ``cost[a, s]`` ``(A, S)``.

        ``available[a, s]`` (bool, optional) removes unavailable pairs; rows are ordered by state, then action.
        """
        P = np.asarray(P, dtype=float)
        cost = np.asarray(cost, dtype=float)
        if P.ndim != 3 or P.shape[1] != P.shape[2]:
            raise InputError("P", P.shape, "must have shape (A, S, S)")
        A, S = P.shape[:2]
        if cost.shape != (A, S):
            raise InputError("cost", cost.shape, f"must have shape (A, S) = ({A}, {S})")
        av = np.ones((A, S), dtype=bool) if available is None else np.asarray(available, dtype=bool)
        s_idx, a_idx = np.nonzero(av.T)  # ordered by state, then action
        return cls(S, s_idx, a_idx, sp.csr_matrix(P[a_idx, s_idx]), cost[a_idx, s_idx], None, action_names)

    @property
    def n_rows(self) -> int:
        return int(self.row_state.shape[0])

    def incidence(self) -> sp.csr_matrix:
        """``(S, n_rows)`` matrix ``D[j, row] = 1`` if the row belongs to state ``j``."""
        n = self.n_rows
        return sp.csr_matrix((np.ones(n), (self.row_state, np.arange(n))), shape=(self.n_states, n))

    def policy_matrix(self, rows: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
        """``(P_pi (S, S), c_pi (S,), tau_pi (S,))`` of the deterministic policy choosing ``rows[s]``."""
        rows = np.asarray(rows, dtype=np.int64)
        return self.P[rows], self.cost[rows], self.tau[rows]


@dataclass(frozen=True)
class MDPPolicy:
    """A deterministic stationary policy of a :class:`SparseMDP`.

    ``rows[s]`` is the chosen row of state ``s``, ``actions[s]`` its action label.
    """

    rows: np.ndarray
    actions: np.ndarray
    name: str = "MDP-LP"

    def action(self, state: int) -> int:
        return int(self.actions[int(state)])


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


# ---------------------------------------------------------------------- structure checks
def check_renewal(mdp: SparseMDP, renewal: int) -> bool:
    """Whether every stationary policy reaches state ``renewal`` with probability 1 from every state.

    Computes the largest set ``W`` of states (``renewal`` excluded) that some policy can keep the
    process in forever: a state stays in ``W`` while it has a row whose whole support lies in ``W``
    (greatest fixed point, vectorised over rows). ``W`` empty is equivalent to the claim (a closed
    class avoiding ``renewal`` under some policy would lie in ``W``); it makes the MDP unichain.
    """
    S = mdp.n_states
    inW = np.ones(S, dtype=bool)
    inW[int(renewal)] = False
    support = mdp.P.copy()
    support.data[:] = 1.0
    while True:
        leak = support @ (~inW).astype(float)  # (n_rows,) successors outside W
        safe_row = (leak == 0) & inW[mdp.row_state]
        new = np.bincount(mdp.row_state, weights=safe_row, minlength=S) > 0
        if np.array_equal(new, inW):
            return not inW.any()
        inW = new


def _check_instant_acyclic(mdp: SparseMDP) -> None:
    """Instantaneous rows (``tau = 0``) must not form a cycle (it would take no time)."""
    zero = mdp.tau == 0
    if not zero.any():
        return
    from scipy.sparse.csgraph import connected_components

    G = (mdp.incidence()[:, zero] @ mdp.P[zero]).tocsr()
    G.data[:] = 1.0
    if G.diagonal().any():
        raise InputError("mdp.tau", 0, "an instantaneous row (tau = 0) loops back to its own state")
    n_comp, labels = connected_components(G, directed=True, connection="strong")
    if n_comp < mdp.n_states:
        raise InputError("mdp.tau", 0, "instantaneous rows (tau = 0) form a cycle")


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


def _argmax_rows(mdp: SparseMDP, score: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Per state, the row of largest ``score`` (``-inf`` where ``mask`` is False); ``(S,)`` row indices."""
    s = np.where(mask, score, -np.inf) if mask is not None else np.asarray(score, dtype=float)
    order = np.lexsort((-s, mdp.row_state))  # by state, best score first
    first = np.ones(len(order), dtype=bool)
    first[1:] = mdp.row_state[order][1:] != mdp.row_state[order][:-1]
    out = np.empty(mdp.n_states, dtype=np.int64)
    out[mdp.row_state[order][first]] = order[first]
    return out


def _state_max(mdp: SparseMDP, v: np.ndarray) -> np.ndarray:
    out = np.full(mdp.n_states, -np.inf)
    np.maximum.at(out, mdp.row_state, v)
    return out


def _state_min(mdp: SparseMDP, v: np.ndarray) -> np.ndarray:
    return -_state_max(mdp, -v)


# ---------------------------------------------------------------------- policy evaluation
def evaluate_average(mdp: SparseMDP, rows: np.ndarray, renewal: int) -> tuple[float, np.ndarray]:
    """Gain and bias ``(g, h)`` (``h(renewal) = 0``) of a unichain policy: ``g tau + h = c + P h``.

    Solves the sparse ``(S+1)`` system with unknowns ``h`` and ``g``; valid when ``renewal`` is
    recurrent under the policy (guaranteed after :func:`check_renewal`).
    """
    Pp, cp_, tp = mdp.policy_matrix(rows)
    S = mdp.n_states
    A = (sp.eye(S, format="csr") - Pp).tolil()
    A[:, renewal] = tp.reshape(-1, 1)  # column of h(renewal) = 0 replaced by g's column
    sol = spla.spsolve(A.tocsc(), cp_)
    g = float(sol[renewal])
    h = sol.copy()
    h[renewal] = 0.0
    return g, h


def evaluate_discounted(mdp: SparseMDP, rows: np.ndarray, discount: float) -> np.ndarray:
    """``(S,)`` discounted cost ``v = (I - discount P_pi)^-1 c_pi`` of a deterministic policy."""
    Pp, cp_, _ = mdp.policy_matrix(rows)
    S = mdp.n_states
    return np.atleast_1d(spla.spsolve((sp.eye(S, format="csc") - discount * Pp).tocsc(), cp_))


def _repair_instant(mdp: SparseMDP, h: np.ndarray) -> np.ndarray:
    """Lower ``h`` until every instantaneous row satisfies ``h(s) <= c + P h`` (acyclic: few passes)."""
    zero = np.flatnonzero(mdp.tau == 0)
    h = h.copy()
    for _ in range(mdp.n_states + 1):
        rhs = mdp.cost[zero] + mdp.P[zero] @ h
        st = mdp.row_state[zero]
        viol = rhs < h[st]
        if not viol.any():
            return h
        np.minimum.at(h, st[viol], rhs[viol])
    return h


def average_certificate(mdp: SparseMDP, h: np.ndarray) -> float:
    """A lower bound on the optimal gain from any bias vector ``h`` (module docstring)."""
    h = _repair_instant(mdp, h)
    pos = mdp.tau > 0
    ratio = (mdp.cost[pos] + mdp.P[pos] @ h - h[mdp.row_state[pos]]) / mdp.tau[pos]
    return float(ratio.min())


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


def _limiting_matrix(Pp: np.ndarray) -> np.ndarray:
    """Cesaro limit ``P*`` of a dense stochastic matrix (squaring the aperiodic ``(I + P) / 2``)."""
    M = 0.5 * (np.eye(len(Pp)) + Pp)
    for _ in range(64):
        M = M @ M
        M /= M.sum(axis=1, keepdims=True)
    return M


def cesaro_gain(mdp: SparseMDP, rows: np.ndarray) -> np.ndarray:
    """``(S,)`` gain ``P* c`` of a deterministic policy (dense)."""
    Pp, cp_, _ = mdp.policy_matrix(rows)
    return _limiting_matrix(Pp.toarray()) @ cp_


def _multichain_pi(mdp: SparseMDP, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Multichain policy iteration (Puterman 1994, section 9.2) from ``rows``; dense, exact evaluation.

    The read-off of an interior-point solution can leave a transient state on a row that does not
    lead to its best recurrent class; these steps repair it (usually zero or one step). Evaluation:
    ``g = P* c``, ``h = (I - P + P*)^-1 (I - P*) c`` (the deviation); improvement: first the rows
    minimising ``P g``, then among those the rows minimising ``c + P h``, keeping the current row on ties.
    """
    S = mdp.n_states
    Pd = mdp.P.toarray()
    scale = 1e-9 * max(1.0, float(np.abs(mdp.cost).max()))
    n = 0
    while True:
        Pp, c = Pd[rows], mdp.cost[rows]
        Ps = _limiting_matrix(Pp)
        g = Ps @ c
        h = np.linalg.solve(np.eye(S) - Pp + Ps, c - g)
        pg = Pd @ g
        best_pg = _state_min(mdp, pg)
        cand = pg <= best_pg[mdp.row_state] + scale
        new = rows.copy()
        worse = pg[rows] > best_pg + scale
        if worse.any():
            new[worse] = _argmax_rows(mdp, -pg, cand)[worse]
        else:
            q = mdp.cost + Pd @ h
            best_q = _argmax_rows(mdp, -q, cand)
            switch = q[best_q] < q[rows] - scale
            new[switch] = best_q[switch]
        if np.array_equal(new, rows) or n >= _MAX_PI_STEPS:
            return rows, g, n
        rows, n = new, n + 1


def _improve_average(mdp: SparseMDP, rows: np.ndarray, r0: int, g_lp: float):
    """Evaluate ``rows`` exactly; policy-iteration steps while it is worse than the LP value."""
    g, h = evaluate_average(mdp, rows, r0)
    n = 0
    while g > g_lp + POLICY_TOL * max(1.0, abs(g_lp)) and n < _MAX_PI_STEPS:
        q = mdp.cost - g * mdp.tau + mdp.P @ h
        cur = q[rows]
        best = _argmax_rows(mdp, -q)
        better = q[best] < cur - 1e-12 * max(1.0, np.abs(q).max())
        if not better.any():
            break
        rows = np.where(better, best, rows)
        g, h = evaluate_average(mdp, rows, r0)
        n += 1
    return g, h, rows, n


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


def solve_mdp_lp(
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
