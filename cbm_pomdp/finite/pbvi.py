"""Point-based value iteration with a lower and an upper bound, for finite POMDPs.

Why it is written here
----------------------
pomdp-py has exact VI (no pruning) and online MCTS only, and reaches SARSOP only through an external
binary; the MDP toolboxes are fully observed; pomdp-toolkit 0.0.4 has PBVI, Perseus, HSVI and FSVI but
rejects several classic files and certifies no bound (the landscape: ``docs/pomdp-solver.md``). The
backend is therefore a few hundred lines of vectorised numpy.

Math (maximisation of the reward ``R~ = sign * R``; see :class:`cbm_pomdp.finite.model.FinitePOMDP`)
-----------------------------------------------------------------------------------------------
Bellman operator at a belief b (``tau[a, o] = (b @ T[a]) * Z[a, :, o]`` is the *unnormalised*
successor; ``P(o | b, a) = sum(tau[a, o])``)::

    (H V)(b) = max_a  b . R~[a] + gamma * sum_o V(tau[a, o])

for any V that is positively homogeneous of degree 1 (alpha-vector sets and the sawtooth bound are).

* **Lower bound**: a set of alpha vectors, each the value of a conditional plan, so
  ``V_L(b) = max_k alpha_k . b <= V*(b)``. It starts from the blind policies ("always a":
  ``alpha_a = (I - gamma T[a])^-1 R~[a]``), or ``min R~ / (1 - gamma)`` for very large S. The point-based
  :func:`backup` at beliefs B picks, for each b, ``a`` and for each o the vector maximising
  ``alpha . tau[a, o]``, and returns ``alpha_b = R~[a] + gamma sum_o T[a] (Z[a, :, o] * alpha_{k(o)})``.
  :func:`perseus_stage` (Spaan and Vlassis 2005) backs up randomly chosen beliefs until every belief of
  B has improved, keeping the old best vector where a backup does not improve; hence ``V_L`` never
  decreases on B.
* **Upper bound**: the fast informed bound (:func:`fib`, Hauskrecht 2000) gives corner values
  ``v(s) = max_a Q_FIB(a, s)``; iterated from ``max R~ / (1 - gamma)`` its iterates decrease
  monotonically and each is a valid bound. The :func:`sawtooth` interpolation (Hauskrecht 2000, HSVI)
  combines the corners with point values ``(b_i, v_i)``::

      V_U(b) = b . v + min(0, min_i (v_i - b_i . v) * min_{s: b_i(s) > 0} b(s) / b_i(s))

  and :func:`upper_backup` ``(H V_U)(b_i)`` replaces ``v_i`` when lower: V_U never increases.
* **Belief expansion**: random-walk simulation from b0 (Perseus) seeds B; then each iteration runs
  HSVI-style trials (Smith and Simmons 2004): from b0, take the action greedy for V_U and the
  observation with the largest weighted excess ``P(o) ((V_U - V_L)(b') - gap * gamma**-(t+1))``, until
  no excess is positive. New beliefs (L1 distance > 1e-9 from B) join B; the trial's beliefs are
  backed up in reverse order; a Perseus stage and an upper sweep over B follow.

Stopping rules
--------------
After each iteration: ``CONVERGED`` when ``V_U(b0) - V_L(b0) <= gap`` (absolute, at the start belief);
``TIME_LIMIT`` when ``time_limit`` seconds have passed; ``MAX_ITER`` after ``max_iter`` iterations.
Only ``CONVERGED`` is certified; the others still return both (valid) bounds and never claim
convergence.

Reusing the machinery (for instance a gamma = 1 stochastic-shortest-path variant)
--------------------------------------------------------------------------------
:func:`backup`, :func:`perseus_stage`, :func:`prune`, :func:`fib`, :func:`sawtooth`,
:func:`upper_backup` and :func:`blind_lower_bound` take plain arrays (T may also be a list of scipy
sparse matrices, see :func:`transition_ops`) and any ``discount`` in [0, 1]. With ``discount = 1`` the
caller supplies valid starting bounds (the defaults ``R / (1 - gamma)`` are infinite); the backups and
the interpolation are sound for any valid starting bounds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cbm_common import InputError, as_generator
from cbm_common.progress import progress_bar
from cbm_pomdp.finite.alpha import AlphaVectorPolicy
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.results import SolveResult, Status

__all__ = [
    "PBVI",
    "backup",
    "blind_lower_bound",
    "fib",
    "perseus_stage",
    "prune",
    "sawtooth",
    "successors",
    "transition_ops",
    "upper_backup",
]

_CHUNK = 4_000_000  # elements per temporary array


def transition_ops(T: np.ndarray, density: float = 0.1):
    """Return ``T`` as a list of A per-action operators: CSR matrices when sparser than ``density``.

    The functions of this module accept either the dense (A, S, S) array or this list; only
    ``b @ T[a]`` and ``T[a] @ x`` are used.
    """
    if isinstance(T, list):
        return T
    T = np.asarray(T)
    if T.shape[1] >= 50 and np.count_nonzero(T) < density * T.size:
        import scipy.sparse as sp

        return [sp.csr_matrix(T[a]) for a in range(T.shape[0])]
    return [T[a] for a in range(T.shape[0])]


def _pred(B: np.ndarray, Ta) -> np.ndarray:
    """``B @ T[a]`` for beliefs ``B (N, S)``."""
    return B @ Ta if isinstance(Ta, np.ndarray) else np.asarray((Ta.T @ B.T).T)


def _chunks(n: int, per_row: int):
    step = max(1, _CHUNK // max(1, per_row))
    for i in range(0, n, step):
        yield slice(i, min(n, i + step))


# ---------------------------------------------------------------------------------------- lower bound
def blind_lower_bound(T, R: np.ndarray, discount: float) -> np.ndarray:
    """Alpha vectors of the blind policies "always take a", shape (A, S) (row a for action a).

    ``alpha_a = (I - gamma T[a])^-1 R[a]`` (a valid lower bound for reward maximisation); for
    ``S > 2000`` or ``gamma == 1`` falls back to the constant ``min R / (1 - gamma)`` (``-inf`` at gamma 1).
    """
    ops = transition_ops(T)
    A, S = R.shape
    if discount >= 1.0:
        return np.full((1, S), -np.inf)
    if S > 2000:
        return np.full((1, S), R.min() / (1.0 - discount))
    out = np.empty((A, S))
    for a in range(A):
        Ta = ops[a] if isinstance(ops[a], np.ndarray) else ops[a].toarray()
        out[a] = np.linalg.solve(np.eye(S) - discount * Ta, R[a])
    return out


def backup(alphas: np.ndarray, beliefs: np.ndarray, T, Z: np.ndarray, R: np.ndarray,
           discount: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-based Bellman backup of the vector set ``alphas`` at every belief at once.

    Parameters
    ----------
    alphas : (K, S) current lower-bound vectors.
    beliefs : (N, S) beliefs (need not be normalised: everything is linear in b).
    T : (A, S, S) array or list from :func:`transition_ops`; Z : (A, S, O); R : (A, S) rewards to maximise.
    discount : gamma in [0, 1].

    Returns
    -------
    new_alphas : (N, S) the backed-up vector of each belief.
    actions : (N,) int, the action of each new vector.
    values : (N,) ``new_alphas[n] . beliefs[n]``.
    """
    ops = transition_ops(T)
    A, S, O = Z.shape
    K = alphas.shape[0]
    N = beliefs.shape[0]
    new = np.empty((N, S))
    best_a = np.empty(N, dtype=np.int64)
    best_v = np.full(N, -np.inf)
    for sl in _chunks(N, O * max(S, K)):
        Bc = beliefs[sl]
        n = Bc.shape[0]
        kbest = np.zeros((n, O), dtype=np.int64)
        vbest = np.full(n, -np.inf)
        abest = np.zeros(n, dtype=np.int64)
        for a in range(A):
            tau = _pred(Bc, ops[a])[:, None, :] * Z[a].T[None]          # (n, O, S)
            scores = tau @ alphas.T                                        # (n, O, K)
            k = scores.argmax(axis=2)
            v = Bc @ R[a] + discount * np.take_along_axis(scores, k[..., None], 2)[..., 0].sum(1)
            better = v > vbest
            vbest[better], abest[better], kbest[better] = v[better], a, k[better]
        for a in np.unique(abest):
            rows = np.flatnonzero(abest == a)
            # sum_o Z[a, :, o] * alpha_{k(o)}  -> (m, S'), then T[a] @ (.)
            y = np.einsum("so,mos->ms", Z[a], alphas[kbest[rows]])
            Ta = ops[a]
            ty = np.asarray(Ta @ y.T).T
            new[sl][rows] = R[a] + discount * ty
        best_a[sl], best_v[sl] = abest, vbest
    return new, best_a, np.einsum("ns,ns->n", new, beliefs)


