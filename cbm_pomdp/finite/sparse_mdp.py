"""Finite (semi-)MDPs in flat row form: the model, exact policy evaluation and certified bounds.

:class:`SparseMDP` holds one row per available (state, action) pair: the row's state, action label,
cost (minimised), duration ``tau`` (periods; 0 for an instantaneous action such as the CBM
inspection) and next-state distribution (a ``scipy.sparse`` CSR matrix). This module has what does
not need an LP solver; the occupation-measure LPs that use it are in :mod:`cbm_pomdp.finite.lp_mdp`, whose
docstring states the math.

* :func:`check_renewal`: whether every stationary policy reaches a renewal state with probability 1
  (greatest fixed point of the states a policy can keep away from it), so the MDP is unichain.
* :func:`evaluate_average` / :func:`evaluate_discounted`: exact evaluation of a deterministic policy
  by a sparse linear solve (``g tau + h = c + P h`` with ``h(renewal) = 0``, resp.
  ``v = (I - discount P) ^-1 c``); :func:`cesaro_gain` the multichain gain ``P* c`` (dense).
* :func:`average_certificate`: for any bias ``h``, ``min_rows (c + P h - h(s)) / tau`` over
  ``tau > 0`` (after lowering ``h`` so that instantaneous rows satisfy ``h(s) <= c + P h``) is a
  lower bound on the optimal gain, whatever the tolerance ``h`` was computed with.
* policy-iteration repairs of a policy read off an interior-point solution (unichain:
  :func:`_improve_average`; multichain, Puterman 1994 section 9.2: :func:`_multichain_pi`), each
  stopped after :data:`_MAX_PI_STEPS` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from cbm_common import InputError

__all__ = [
    "MDPPolicy",
    "SparseMDP",
    "average_certificate",
    "cesaro_gain",
    "check_renewal",
    "evaluate_average",
    "evaluate_discounted",
]

#: Relative tolerance for accepting the extracted policy as LP-optimal.
POLICY_TOL = 1e-7
_MAX_PI_STEPS = 50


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
