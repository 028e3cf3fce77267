"""Heuristic search value iteration (HSVI2) and SARSOP-style sampling for finite discounted POMDPs.

The solver keeps a lower and an upper bound on the optimal value function, explores the beliefs
that an optimal policy is likely to reach, and stops with a certificate ``V_U(b0) - V_L(b0) <= target``.

Math (maximisation of ``R~ = sign * R``, as :class:`cbm_pomdp.finite.model.FinitePOMDP` defines it)
-----------------------------------------------------------------------------------------------
With ``tau[a, o] = (b @ T[a]) * Z[a, :, o]`` the *unnormalised* successor of belief b (``P(o | b, a) =
sum tau[a, o]``), and V positively homogeneous (alpha-vector sets and the sawtooth are), the Bellman
operator is ``(H V)(b) = max_a Q(b, a)``, ``Q(b, a) = b . R~[a] + gamma sum_o V(tau[a, o])``.

* **Lower bound** ``V_L(b) = max_k alpha_k . b``: every vector is the value of a conditional plan.
  It starts from the blind policies ``(I - gamma T[a])^-1 R~[a]``. A point backup at b takes, for each
  (a, o), the vector ``k(a, o)`` best at ``tau[a, o]`` and adds
  ``alpha = R~[a*] + gamma T[a*] sum_o Z[a*, :, o] * alpha_{k(a*, o)}`` (``a*`` maximising ``Q_L``) when it
  raises ``V_L(b)``. Pruning: a new vector is dropped when an old one is pointwise >= it, old vectors
  pointwise <= the new one are removed; when the set has doubled, vectors best at none of the beliefs
  backed up so far (b0 among them) are removed (SARSOP's pruning on the sampled beliefs); at the end, LP
  dominance (a vector is kept only where it is strictly best at some point of the simplex) when
  ``32 <= K`` and ``K * S`` is small. None of these changes ``V_L`` at a backed-up belief.
* **Upper bound**: corner values ``c(s)`` from the fast informed bound (Hauskrecht 2000), and points
  ``(b_i, v_i)`` combined by the sawtooth interpolation (HSVI)::

      V_U(b) = b . c + min(0, min_i (v_i - b_i . c) * min_{s: b_i(s) > 0} b(s) / b_i(s))

  A backup at b adds the point ``(b, max_a Q_U(b, a))`` when it lowers ``V_U(b)``; the corners are backed
  up as well (``c(s) <- min(c(s), max_a Q_U(e_s, a))``) while ``S * A * O`` is small. Points that the
  others dominate at their own belief are dropped when the set has doubled (b0's point never is).
  The reported upper bound at b0 is the minimum ever reached, so it never increases.
* **LP upper bound** (when ``S * O <= lp_upper_budget``): instead of the sawtooth, the lower convex
  envelope of the points and corners, ``V_U(b) = min sum_i lam_i v_i + mu . c`` s.t. ``sum_i lam_i b_i + mu = b``,
  ``lam, mu >= 0``: the tightest bound that convexity of V* allows given the points (the sawtooth is its
  one-point special case). A numba primal simplex on b's support (``_hsvi_kernels.lp_upper``); every
  iterate is feasible, and the value is certified from the final weights. A point is stored only when
  it lowers the envelope, points on the others' envelope are pruned by LP (sequentially, so the envelope
  is unchanged), the other successors of each trial step's action are stored at their envelope value
  (so that the hull covers the beliefs beside the path), and sweeps are Gauss-Seidel, lowest values first
  (in a maintenance chain the worn beliefs, whose gains flow to the less worn ones in the same pass).
  Each sweep LP starts from its basis of the last pass, and an action whose successor values of the last
  pass (upper bounds of today's, since the envelope only falls) already bound it below the best action is
  skipped (``_hsvi_kernels.lp_sweep``); query entries below 1e-12 of the mass go to the corners.
* **Support floor**: the beliefs that trials, siblings and random walks store drop their probabilities
  below ``support_floor`` (1e-6, renormalised) before they are backed up. Any belief is a valid point,
  and without the floor the dynamics' tails (1e-148 in a 33-state chain) widen every point's support, so
  a point reaches few queries in the LP and gets a tiny weight in the sawtooth. Measured (maintenance
  chains, 60 s): 17 states 0.04 % against 0.49 % without, 33 states 0.03 % against 0.55 %.
* **Trials** (HSVI, Smith and Simmons 2004/2005): from b0 with precision ``eps = max(target,
  kappa * (V_U(b0) - V_L(b0)))``, at depth t take ``a* = argmax_a Q_U(b, a)`` and the observation with the
  largest weighted excess gap ``P(o) ((V_U - V_L)(b') - eps gamma^-(t+1))``; stop when
  ``V_U(b) - V_L(b) <= eps gamma^-t``. Every belief of the trial is backed up on the way down and again,
  deepest first, on the way back.
* **Sweeps**: synchronous backups of both bounds at every sawtooth point at once (vectorised over the
  points, chunked), which carry an improvement to all alike beliefs in one pass.
* **Lower-bound trials** (FSVI, Shani, Brafman and Shimony 2007): a simulated state follows the fully
  observed MDP's optimal action, the belief follows the simulated observations, at most
  ``lower_depth / (1 - gamma)`` steps; lower backups only, deepest first. The MDP's Q (an upper bound:
  value iteration plus its error bound) is also the fast informed bound's start.
* **Schedule**: trials, sweeps and lower-bound trials compete for time: each runs when its recent
  rate of gap reduction at b0 per second is the best, and none gets less than ``min_share`` of the time.
  The schedule uses measured time, so two runs may stop at different digits; the bounds are valid
  either way.
* **SARSOP sampling** (``sampling="sarsop"``, Kurniawati, Hsu and Lee 2008): the same path choice, but
  a trial carries targets ``L_t``/``U_t`` (at b0: ``V_L(b0)`` and ``V_L(b0) + eps``; at a child, the value
  that b' must reach for b to reach ``max(L_t, Q_L)``, resp. ``max(U_t, Q_L + eps gamma^-t)``) and stops at
  b when the predicted value ``V^(b) <= L_t`` and ``V_U(b) <= max(U_t, V_L(b) + eps gamma^-t)``: b is then
  unlikely to lie on an optimal path that could still lift the bound at b0. ``V^`` is SARSOP's binning
  predictor: the mean lower bound of the beliefs already backed up in the same bin (cells of the
  initial upper bound ``b . c_0`` and of the belief entropy); ``V_U(b)`` where the bin is empty.

Stopping rules
--------------
``CONVERGED`` when ``V_U(b0) - V_L(b0) <= target``, with ``target = max(abs_gap, rel_gap *
max(|V_L(b0)|, |V_U(b0)|))`` over the criteria given (either met is enough); ``TIME_LIMIT`` when
``time_limit`` seconds have passed (the clock is checked before every backup and every trial step, so
the overrun is one backup, or a block of 32 point backups in an LP sweep); ``MAX_ITER`` after ``max_trials``
trials. Only ``CONVERGED`` is certified; the others return both bounds, which are valid at every moment.

Why it is written here
----------------------
pomdp-toolkit 0.0.4 (PyPI, MIT, 2026) offers PBVI variants, Perseus, HSVI and FSVI over flat models,
but it rejects files whose probability rows are off by the 6-decimal rounding of the classic files
(4x5x2.95: start sums to 1.000008; TagAvoid: 0.99999946), takes the discount as a solver argument
(default 0.99) instead of the file's, chooses HSVI's observation by ``P(o) * gap`` without the excess
term, and reports no certified bound at b0; it also imports matplotlib. pomdp-py reaches SARSOP only
through an external binary. The SARSOP and zmdp (HSVI2) reference implementations are C++ and not
installable from the package index. Hence this module: vectorised numpy per node (all actions and
observations of a belief at once) and a numba sawtooth kernel.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cbm_common import InputError
from cbm_common.progress import progress_bar
from cbm_pomdp.finite.alpha import AlphaVectorPolicy
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pbvi import blind_lower_bound, fib
from cbm_pomdp.results import SolveResult, Status

__all__ = ["HSVI", "SARSOP", "lp_prune", "sawtooth_numpy"]

_SAMPLING = ("hsvi", "sarsop")
#: Memory for the LP sweeps' stored bases (``P * A * O * S`` int64); points beyond it start their LPs cold.
WARM_STORE_BYTES = 256 * 2**20
#: While the point set has at most this many entries (points x states), the upper bound is the sawtooth
#: evaluated in numpy (:func:`sawtooth_numpy`) and the compiled kernels are not loaded: small problems
#: certify before the point set grows, and loading numba and its cached kernels is most of a small
#: solve's wall time. Beyond it the compiled sawtooth (or the LP envelope, see ``lp_upper_budget``) takes over.
NUMPY_ENTRIES = 2_048


def _kernels():
    """The compiled kernels (:mod:`cbm_pomdp.finite._hsvi_kernels`), loaded on first use."""
    from cbm_pomdp.finite import _hsvi_kernels

    return _hsvi_kernels


def sawtooth_numpy(X: np.ndarray, dense: np.ndarray, exc: np.ndarray, exclude_self: bool = False) -> np.ndarray:
    """``min(0, min_i exc[i] * min_{s: b_i(s) > 0} X[m, s] / b_i(s))`` per row of ``X (M, S)`` over the points
    ``dense (P, S)`` with excesses ``exc (P,)``: the sawtooth correction of the module docstring, in numpy (the
    compiled :func:`~cbm_pomdp.finite._hsvi_kernels.sawtooth_ordered` computes the same; with
    ``exclude_self``, ``X`` are the points and point ``m`` is left out at row ``m``, as
    :func:`~cbm_pomdp.finite._hsvi_kernels.sawtooth_excluding_self`)."""
    M, P = X.shape[0], dense.shape[0]
    out = np.zeros(M)
    if P == 0 or M == 0:
        return out
    sup = dense > 0
    inv = np.where(sup, 1.0 / np.where(sup, dense, 1.0), 0.0)
    step = max(1, 2**20 // max(1, P * dense.shape[1]))
    for i in range(0, M, step):
        Xi = X[i:i + step]
        ratio = np.where(sup[None], Xi[:, None, :] * inv[None], np.inf).min(axis=2)      # (m, P)
        corr = exc[None, :] * ratio
        if exclude_self:
            rows = np.arange(Xi.shape[0])
            corr[rows, i + rows] = np.inf
        out[i:i + step] = np.minimum(0.0, corr.min(axis=1))
    return out


@dataclass(frozen=True)
class HSVI:
    """Heuristic search value iteration with bounds (configuration; see the module docstring).

    Parameters
    ----------
    abs_gap : stop when ``upper - lower <= abs_gap`` at b0 (file units); ``None``: not used.
    rel_gap : stop when ``upper - lower <= rel_gap * max(|lower|, |upper|)``; ``None``: not used.
        At least one of the two must be given; either met stops the solver.
    time_limit : seconds of wall time (checked before every backup).
    max_trials : cap on the number of trials.
    max_depth : cap on the depth of a trial.
    sampling : ``"hsvi"`` (gap-driven trials) or ``"sarsop"`` (trials cut by SARSOP's targets).
    kappa : trial precision ``eps = max(target, kappa * current gap)`` (successive refinement).
    corner_budget : largest ``S * A * O`` for which the corners are backed up every 8 trials.
    lp_prune_max : largest ``K * S`` for the final LP-dominance pruning of the vectors (run from K = 32 on,
        and only when its expected time, about 2 ms per vector, is at most a quarter of the solve's).
    lp_upper_budget : largest ``S * O`` for which the upper bound interpolates its points by the LP lower
        envelope (tightest given the points) instead of the sawtooth, with Gauss-Seidel LP sweeps and the
        siblings of each trial step stored as points; 0: the sawtooth always. Measured (60 s): the LP wins
        on the maintenance chains (S * O = 72 .. 520), loses on tiger-grid (612) and hallway (1260), where
        each LP sweep is too slow for the number of successors.
    lower_trials : FSVI-style trials for the lower bound (see the module docstring).
    lower_depth : their depth is at most ``lower_depth / (1 - gamma)`` steps.
    n_random : beliefs from random-action runs added to the point set at the start (swept with the rest).
    support_floor : the beliefs that trials and random walks visit drop the probabilities below this (then
        renormalised) before they are backed up and stored as points (see :meth:`_Run.floored`); 0: exact.
    sweeps : synchronous backups of both bounds at all points at once (see :meth:`_Run.sweep`).
    min_share : each kind of step (trial, sweep, lower-bound trial) gets at least this share of the time;
        beyond it the kind with the best recent rate of gap reduction at b0 runs.
    seed : seeds the simulated states of the lower-bound trials (``numpy.random.SeedSequence``).
    progress : tqdm bar (trials, bounds at b0) on stderr, only when stderr is a terminal.
    """

    abs_gap: float | None = None
    rel_gap: float | None = 1e-3
    time_limit: float = 60.0
    max_trials: int = 10_000_000
    max_depth: int = 500
    sampling: str = "hsvi"
    kappa: float = 0.5
    corner_budget: int = 50_000
    lp_prune_max: int = 4_000
    lp_upper_budget: int = 600
    lower_trials: bool = True
    lower_depth: float = 1.0
    sweeps: bool = True
    min_share: float = 0.05
    n_random: int = 0
    support_floor: float = 1e-6
    seed: int = 0
    progress: bool = False

    def solve(self, model: FinitePOMDP) -> SolveResult:
        """Solve ``model`` from its start belief.

        Returns
        -------
        SolveResult
            ``value`` (the policy's alpha value at b0: the lower bound for rewards, the upper bound for
            costs), ``lower``/``upper`` (file sense), ``policy`` (:class:`AlphaVectorPolicy`), ``history``
            (``(seconds, lower, upper)`` rows), ``extra`` (``n_alpha``, ``n_points``, ``n_backups``,
            ``n_beliefs``, ``abs_gap_target``, ``sampling``, ``discount``, ``values``, ``seconds_by_step``: the
            wall time spent in trials, sweeps and lower-bound trials).
        """
        _check(self, model)
        return _Run(self, model).run()


@dataclass(frozen=True)
class SARSOP(HSVI):
    """:class:`HSVI` with SARSOP's sampling (``sampling="sarsop"``); same parameters and result."""

    sampling: str = "sarsop"


def _check(cfg: HSVI, model: FinitePOMDP) -> None:
    if cfg.abs_gap is None and cfg.rel_gap is None:
        raise InputError("abs_gap", None, "give abs_gap or rel_gap (or both)")
    for name in ("abs_gap", "rel_gap"):
        v = getattr(cfg, name)
        if v is not None and not (v >= 0 and math.isfinite(v)):
            raise InputError(name, v, "must be a finite number >= 0")
    if not (cfg.time_limit > 0):
        raise InputError("time_limit", cfg.time_limit, "must be > 0 seconds")
    if cfg.max_trials < 1 or cfg.max_depth < 1:
        raise InputError("max_trials", (cfg.max_trials, cfg.max_depth), "max_trials and max_depth must be >= 1")
    if not (isinstance(cfg.lp_upper_budget, (int, np.integer)) and cfg.lp_upper_budget >= 0):
        raise InputError("lp_upper_budget", cfg.lp_upper_budget, "must be an integer >= 0 (0: the sawtooth always)")
    if cfg.sampling not in _SAMPLING:
        raise InputError("sampling", cfg.sampling, f"must be one of {', '.join(_SAMPLING)}")
    if not (0 <= cfg.support_floor < 1.0 / model.n_states):
        raise InputError("support_floor", cfg.support_floor, f"must lie in [0, 1 / {model.n_states}) (1 / states)")
    if not (0 < cfg.kappa <= 1):
        raise InputError("kappa", cfg.kappa, "must lie in (0, 1]")
    if model.discount >= 1.0:
        from cbm_pomdp.finite.finite_horizon import undiscounted_message

        raise InputError("discount", model.discount, undiscounted_message(model))


def lp_prune(alphas: np.ndarray, actions: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Keep the vectors that are strictly best somewhere on the belief simplex (LP dominance).

    For each vector k solve ``max d`` s.t. ``(alpha_k - alpha_j) . b >= d`` for all j != k, ``b`` in the
    simplex (scipy's HiGHS); k is kept when ``d > tol``. Duplicates keep their first copy. ``max_k alpha_k .
    b`` is unchanged everywhere (up to ``tol``). One LP of size ``(K, S)`` per vector.

    Parameters
    ----------
    alphas : (K, S); actions : (K,).

    Returns
    -------
    (alphas (K', S), actions (K',)).
    """
    from scipy.optimize import linprog

    _, first = np.unique(np.round(alphas, 12), axis=0, return_index=True)
    first.sort()
    al, ac = alphas[first], actions[first]
    K, S = al.shape
    if K <= 1:
        return al, ac
    keep = np.ones(K, dtype=bool)
    c = np.zeros(S + 1)
    c[-1] = -1.0                                                   # maximise d
    A_eq = np.append(np.ones(S), 0.0)[None]
    bounds = [(0, None)] * S + [(None, None)]
    for k in range(K):
        others = np.flatnonzero(keep & (np.arange(K) != k))
        if others.size == 0:
            continue
        # (alpha_j - alpha_k) . b + d <= 0
        A_ub = np.hstack([al[others] - al[k], np.ones((others.size, 1))])
        res = linprog(c, A_ub=A_ub, b_ub=np.zeros(others.size), A_eq=A_eq, b_eq=[1.0], bounds=bounds,
                      method="highs")
        if res.status == 0 and -res.fun <= tol:
            keep[k] = False
    return al[keep], ac[keep]


def _q_mdp(T: np.ndarray, R: np.ndarray, g: float, tol: float = 1e-8, max_iter: int = 100_000) -> np.ndarray:
    """An upper bound on the fully observed MDP's Q, shape (A, S): value iteration to ``tol``, then the
    standard error bound ``||V* - V_n|| <= gamma / (1 - gamma) ||V_n - V_{n-1}||`` added."""
    V = np.zeros(T.shape[1])
    delta = math.inf
    for _ in range(max_iter):
        Vn = (R + g * (T @ V)).max(axis=0)
        delta = float(np.abs(Vn - V).max())
        V = Vn
        if delta < tol * (1.0 - g):
            break
    return R + g * (T @ V) + g * g * delta / (1.0 - g)


class _Points:
    """Upper-bound point set ``(b_i, v_i)`` as growing dense and CSR arrays (see ``_hsvi_kernels``), and the
    fast informed bound's vectors ``planes (A, S)``: ``V_U = min(interpolation, max_a planes[a] . b)``, the
    interpolation being the sawtooth or, with ``lp``, the LP lower envelope (:func:`lp_upper`)."""

    def __init__(self, S: int, corners: np.ndarray, planes: np.ndarray, lp: bool = False, n_obs: int = 1) -> None:
        self.S, self.c, self.planesT = S, corners, np.ascontiguousarray(planes.T)
        # the LP envelope once the points outgrow the numpy sawtooth (NUMPY_ENTRIES); until then the sawtooth
        self.lp_wanted, self.lp, self.compiled = lp, False, False
        self.P, self.nnz = 0, 0
        self.mask = np.zeros((64, (S + 63) // 64), dtype=np.uint64)
        self.lp_iter = 4 * S + 50
        self.version = 0                                        # bumped when prune renumbers the points
        self.dense = np.empty((64, S))
        self.val = np.empty(64)
        self.exc = np.empty(64)
        self.ptr = np.zeros(65, dtype=np.int64)
        self.ind = np.empty(64 * min(S, 16), dtype=np.int64)
        self.inv = np.empty(64 * min(S, 16))
        self.key: dict[bytes, int] = {}
        self.order = None                                       # points by excess, ascending
        # LP sweeps: each point's successor values of the last pass and its best action (see lp_sweep)
        self.ucache = np.full((64, planes.shape[0] if lp else 0, n_obs if lp else 0), np.inf)
        self.abest = np.full(64, -1, dtype=np.int64)
        self.wbasis = np.zeros((64,) + self.ucache.shape[1:] + (S if lp else 0,), dtype=np.int64)
        self.wn = np.zeros((64,) + self.ucache.shape[1:], dtype=np.int64)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """``V_U`` at ``X (M, S)`` (unnormalised rows allowed)."""
        X = np.ascontiguousarray(X, dtype=np.float64)
        base = X @ self.c
        fibv = (X @ self.planesT).max(axis=1)
        if self.P == 0:
            return np.minimum(base, fibv)
        if not self.compiled:
            return np.minimum(base + sawtooth_numpy(X, self.dense[:self.P], self.exc[:self.P]), fibv)
        out = np.empty(X.shape[0])
        k = _kernels()
        if self.lp:
            P = self.P
            k.lp_upper(X, X.sum(axis=1), self.dense[:P], self.val[:P], self.c, self.mask[:P],
                       np.ones(P, dtype=np.bool_), out, self.lp_iter)
            return np.minimum(out, fibv)
        if self.order is None:
            self.order = np.argsort(self.exc[:self.P], kind="stable")
        k.sawtooth_ordered(X, X.sum(axis=1), self.order, self.ptr[:self.P + 1], self.ind[:self.nnz],
                           self.inv[:self.nnz], self.exc[:self.P], out)
        return np.minimum(base + out, fibv)

    def compile(self) -> None:
        """Switch to the compiled kernels (and to the LP envelope where it was asked for)."""
        k = _kernels()
        self.compiled, self.lp = True, self.lp_wanted
        if self.P:
            self.mask[:self.P] = k.support_masks(np.ascontiguousarray(self.dense[:self.P]))
        self.order = None

    def set(self, b: np.ndarray, v: float, key: bytes) -> None:
        j = self.key.get(key)
        if j is not None:
            if v < self.val[j]:
                self.val[j] = v
                self.exc[j] = v - b @ self.c
                self.order = None
            return
        nz = np.flatnonzero(b > 0)
        if self.P + 1 >= self.dense.shape[0]:
            n = 2 * self.dense.shape[0]
            names = ["dense", "val", "exc", "mask", "ucache", "abest"]
            if n * self.wbasis[0].nbytes <= WARM_STORE_BYTES:       # beyond it, new points' LPs start cold
                names += ["wbasis", "wn"]
            for name in names:
                arr = getattr(self, name)
                new = np.empty((n,) + arr.shape[1:], dtype=arr.dtype)
                new[:self.P] = arr[:self.P]
                setattr(self, name, new)
            ptr = np.zeros(n + 1, dtype=np.int64)
            ptr[:self.P + 1] = self.ptr[:self.P + 1]
            self.ptr = ptr
        if self.nnz + nz.size > self.ind.shape[0]:
            n = max(2 * self.ind.shape[0], self.nnz + nz.size)
            ind, inv = np.empty(n, dtype=np.int64), np.empty(n)
            ind[:self.nnz], inv[:self.nnz] = self.ind[:self.nnz], self.inv[:self.nnz]
            self.ind, self.inv = ind, inv
        j = self.P
        self.dense[j], self.val[j], self.exc[j] = b, v, v - b @ self.c
        if self.compiled:
            self.mask[j] = _kernels().support_masks(b[None])[0]
        self.ucache[j], self.abest[j] = np.inf, -1
        if j < self.wn.shape[0]:
            self.wn[j] = 0
        self.ind[self.nnz:self.nnz + nz.size] = nz
        self.inv[self.nnz:self.nnz + nz.size] = 1.0 / b[nz]
        self.nnz += nz.size
        self.ptr[j + 1] = self.nnz
        self.P += 1
        self.key[key] = j
        self.order = None
        if not self.compiled and self.P * self.S > NUMPY_ENTRIES:
            self.compile()

    def set_corners(self, c: np.ndarray) -> None:
        self.c = c
        self.exc[:self.P] = self.val[:self.P] - self.dense[:self.P] @ c
        self.order = None

    def prune(self, keep_key: bytes) -> None:
        """Drop the points that the others (with the corners) beat at their own belief; keep ``keep_key``."""
        P = self.P
        if P < 2:
            return
        X = np.ascontiguousarray(self.dense[:P])
        v = self.val[:P]
        j0 = self.key.get(keep_key)
        if self.lp:
            keep = np.ones(P, dtype=np.bool_)
            order = np.arange(P) if j0 is None else np.concatenate([np.delete(np.arange(P), j0), [j0]])
            kp = keep[order]
            _kernels().lp_prune_points(X[order], v[order], self.c, self.mask[:P][order], kp, self.lp_iter)
            keep[order] = kp
            if j0 is not None:
                keep[j0] = True
        else:
            if self.compiled:
                corr = np.empty(P)
                _kernels().sawtooth_excluding_self(X, self.ptr[:P + 1], self.ind[:self.nnz], self.inv[:self.nnz],
                                                   self.exc[:P], corr)
            else:
                corr = sawtooth_numpy(X, X, self.exc[:P], exclude_self=True)
            other = X @ self.c + corr
            keep = other > v + 1e-12 * (1.0 + np.abs(v))
            if j0 is not None:
                keep[j0] = True
        if keep.all():
            return
        keys = {j: k for k, j in self.key.items()}
        old = (X[keep].copy(), v[keep].copy(), [keys[j] for j in np.flatnonzero(keep)])
        self.P, self.nnz, self.key = 0, 0, {}
        self.version += 1
        for b, val, k in zip(*old, strict=True):
            self.set(b, float(val), k)


class _Run:
    """State of one solve: the two bounds, the beliefs backed up, the bins of SARSOP's predictor."""

    def __init__(self, cfg: HSVI, model: FinitePOMDP) -> None:
        self.cfg, self.m = cfg, model
        self.t0 = time.perf_counter()
        self.deadline = self.t0 + cfg.time_limit
        self.T = np.ascontiguousarray(model.T)
        self.ZT = np.ascontiguousarray(model.Z.transpose(0, 2, 1))          # (A, O, S)
        self.R, self.g = model.rewards(), model.discount
        self.A, self.S, self.O = model.n_actions, model.n_states, model.n_obs
        self.b0 = np.array(model.start)
        self.n_backups = 0
        self.timed_out = False

    # ---------------------------------------------------------------- stores
    def _add_alpha(self, alpha: np.ndarray, action: int) -> None:
        al = self._al[:self.K]
        if np.any(np.all(al >= alpha - 1e-12, axis=1)):
            return
        dominated = np.all(al <= alpha + 1e-12, axis=1)
        if dominated.any():
            keep = ~dominated
            n = int(keep.sum())
            self._al[:n], self._ac[:n] = al[keep], self._ac[:self.K][keep]
            self.K = n
        if self.K >= self._al.shape[0]:
            self._al = np.vstack([self._al, np.empty_like(self._al)])
            self._ac = np.concatenate([self._ac, np.empty_like(self._ac)])
        self._al[self.K], self._ac[self.K] = alpha, action
        self.K += 1

    @property
    def alphas(self) -> np.ndarray:
        return self._al[:self.K]

    def _register(self, b: np.ndarray) -> bytes:
        key = np.round(b, 11).tobytes()
        if key not in self.bkey:
            if self.NB >= self._B.shape[0]:
                self._B = np.vstack([self._B, np.empty_like(self._B)])
            self._B[self.NB] = b
            self.bkey[key] = self.NB
            self.NB += 1
        return key

    def floored(self, B: np.ndarray) -> np.ndarray:
        """Beliefs ``B (..., S)`` with the probabilities below ``support_floor`` set to 0, renormalised.

        Trials, siblings and random walks store and back up these beliefs instead of the exact successors
        (any belief is a valid point: its value is a backup or an envelope value there). Otherwise the
        tails of the dynamics (1e-148 in a 33-state chain) widen every point's support, so that a point
        reaches few queries in the LP (its support must lie inside theirs) and gets a tiny weight
        ``min_s b(s) / b_i(s)`` in the sawtooth."""
        f = self.cfg.support_floor
        drop = (B > 0) & (B < f * B.sum(axis=-1, keepdims=True))
        if not drop.any():
            return B                                                # rows without such entries stay as they are
        out = np.where(drop, 0.0, B)
        return np.where(drop.any(axis=-1, keepdims=True), out / out.sum(axis=-1, keepdims=True), B)

    def _bin(self, b: np.ndarray) -> tuple[int, int]:
        v = (b @ self.c0 - self.cmin) / self.cw
        nz = b[b > 0]
        h = float(-(nz * np.log(nz)).sum()) / self.hw
        return int(v), int(h)

    # ---------------------------------------------------------------- one belief
    def node(self, b: np.ndarray):
        """Successors and both bounds at them, for every (a, o) at once; also both bounds at b itself.

        Returns ``(tau (A, O, S), k (A, O), lo (A, O), up (A, O), rb (A,), qL (A,), qU (A,), vl_b, vu_b)``.
        """
        A, O, S = self.A, self.O, self.S
        tau = (b @ self.T)[:, None, :] * self.ZT                    # (A, O, S)
        flat = tau.reshape(A * O, S)
        if A * O > 64:                                              # skip (a, o) of probability 0
            live = np.flatnonzero(flat.sum(axis=1) > 0)
            X = np.vstack([flat[live], b[None]])
        else:
            live = None
            X = np.vstack([flat, b[None]])
        sc = X @ self.alphas.T                                      # (n + 1, K)
        kl = sc.argmax(axis=1)
        vl_all = sc.max(axis=1)
        vu_all = self.U(X)
        if live is None:
            k, lo, up = kl[:-1], vl_all[:-1], vu_all[:-1]
        else:
            k = np.zeros(A * O, dtype=np.int64)
            lo = np.zeros(A * O)
            up = np.zeros(A * O)
            k[live], lo[live], up[live] = kl[:-1], vl_all[:-1], vu_all[:-1]
        lo, up = lo.reshape(A, O), up.reshape(A, O)
        rb = self.R @ b
        qL = rb + self.g * lo.sum(axis=1)
        qU = rb + self.g * up.sum(axis=1)
        return tau, k.reshape(A, O), lo, up, rb, qL, qU, float(vl_all[-1]), float(vu_all[-1])

    def backup(self, b: np.ndarray, nd=None):
        """Lower and upper backup at b; returns ``(V_L(b), V_U(b), node)`` after the backup."""
        nd = self.node(b) if nd is None else nd
        _, k, _, _, _, qL, qU, vl_old, vu_old = nd
        key = self._register(b)
        a = int(qL.argmax())
        if qL[a] > vl_old + 1e-12 * (1.0 + abs(vl_old)):
            y = (self.ZT[a] * self.alphas[k[a]]).sum(axis=0)           # sum_o Z[a,:,o] alpha_k(o)
            self._add_alpha(self.R[a] + self.g * (self.T[a] @ y), a)
        vl = max(vl_old, float(qL[a]))
        vu = min(float(qU.max()), vu_old)
        if not self.U.lp or vu < vu_old - 1e-12 * (1.0 + abs(vu_old)):      # a point on the envelope adds nothing
            self.U.set(b, vu, key)
        self.n_backups += 1
        if self.cfg.sampling == "sarsop":
            bin_ = self._bin(b)
            s, n = self.bins.get(bin_, (0.0, 0))
            self.bins[bin_] = (s + vl, n + 1)
        return vl, vu, nd

    def lower_backup(self, b: np.ndarray) -> None:
        """Lower-bound backup only (no sawtooth): the point backup of the module docstring."""
        tau = (b @ self.T)[:, None, :] * self.ZT                        # (A, O, S)
        sc = tau.reshape(self.A * self.O, self.S) @ self.alphas.T
        k = sc.argmax(axis=1).reshape(self.A, self.O)
        qL = self.R @ b + self.g * sc.max(axis=1).reshape(self.A, self.O).sum(axis=1)
        a = int(qL.argmax())
        vl_old = float((self.alphas @ b).max())
        if qL[a] > vl_old + 1e-12 * (1.0 + abs(vl_old)):
            y = (self.ZT[a] * self.alphas[k[a]]).sum(axis=0)
            self._add_alpha(self.R[a] + self.g * (self.T[a] @ y), a)
            self._register(b)
        self.n_backups += 1

    def random_walk(self, n: int) -> None:
        """Seed the point set with ``n`` beliefs met along random-action runs from b0 (as Perseus does);
        a run restarts from b0 every ``1 / (1 - gamma)`` steps on average."""
        m, rng = self.m, self.rng
        s, b = int(rng.choice(self.S, p=self.b0)), self.b0
        for _ in range(n):
            a = int(rng.integers(self.A))
            s = int(rng.choice(self.S, p=self.T[a, s]))
            o = int(rng.choice(self.O, p=m.Z[a, s]))
            un = (b @ self.T[a]) * self.ZT[a, o]
            b = self.floored(un / un.sum())
            key = self._register(b)
            self.U.set(b, float(self.U(b[None])[0]), key)
            if rng.random() < 1.0 - self.g:
                s, b = int(rng.choice(self.S, p=self.b0)), self.b0

    def lower_trial(self, depth: int) -> None:
        """FSVI-style trial (Shani, Brafman and Shimony 2007): a simulated state follows the fully observed
        MDP's optimal action, the belief follows its observations; lower backups deepest first."""
        m, rng = self.m, self.rng
        s = int(rng.choice(self.S, p=self.b0))
        b, path = self.b0, []
        for _ in range(depth):
            a = int(self.q_mdp[:, s].argmax())
            s = int(rng.choice(self.S, p=self.T[a, s]))
            o = int(rng.choice(self.O, p=m.Z[a, s]))
            path.append(b)
            un = (b @ self.T[a]) * self.ZT[a, o]
            b = un / un.sum()
        for bb in reversed(path):
            if time.perf_counter() > self.deadline:
                self.timed_out = True
                return
            self.lower_backup(bb)

    # ---------------------------------------------------------------- search
    def bounds(self) -> tuple[float, float]:
        lo = float((self.alphas @ self.b0).max())
        up = min(self.best_up, float(self.U(self.b0[None])[0]))
        self.best_up = up
        return lo, up

    def target(self, lo: float, up: float) -> float:
        t = -math.inf
        if self.cfg.abs_gap is not None:
            t = max(t, self.cfg.abs_gap)
        if self.cfg.rel_gap is not None:
            t = max(t, self.cfg.rel_gap * max(abs(lo), abs(up)))
        return t

    def trial(self, eps: float) -> None:
        cfg, g = self.cfg, self.g
        sarsop = cfg.sampling == "sarsop"
        b = self.b0
        L, U = None, None
        path = []
        for t in range(cfg.max_depth):
            if time.perf_counter() > self.deadline:
                self.timed_out = True
                break
            vl, vu, nd = self.backup(b)
            tau, _, lo, up, rb, qL, _, _, _ = nd
            thr = eps * g ** (-t)
            if vu - vl <= thr:
                break
            if sarsop:
                if L is None:
                    L, U = vl, vl + eps
                s, n = self.bins.get(self._bin(b), (0.0, 0))
                pred = min(max(s / n, vl), vu) if n > 1 else vu
                if pred <= L and vu <= max(U, vl + thr):
                    break
            a = int(nd[6].argmax())
            p = tau[a].sum(axis=1)
            excess = (up[a] - lo[a]) - p * thr / g
            o = int(excess.argmax())
            if p[o] <= 0 or excess[o] <= 0:
                break
            if sarsop:
                Lp, Up = max(L, float(qL.max())), max(U, float(qL.max()) + thr)
                L = (Lp - rb[a] - g * (lo[a].sum() - lo[a, o])) / (g * p[o])
                U = (Up - rb[a] - g * (up[a].sum() - up[a, o])) / (g * p[o])
            path.append(b)
            if self.U.lp:
                self._store_siblings(tau[a], p, up[a], o)
            b = self.floored(tau[a, o] / p[o])
        for bb in reversed(path):
            if time.perf_counter() > self.deadline:
                self.timed_out = True
                break
            self.backup(bb)

    def _store_siblings(self, tau: np.ndarray, p: np.ndarray, up: np.ndarray, o: int) -> None:
        """Store the successors ``tau[o'] / p[o']`` (o' != o, ``p[o'] > 1e-9``) of the trial's action as points
        at their current envelope value: nothing changes now, but the next sweep backs them up, so the hull
        covers the beliefs next to the trial's path, not only the path."""
        sib = np.array([oo for oo in np.flatnonzero(p > 1e-9) if oo != o], dtype=np.int64)
        if not sib.size:
            return
        exact = tau[sib] / p[sib, None]
        B = self.floored(exact)
        v = up[sib] / p[sib]
        moved = np.flatnonzero(np.any(B != exact, axis=1))
        if moved.size:                                              # the floor moved them: their own value
            v[moved] = self.U(B[moved])
        for bo, vo in zip(B, v, strict=True):
            self.U.set(bo, float(vo), self._register(bo))

    def sweep(self) -> None:
        """Synchronous backups of both bounds at every sawtooth point at once (vectorised, chunked).

        Trials refine the beliefs on one path; where the reachable beliefs are many and alike (a noisy
        sensor), a sweep over all points propagates each improvement to every point in one pass.
        """
        from cbm_pomdp.finite.pbvi import backup

        if self.S * self.A * self.O <= self.cfg.corner_budget:
            self.corners_backup()
        P = self.U.P
        if P == 0:
            return
        X = self.U.dense[:P].copy()
        if self.U.lp:
            self._lp_sweep(P)
        else:
            self._sawtooth_sweep(X)
        if self.timed_out:
            return
        al, ac, val = backup(self.alphas, X, self.T, self.m.Z, self.R, self.g)
        cur = (X @ self.alphas.T).max(axis=1)
        good = np.flatnonzero(val > cur + 1e-12 * (1.0 + np.abs(cur)))
        if good.size:
            _, first = np.unique(np.round(al[good], 12), axis=0, return_index=True)
            for r in good[np.sort(first)]:
                self._add_alpha(al[r], int(ac[r]))
        self.n_backups += P

    def _sawtooth_sweep(self, X: np.ndarray) -> None:
        """Synchronous (Jacobi) upper backups at the points ``X``, vectorised in chunks."""
        A, S, O = self.A, self.S, self.O
        TS = self.T.transpose(1, 0, 2).reshape(S, A * S)
        step = max(1, 2_000_000 // (A * O * S))
        for i in range(0, X.shape[0], step):
            if time.perf_counter() > self.deadline:
                self.timed_out = True
                return
            Xi = X[i:i + step]
            n = Xi.shape[0]
            tau = (Xi @ TS).reshape(n, A, 1, S) * self.ZT[None]               # (n, A, O, S)
            up = self.U(tau.reshape(n * A * O, S)).reshape(n, A, O)
            q = Xi @ self.R.T + self.g * up.sum(axis=2)
            vu = np.minimum(q.max(axis=1), self.U(Xi))
            j = np.arange(i, i + n)
            better = vu < self.U.val[j]
            if better.any():
                jb = j[better]
                self.U.val[jb] = vu[better]
                self.U.exc[jb] = vu[better] - X[jb] @ self.U.c
                self.U.order = None

    def _lp_sweep(self, P: int) -> None:
        """Gauss-Seidel upper backups at the points (:func:`lp_sweep`), the lowest values first: in a
        maintenance chain these are the worn beliefs, whose improvements then flow to the less worn ones
        within the same pass. Blocks of 32 points, the clock checked between them."""
        U = self.U
        order = np.argsort(U.val[:P], kind="stable")
        for i in range(0, P, 32):
            if time.perf_counter() > self.deadline:
                self.timed_out = True
                break
            _kernels().lp_sweep(order[i:i + 32], U.dense[:P], U.val[:P], U.c, U.mask[:P], self.T, self.ZT, self.R,
                                self.g, U.planesT, U.lp_iter, U.ucache, U.abest, U.wbasis, U.wn)
        U.exc[:P] = U.val[:P] - U.dense[:P] @ U.c
        U.order = None

    def corners_backup(self) -> None:
        """``c(s) <- min(c(s), max_a Q_U(e_s, a))`` for every state at once."""
        A, S, O = self.A, self.S, self.O
        # tau[s, a, o, s'] = T[a, s, s'] Z[a, s', o]
        tau = self.T.transpose(1, 0, 2)[:, :, None, :] * self.ZT[None]
        up = self.U(tau.reshape(S * A * O, S)).reshape(S, A, O)
        q = self.R.T + self.g * up.sum(axis=2)                      # (S, A)
        c = np.minimum(self.U.c, q.max(axis=1))
        if np.any(c < self.U.c):
            self.U.set_corners(c)

    def prune_alphas(self) -> None:
        B = self._B[:self.NB]
        best = np.zeros(self.K, dtype=bool)
        step = max(1, 2_000_000 // max(1, self.K))
        for i in range(0, self.NB, step):
            best[np.unique((B[i:i + step] @ self.alphas.T).argmax(axis=1))] = True
        n = int(best.sum())
        self._al[:n], self._ac[:n] = self.alphas[best], self._ac[:self.K][best]
        self.K = n

    # ---------------------------------------------------------------- main loop
    def run(self) -> SolveResult:
        cfg, m = self.cfg, self.m
        al = blind_lower_bound(self.T, self.R, self.g)
        ac = np.arange(al.shape[0]) if al.shape[0] == self.A else np.zeros(1, dtype=np.int64)
        self._al, self._ac, self.K = np.empty((max(64, 2 * al.shape[0]), self.S)), np.zeros(
            max(64, 2 * al.shape[0]), dtype=np.int64), 0
        for a in range(al.shape[0]):
            self._add_alpha(al[a], int(ac[a]))
        self._B, self.NB, self.bkey = np.empty((256, self.S)), 0, {}
        self.rng = np.random.default_rng(np.random.SeedSequence(cfg.seed))
        self.q_mdp = _q_mdp(self.T, self.R, self.g)
        # FIB from Q_MDP: H_FIB Q_MDP <= H_MDP Q_MDP = Q_MDP, so the iterates decrease from there
        Q = fib(self.T, m.Z, self.R, self.g, Q0=self.q_mdp, time_limit=0.2 * cfg.time_limit)
        span = float(self.R.max() - self.R.min()) / (1.0 - self.g)
        self.c0 = Q.max(axis=0)
        self.cmin = float(self.c0.min())
        self.cw = max(float(self.c0.max()) - self.cmin, 1e-12) / 10.0
        self.hw = max(math.log(self.S), 1e-12) / 10.0
        self.bins: dict = {}
        self.U = _Points(self.S, self.c0.copy(), Q, lp=self.S * self.O <= cfg.lp_upper_budget, n_obs=self.O)
        self.best_up = math.inf
        corners_ok = self.S * self.A * self.O <= cfg.corner_budget
        root_key = np.round(self.b0, 11).tobytes()
        self.random_walk(cfg.n_random)
        lo, up = self.bounds()
        history = [(self.elapsed(), *m.bounds_to_file_sense(lo, up))]
        status, it = Status.MAX_ITER, 0
        k_prune, p_prune = max(64, 2 * self.K), 256
        arms = ["trial"] + (["sweep"] if cfg.sweeps else []) + (["lower"] if cfg.lower_trials else [])
        rate = dict.fromkeys(arms, math.inf)
        t_used = self.t_used = dict.fromkeys(arms, 0.0)
        bar = progress_bar(enabled=cfg.progress, desc=cfg.sampling, unit="trial")
        while True:
            lo, up = self.bounds()
            target = self.target(lo, up)
            if up - lo <= target:
                status = Status.CONVERGED
                break
            if self.timed_out or time.perf_counter() > self.deadline:
                status = Status.TIME_LIMIT
                break
            if it >= cfg.max_trials:
                status = Status.MAX_ITER
                break
            # three kinds of step compete for the time: a trial, a sweep over all points, a lower-bound
            # trial; each runs when its recent rate of gap reduction at b0 (per second, averaged) is the
            # best, and any kind below min_share of the time so far runs first
            used = sum(t_used.values())
            starved = [a for a in arms if t_used[a] < cfg.min_share * used]
            arm = starved[0] if starved else max(arms, key=lambda a: rate[a])
            t_start = time.perf_counter()
            eps = max(target, cfg.kappa * (up - lo), 1e-300)
            if arm == "trial":
                it += 1
                self.trial(eps)
                if corners_ok and it % 8 == 0 and time.perf_counter() < self.deadline:
                    self.corners_backup()
            elif arm == "sweep":
                self.sweep()
            else:
                # deep enough that gamma^t * span is below the trial precision, at most lower_depth / (1 - gamma)
                depth = int(math.log(eps / span) / math.log(self.g)) + 1 if span > eps else 1
                self.lower_trial(min(cfg.max_depth, depth, int(cfg.lower_depth / (1.0 - self.g)) + 1))
            dt = max(time.perf_counter() - t_start, 1e-6)
            t_used[arm] += dt
            lo1, up1 = self.bounds()
            r = ((up - lo) - (up1 - lo1)) / dt
            rate[arm] = r if math.isinf(rate[arm]) else 0.5 * rate[arm] + 0.5 * r
            if self.K >= k_prune:
                self.prune_alphas()
                k_prune = max(64, 2 * self.K)
            if self.U.P >= p_prune:
                self.U.prune(root_key)
                p_prune = max(256, 2 * self.U.P)
            lo2, up2 = self.bounds()
            if (lo2, up2) != (lo, up):
                history.append((self.elapsed(), *m.bounds_to_file_sense(lo2, up2)))
            bar.update(1)
            bar.set_postfix_str(f"lower {lo2:.6g} upper {up2:.6g}", refresh=False)
        bar.close()
        # the final LP prune only shrinks the policy; HiGHS takes about 2 ms per vector, so a solve that
        # certified in a fraction of a second is not made several times slower by it
        if (32 <= self.K and self.K * self.S <= cfg.lp_prune_max and time.perf_counter() < self.deadline
                and 0.002 * self.K <= 0.25 * self.elapsed()):
            al, ac = lp_prune(self.alphas, self._ac[:self.K])
            if float((al @ self.b0).max()) >= lo - 1e-9 * (1 + abs(lo)):
                self._al[:al.shape[0]], self._ac[:al.shape[0]], self.K = al, ac, al.shape[0]
        history.append((self.elapsed(), *m.bounds_to_file_sense(lo, up)))
        return self.result(status, it, lo, up, tuple(history))

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def result(self, status: Status, it: int, lo: float, up: float, history: tuple) -> SolveResult:
        m, cfg = self.m, self.cfg
        flo, fup = m.bounds_to_file_sense(lo, up)
        target = self.target(lo, up)
        policy = AlphaVectorPolicy(m.to_file_sense(self.alphas), self._ac[:self.K].copy(), values=m.values,
                                   model=m, name=cfg.sampling)
        msg = {
            Status.CONVERGED: f"gap {up - lo:.3g} <= {target:.3g} at the start belief",
            Status.TIME_LIMIT: f"time limit {cfg.time_limit:g} s reached with gap {up - lo:.3g}",
            Status.MAX_ITER: f"{it} trials reached with gap {up - lo:.3g}",
        }[status]
        return SolveResult(
            status=status, message=msg, policy=policy, value=float(m.to_file_sense(lo)), lower=flo, upper=fup,
            method=cfg.sampling, n_iter=it, wall_time_s=self.elapsed(), history=history,
            extra={"n_alpha": int(self.K), "n_points": int(self.U.P), "n_backups": int(self.n_backups),
                   "n_beliefs": int(self.NB), "abs_gap_target": float(target), "sampling": cfg.sampling,
                   "discount": m.discount, "values": m.values,
                   "seconds_by_step": {k: round(v, 3) for k, v in self.t_used.items()}},
        )