def prune(alphas: np.ndarray, actions: np.ndarray, beliefs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep only the vectors that are best at some belief of ``beliefs (N, S)`` (and drop duplicates).

    ``max_k alpha_k . b`` is unchanged for every ``b`` in ``beliefs``; elsewhere the bound can only drop,
    so it stays a valid lower bound.
    """
    keep = np.unique((beliefs @ alphas.T).argmax(axis=1))
    al, ac = alphas[keep], actions[keep]
    _, first = np.unique(np.round(al, 12), axis=0, return_index=True)
    first.sort()
    return al[first], ac[first]


def perseus_stage(alphas: np.ndarray, actions: np.ndarray, beliefs: np.ndarray, T, Z: np.ndarray,
                  R: np.ndarray, discount: float, rng=None, batch: float = 0.1, deadline: float = math.inf,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """One randomised backup stage of Perseus over ``beliefs (N, S)``.

    Backs up random batches (a fraction ``batch`` of the beliefs not yet improved) until every belief
    has ``V_new(b) >= V_old(b)``; where a backup does not improve, the old best vector is kept. Past
    ``deadline`` (a ``time.perf_counter()`` value) the beliefs left keep their old best vectors.
    Returns the new ``(alphas (K', S), actions (K',))``.
    """
    rng = as_generator(rng)
    N = beliefs.shape[0]
    old_scores = beliefs @ alphas.T
    v_old, k_old = old_scores.max(1), old_scores.argmax(1)
    v_new = np.full(N, -np.inf)
    todo = np.ones(N, dtype=bool)
    out_a, out_ac = [], []
    while todo.any():
        cand = np.flatnonzero(todo)
        pick = rng.choice(cand, size=max(1, math.ceil(batch * cand.size)), replace=False)
        al, ac, val = backup(alphas, beliefs[pick], T, Z, R, discount)
        worse = val < v_old[pick]
        al[worse], ac[worse] = alphas[k_old[pick[worse]]], actions[k_old[pick[worse]]]
        out_a.append(al)
        out_ac.append(ac)
        v_new = np.maximum(v_new, (beliefs @ al.T).max(1))
        todo &= v_new < v_old - 1e-12 * (1 + np.abs(v_old))
        todo[pick] = False
        if todo.any() and time.perf_counter() > deadline:
            keep = np.unique(k_old[todo])
            out_a.append(alphas[keep])
            out_ac.append(actions[keep])
            break
    return prune(np.vstack(out_a), np.concatenate(out_ac), beliefs)


# ---------------------------------------------------------------------------------------- upper bound
def fib(T, Z: np.ndarray, R: np.ndarray, discount: float, Q0: np.ndarray | None = None, tol: float = 1e-9,
        max_iter: int = 100_000, time_limit: float = math.inf) -> np.ndarray:
    """Fast informed bound ``Q (A, S)``: ``Q(a,s) = R(a,s) + gamma sum_o max_a' sum_s' T Z Q(a',s')``.

    Iterated from ``Q0`` (default ``max R / (1 - gamma)``, which needs ``gamma < 1``); from any Q0 with
    ``H Q0 <= Q0`` the iterates decrease to the fixed point and each is an upper bound on V*. Stops when
    the largest change is below ``tol``, after ``max_iter`` iterations or ``time_limit`` seconds.
    """
    ops = transition_ops(T)
    A, S, O = Z.shape
    if Q0 is None:
        if discount >= 1.0:
            raise InputError("discount", discount, "fib needs an initial bound Q0 when discount is 1")
        Q = np.full((A, S), R.max() / (1.0 - discount))
    else:
        Q = np.array(Q0, dtype=np.float64)
    t0 = time.perf_counter()
    for _ in range(max_iter):
        Qn = np.empty_like(Q)
        for a in range(A):
            X = (Z[a][:, :, None] * Q.T[:, None, :]).reshape(S, O * A)       # (S', O*A')
            Y = np.asarray(ops[a] @ X).reshape(S, O, A)
            Qn[a] = R[a] + discount * Y.max(axis=2).sum(axis=1)
        Qn = np.minimum(Qn, Q)
        delta = np.abs(Qn - Q).max()
        Q = Qn
        if delta < tol or time.perf_counter() - t0 > time_limit:
            break
    return Q


def sawtooth(queries: np.ndarray, corners: np.ndarray, points: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sawtooth upper bound at ``queries (M, S)`` (unnormalised allowed: the bound is homogeneous).

    Parameters
    ----------
    corners : (S,) upper bounds at the corner beliefs e_s.
    points : (P, S) beliefs with upper bounds ``values (P,)`` (P may be 0).

    Returns
    -------
    (M,) ``q . corners + min(0, min_i (values_i - points_i . corners) * min_{s: points_i(s)>0} q(s)/points_i(s))``.
    """
    base = queries @ corners
    if points.shape[0] == 0:
        return base
    excess = values - points @ corners                                       # (P,)
    useful = excess < 0
    if not useful.any():
        return base
    pts, exc = points[useful], excess[useful]
    rows, cols = np.nonzero(pts)
    indptr = np.zeros(pts.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=pts.shape[0]), out=indptr[1:])
    out = np.empty(queries.shape[0])
    from cbm_pomdp.finite._hsvi_kernels import sawtooth_ordered  # compiled: loaded on first use

    Q = np.ascontiguousarray(queries, dtype=np.float64)
    sawtooth_ordered(Q, Q.sum(axis=1), np.argsort(exc, kind="stable"), indptr, cols.astype(np.int64),
                     1.0 / pts[rows, cols], exc, out)
    return base + out


def successors(beliefs: np.ndarray, T, Z: np.ndarray) -> np.ndarray:
    """Unnormalised successors ``tau[n, a, o] = (b_n @ T[a]) * Z[a, :, o]``, shape (N, A, O, S).

    ``tau[n, a, o].sum()`` is P(o | b_n, a) and ``tau / that`` the updated belief.
    """
    ops = transition_ops(T)
    A, S, O = Z.shape
    out = np.empty((beliefs.shape[0], A, O, S))
    for a in range(A):
        out[:, a] = _pred(beliefs, ops[a])[:, None, :] * Z[a].T[None]
    return out


def upper_backup(beliefs: np.ndarray, T, Z: np.ndarray, R: np.ndarray, discount: float, corners: np.ndarray,
                 points: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bellman backup of the sawtooth upper bound at ``beliefs (N, S)``.

    Returns ``(ub (N,), Q (N, A))`` with ``Q[n, a] = b . R[a] + gamma sum_o sawtooth(tau[a, o])``; since the
    input bound is valid, ``ub = max_a Q`` is a valid upper bound at each belief.
    """
    ops = transition_ops(T)
    A, S, O = Z.shape
    N = beliefs.shape[0]
    Q = np.empty((N, A))
    for sl in _chunks(N, A * O * S * max(1, points.shape[0])):
        tau = successors(beliefs[sl], ops, Z)
        n = tau.shape[0]
        ub = sawtooth(tau.reshape(n * A * O, S), corners, points, values).reshape(n, A, O)
        Q[sl] = beliefs[sl] @ R.T + discount * ub.sum(axis=2)
    return Q.max(axis=1), Q


# ---------------------------------------------------------------------------------------- the solver
@dataclass(frozen=True)
class PBVI:
    """Point-based value iteration with bounds (configuration only; see the module docstring).

    Parameters
    ----------
    abs_gap : stop when ``upper - lower <= abs_gap`` at the start belief (absolute, in the file's units).
    time_limit : seconds of wall time (checked between phases).
    max_iter : outer iterations.
    max_beliefs : cap on the belief set B.
    n_random : beliefs first collected by random-walk simulation from b0.
    trials : HSVI-style exploration trials per iteration; max_depth caps their length.
    batch : Perseus batch fraction (1.0 gives synchronous PBVI backups).
    stages : Perseus stages over B per iteration.
    upper_budget : largest ``N*A*O*P*S`` for a full upper sweep per iteration (otherwise a random subset).
    seed : fixes every random choice.
    progress : show a tqdm bar (iterations, bounds at b0) on stderr.
    """

    abs_gap: float = 1e-3
    time_limit: float = 60.0
    max_iter: int = 100_000
    max_beliefs: int = 3000
    n_random: int = 100
    trials: int = 1
    max_depth: int = 200
    batch: float = 0.1
    stages: int = 3
    upper_budget: float = 3e7
    seed: int = 0
    progress: bool = False

    def solve(self, model: FinitePOMDP) -> SolveResult:
        """Solve ``model`` from its start belief; returns a :class:`SolveResult` (see module docstring)."""
        return _Run(self, model).run()


class _Run:
    """State of one solve (beliefs, vectors, upper points)."""

    def __init__(self, cfg: PBVI, model: FinitePOMDP) -> None:
        for name, ok, need in (("abs_gap", cfg.abs_gap >= 0, ">= 0"), ("time_limit", cfg.time_limit > 0, "> 0"),
                               ("max_iter", cfg.max_iter >= 1, ">= 1"), ("max_beliefs", cfg.max_beliefs >= 1, ">= 1")):
            if not ok:
                raise InputError(name, getattr(cfg, name), f"must be {need}")
        if model.discount >= 1.0:
            raise InputError("discount", model.discount,
                             "PBVI solves discounted models (discount < 1); with discount 1 an infinite horizon is "
                             "ill-posed for most models (cbm_pomdp.finite.finite_horizon.undiscounted_message says "
                             "why for this one): give a horizon, finite_horizon_value(model, horizon=N)")
        self.cfg, self.m = cfg, model
        self.t0 = time.perf_counter()
        self.rng = as_generator(cfg.seed)
        self.T = transition_ops(model.T)
        self.Z, self.R, self.g = model.Z, model.rewards(), model.discount
        self.b0 = np.array(model.start)
        self.B = self.b0[None].copy()
        self.uv = np.array([np.inf])                 # upper value per belief (inf: not a point yet)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def late(self) -> bool:
        """Past the time limit: every phase checks this inside its loop (overshoot of one step, not one phase)."""
        return self.elapsed() > self.cfg.time_limit

    # --- bounds at beliefs ---------------------------------------------------------------------
    def lower(self, X: np.ndarray) -> np.ndarray:
        return (X @ self.alphas.T).max(axis=1)

    def upper(self, X: np.ndarray) -> np.ndarray:
        pts = np.isfinite(self.uv)
        return sawtooth(X, self.corners, self.B[pts], self.uv[pts])

    def add(self, b: np.ndarray) -> int:
        d = np.abs(self.B - b).sum(axis=1)
        j = int(d.argmin())
        if d[j] <= 1e-9:
            return j
        if self.B.shape[0] >= self.cfg.max_beliefs:
            return -1
        self.B = np.vstack([self.B, b])
        self.uv = np.append(self.uv, np.inf)
        return self.B.shape[0] - 1

    def backup_points(self, idx: np.ndarray) -> None:
        """Lower and upper backups at beliefs ``B[idx]`` (in this order for the upper bound)."""
        X = self.B[idx]
        al, ac, val = backup(self.alphas, X, self.T, self.Z, self.R, self.g)
        good = val > self.lower(X) + 1e-12
        if good.any():
            self.alphas = np.vstack([self.alphas, al[good]])
            self.actions = np.concatenate([self.actions, ac[good]])
        for j in idx:
            if self.late():  # the upper values backed up so far stay valid
                break
            pts = np.isfinite(self.uv)
            ub, _ = upper_backup(self.B[j:j + 1], self.T, self.Z, self.R, self.g, self.corners, self.B[pts],
                                 self.uv[pts])
            cur = min(self.uv[j], float(self.upper(self.B[j:j + 1])[0]))
            self.uv[j] = min(cur, float(ub[0]))

    # --- expansion -----------------------------------------------------------------------------
    def random_walk(self, n: int) -> None:
        """Collect up to ``n`` beliefs along random-action runs from b0 (Perseus); a run restarts from b0
        after 10 steps without a new belief (absorbing or cycling states)."""
        m = self.m
        s, b, stale = int(self.rng.choice(m.n_states, p=self.b0)), self.b0, 0
        for _ in range(n * 20):
            if self.late() or self.B.shape[0] >= min(self.cfg.max_beliefs, n + 1):
                return
            a = int(self.rng.integers(m.n_actions))
            s, o, _ = m.sample_step(self.rng, s, a)
            b = m.belief_update(b, a, o)
            size = self.B.shape[0]
            self.add(b)
            stale = 0 if self.B.shape[0] > size else stale + 1
            if stale >= 10:
                s, b, stale = int(self.rng.choice(m.n_states, p=self.b0)), self.b0, 0

    def trial(self) -> list[int]:
        """One HSVI-style trial from b0; returns the indices (in B) of the beliefs visited.

        The trial's precision is ``max(gap, gap_now / 2)``: shallow trials while the bounds are far
        apart, the requested gap at the end (as in HSVI's successive refinement).
        """
        b, path = self.b0, [0]
        if self.g <= 0:  # discount 0: V(b) = max_a b . R[a], the successors do not matter (no trial)
            return path
        lo, up = self.bounds()
        eps = max(self.cfg.abs_gap, 0.5 * (up - lo), 1e-12)
        pts, vals = self._points()
        for t in range(self.cfg.max_depth):
            if self.late():
                break
            tau = successors(b[None], self.T, self.Z)[0]                        # (A, O, S)
            A, O, S = tau.shape
            flat = tau.reshape(A * O, S)
            ub = sawtooth(flat, self.corners, pts, vals).reshape(A, O)
            a = int((self.R @ b + self.g * ub.sum(axis=1)).argmax())
            p_o = tau[a].sum(axis=1)
            excess = ub[a] - self.lower(tau[a]) - p_o * eps * self.g ** (-(t + 1))   # P(o) * excess gap
            o = int(excess.argmax())
            p = p_o[o]
            if p <= 0 or excess[o] <= 0:
                break
            b = tau[a, o] / p
            j = self.add(b)
            if j < 0:
                break
            path.append(j)
        return path

    def _points(self):
        pts = np.isfinite(self.uv)
        return self.B[pts], self.uv[pts]

    def upper_sweep(self) -> None:
        if self.late():
            return
        m = self.m
        N = self.B.shape[0]
        P = int(np.isfinite(self.uv).sum()) + 1
        cost = N * m.n_actions * m.n_obs * P * m.n_states
        idx = np.arange(N)
        if cost > self.cfg.upper_budget:
            k = max(1, int(N * self.cfg.upper_budget / cost))
            idx = np.concatenate([[0], self.rng.choice(np.arange(1, N), size=min(k, N - 1), replace=False)]) \
                if N > 1 else idx
        ub, _ = upper_backup(self.B[idx], self.T, self.Z, self.R, self.g, self.corners, *self._points())
        cur = np.minimum(self.uv[idx], self.upper(self.B[idx]))
        self.uv[idx] = np.minimum(cur, ub)
        # corners: back up e_s as well (cheap for small S)
        if m.n_states * m.n_actions * m.n_obs * P * m.n_states <= self.cfg.upper_budget:
            E = np.eye(m.n_states)
            ubc, _ = upper_backup(E, self.T, self.Z, self.R, self.g, self.corners, *self._points())
            self.corners = np.minimum(self.corners, ubc)

    # --- main loop -----------------------------------------------------------------------------
    def bounds(self) -> tuple[float, float]:
        lo = float(self.lower(self.b0[None])[0])
        up = float(min(self.uv[0], self.upper(self.b0[None])[0]))
        return lo, up

    def run(self) -> SolveResult:
        cfg, m = self.cfg, self.m
        self.alphas = blind_lower_bound(self.T, self.R, self.g)
        self.actions = np.arange(self.alphas.shape[0]) if self.alphas.shape[0] == m.n_actions \
            else np.zeros(1, dtype=np.int64)
        Q = fib(self.T, self.Z, self.R, self.g, time_limit=0.25 * cfg.time_limit)
        self.corners = Q.max(axis=0)
        self.random_walk(min(cfg.n_random, cfg.max_beliefs - 1))
        history = []
        status, it = Status.MAX_ITER, 0
        lo, up = self.bounds()
        bar = progress_bar(enabled=cfg.progress, desc="pbvi", unit="it")
        while it < cfg.max_iter:
            bar.update(1)
            bar.set_postfix_str(f"lower {lo:.6g} upper {up:.6g}", refresh=False)
            if up - lo <= cfg.abs_gap:
                status = Status.CONVERGED
                break
            if self.elapsed() > cfg.time_limit:
                status = Status.TIME_LIMIT
                break
            it += 1
            for _ in range(cfg.trials):
                if self.elapsed() > cfg.time_limit:
                    break
                rev = np.array(self.trial()[::-1])
                _, first = np.unique(rev, return_index=True)
                self.backup_points(rev[np.sort(first)])          # deepest first, each belief once
            for _ in range(cfg.stages):
                if self.late():
                    break
                self.alphas, self.actions = perseus_stage(self.alphas, self.actions, self.B, self.T, self.Z,
                                                          self.R, self.g, self.rng, cfg.batch,
                                                          deadline=self.t0 + cfg.time_limit)
            self.upper_sweep()
            lo, up = self.bounds()
            history.append((it, self.elapsed(), lo, up))
        else:
            status = Status.CONVERGED if up - lo <= cfg.abs_gap else Status.MAX_ITER
        bar.close()
        return self.result(status, it, lo, up, history)

    def result(self, status: Status, it: int, lo: float, up: float, history: list) -> SolveResult:
        m = self.m
        flo, fup = m.bounds_to_file_sense(lo, up)
        policy = AlphaVectorPolicy(m.to_file_sense(self.alphas), self.actions, values=m.values, model=m)
        msg = {
            Status.CONVERGED: f"gap {up - lo:.3g} <= {self.cfg.abs_gap:g} at the start belief",
            Status.TIME_LIMIT: f"time limit {self.cfg.time_limit:g} s reached with gap {up - lo:.3g}",
            Status.MAX_ITER: f"{it} iterations reached with gap {up - lo:.3g}",
        }[status]
        hist = tuple((i, t, *m.bounds_to_file_sense(a, b)) for i, t, a, b in history)
        return SolveResult(
            status=status, message=msg, policy=policy, value=float(m.to_file_sense(lo)), lower=flo, upper=fup,
            method="pbvi", n_iter=it, wall_time_s=self.elapsed(), history=hist,
            extra={"n_alpha": int(self.alphas.shape[0]), "n_beliefs": int(self.B.shape[0]),
                   "abs_gap_target": self.cfg.abs_gap, "discount": m.discount, "values": m.values},
        )
