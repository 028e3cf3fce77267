"""Finite-horizon values of finite POMDPs, for files with ``discount: 1.0`` (and any discount).

Twenty-two of the classic benchmark files are undiscounted (``discount: 1``: bridge-repair, the Cheng
and ejs sets, learning.c*, bulkhead.A, line4-2goals, concert, ...). They are meant for a finite
horizon: the value of the best N-step policy,

    V_N(b0) = max_pi E[ sum_{t=0}^{N-1} gamma^t R(s_t, a_t) | b0 ],     V_0 = 0.

Two routes (``method``):

* ``"tree"``, exact: the beliefs reachable from b0 in t steps are enumerated level by level (equal beliefs
  merged, rounded to 1e-11), then ``V_t(b) = max_a b . R[a] + gamma sum_o P(o | b, a) V_{t+1}(b'_{ao})``
  backwards. Alongside the values, the vector of the chosen conditional plan is built
  (``alpha = R[a] + gamma T[a] sum_o Z[a, :, o] * alpha_{t+1}(b'_{ao})``), so the result carries one
  alpha-vector set per stage. Lower = upper = ``V_N(b0)`` (to rounding).
* ``"point"``, bounds: point-based backups over a fixed belief set (b0, the first levels of the tree and
  random-walk beliefs) for the lower bound (every vector is the value of an N-step plan); for the upper
  bound the finite-horizon fast informed bound (corners) and sawtooth backups at the same beliefs, stage
  by stage. Both bounds are valid for any belief set.
* ``"auto"``: ``"tree"`` when no level exceeds ``max_beliefs``, else ``"point"``.

Why an infinite horizon is ill-posed at gamma = 1: the total reward ``sum_t R`` has no limit in general.
:func:`undiscounted_message` says, for a given file, which case holds, from two certified numbers: the
gain (reward per step in the long run) of the best *blind* policy from b0 (achievable, so a lower bound on
the POMDP's best gain) and the optimal gain of the fully observed MDP (an upper bound), bracketed by
Odoni's bounds on relative value iteration.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from cbm_common import InputError, as_generator
from cbm_pomdp.finite.alpha import AlphaVectorPolicy
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.results import SolveResult, Status

__all__ = ["StagePolicy", "finite_horizon_value", "gain_bounds", "undiscounted_message"]

_METHODS = ("auto", "tree", "point")


@dataclass(frozen=True)
class StagePolicy:
    """A non-stationary policy: ``stages[t]`` is the alpha-vector policy for decision t (t = 0 first)."""

    stages: tuple[AlphaVectorPolicy, ...]

    @property
    def horizon(self) -> int:
        return len(self.stages)

    def act(self, b: np.ndarray, t: int = 0):
        """Action at belief ``b`` (S,) or (N, S) for decision ``t`` (0 <= t < horizon)."""
        if not 0 <= t < len(self.stages):
            raise InputError("t", t, f"must lie in 0..{len(self.stages) - 1}")
        return self.stages[t].act(b)

    def value(self, b: np.ndarray, t: int = 0):
        """Value of the remaining ``horizon - t`` decisions at ``b``."""
        return self.stages[t].value(b)


def gain_bounds(model: FinitePOMDP, n_iter: int = 5000, tol: float = 1e-9) -> tuple[float, float]:
    """Certified bracket ``(blind, mdp)`` on the best long-run reward per step (of ``sign * R``).

    ``blind``: the largest gain of a blind policy "always a" from b0 (Cesaro mean of ``b0 T_a^t R_a``),
    achievable, so a lower bound on the POMDP's best gain. ``mdp``: Odoni's upper bound
    ``max_s (V_n - V_{n-1})(s)`` from relative value iteration on the fully observed MDP, an upper bound on
    the optimal gain of the MDP and hence of the POMDP. ``n_iter`` iterations, earlier exit when the
    span of ``V_n - V_{n-1}`` is below ``tol``.
    """
    T, R = model.T, model.rewards()
    A, S = R.shape
    # blind: Cesaro average of the reward along b0 T_a^t
    blind = -math.inf
    n = min(n_iter, 2000)
    for a in range(A):
        b, tot = model.start.copy(), 0.0
        for _ in range(n):
            tot += b @ R[a]
            b = b @ T[a]
        blind = max(blind, tot / n)
    V = np.zeros(S)
    hi = math.inf
    for _ in range(n_iter):
        Vn = (R + T @ V).max(axis=0)
        d = Vn - V
        hi = min(hi, float(d.max()))
        V = Vn - Vn.max()
        if d.max() - d.min() < tol:
            break
    return float(blind), float(hi)


def undiscounted_message(model: FinitePOMDP) -> str:
    """Why an infinite-horizon value is ill-posed at ``discount = 1`` for this model, and what to do."""
    blind, hi = gain_bounds(model)
    word = "reward" if model.values == "reward" else "cost"
    sign = model.sign
    tol = 1e-9 * (1.0 + float(np.abs(model.R).max()))
    if blind > tol:
        why = (f"a blind policy already collects {sign * blind:.6g} {word} per step for ever (long-run gain), so "
               f"the total {word} of the best policies is {'+' if sign > 0 else '-'}infinity")
    elif hi < -tol:
        why = (f"every policy, even one that sees the state, collects {'at most' if sign > 0 else 'at least'} "
               f"{sign * hi:.6g} {word} per step in "
               f"the long run, so every total is {'-' if sign > 0 else '+'}infinity and no policy has a finite value")
    else:
        why = (f"the best long-run {word} per step lies in [{min(sign * blind, sign * hi):.6g}, "
               f"{max(sign * blind, sign * hi):.6g}]: totals are finite only for policies that stop collecting "
               f"{word}, value iteration need not converge, and the discounted bounds (R / (1 - gamma)) are "
               f"infinite")
    return (f"an infinite horizon with discount 1 is ill-posed for this model: {why}; give a finite horizon "
            f"(finite_horizon_value(model, horizon=N)) or a discount < 1")


def _check(model: FinitePOMDP, horizon, method: str, max_beliefs: int) -> None:
    if not isinstance(horizon, (int, np.integer)) or isinstance(horizon, bool) or horizon < 1:
        raise InputError("horizon", horizon, "must be an integer >= 1")
    if method not in _METHODS:
        raise InputError("method", method, f"must be one of {', '.join(_METHODS)}")
    if max_beliefs < 1:
        raise InputError("max_beliefs", max_beliefs, "must be >= 1")


def _succ(B: np.ndarray, T: np.ndarray, ZT: np.ndarray):
    """Unnormalised successors ``(n, A, O, S)`` and their probabilities ``(n, A, O)``."""
    tau = (B @ T.transpose(1, 0, 2).reshape(T.shape[1], -1)).reshape(B.shape[0], T.shape[0], 1, -1) * ZT[None]
    return tau, tau.sum(axis=3)


def _tree_levels(model: FinitePOMDP, horizon: int, max_beliefs: int, deadline: float):
    """Reachable belief levels ``B_0..B_{N-1}`` with successor indices; ``None`` if a level is too large."""
    T, ZT = model.T, np.ascontiguousarray(model.Z.transpose(0, 2, 1))
    levels, links = [model.start[None].copy()], []
    for _t in range(horizon - 1):
        if time.perf_counter() > deadline:
            return None
        B = levels[-1]
        tau, p = _succ(B, T, ZT)
        live = p > 0
        nxt = tau[live] / p[live][:, None]
        keys = np.round(nxt, 11)
        uniq, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        if uniq.shape[0] > max_beliefs:
            return None
        idx = np.full(p.shape, -1, dtype=np.int64)
        idx[live] = inv.reshape(-1)
        links.append(idx)
        levels.append(nxt[first])
    return levels, links


def _tree(model: FinitePOMDP, horizon: int, levels, links):
    T, Z, R, g = model.T, model.Z, model.rewards(), model.discount
    ZT = np.ascontiguousarray(Z.transpose(0, 2, 1))
    A, S = R.shape
    alpha_next = None                                   # vectors of the level below, (n_{t+1}, S)
    stages = []
    for t in range(horizon - 1, -1, -1):
        B = levels[t]
        n = B.shape[0]
        q = B @ R.T                                     # (n, A)
        if alpha_next is not None:
            idx = links[t]                              # (n, A, O): index in level t+1, -1 if P(o) = 0
            _, p = _succ(B, T, ZT)
            vals = np.einsum("ns,ns->n", levels[t + 1], alpha_next)                # V_{t+1} at level t+1
            q = q + g * (p * np.where(idx >= 0, vals[np.maximum(idx, 0)], 0.0)).sum(axis=2)
        a = q.argmax(axis=1)
        vec = R[a].copy()
        if alpha_next is not None:
            ia = idx[np.arange(n), a]                                              # (n, O)
            succ = np.where((ia >= 0)[..., None], alpha_next[np.maximum(ia, 0)], 0.0)   # (n, O, S)
            y = np.einsum("nos,nos->ns", ZT[a], succ)                             # sum_o Z * alpha'
            vec += g * np.einsum("nst,nt->ns", T[a], y)
        alpha_next = vec
        stages.append(AlphaVectorPolicy(model.to_file_sense(vec), a, values=model.values, model=model,
                                        name=f"stage{t}"))
    v = float(levels[0][0] @ alpha_next[0])
    return v, tuple(reversed(stages))


def _point(model: FinitePOMDP, horizon: int, n_beliefs: int, seed, deadline: float):
    from cbm_pomdp.finite.pbvi import backup, prune, upper_backup

    T, Z, R, g = model.T, model.Z, model.rewards(), model.discount
    rng = as_generator(seed)
    # belief set: b0, the tree's first levels while small, random-walk beliefs
    B = [model.start]
    lv = _tree_levels(model, min(horizon, 6), n_beliefs, deadline)
    if lv is not None:
        B.extend(np.vstack(lv[0][1:]) if len(lv[0]) > 1 else [])
    s, b = int(rng.choice(model.n_states, p=model.start)), model.start
    while len(B) < n_beliefs:
        a = int(rng.integers(model.n_actions))
        s, o, _ = model.sample_step(rng, s, a)
        b = model.belief_update(b, a, o)
        B.append(b)
        if rng.random() < 1.0 / max(2, horizon):
            s, b = int(rng.choice(model.n_states, p=model.start)), model.start
    B = np.unique(np.round(np.array(B), 11), axis=0)
    B = np.vstack([model.start, B])
    A, S = R.shape
    alphas, acts = np.zeros((1, S)), np.zeros(1, dtype=np.int64)
    Q = np.zeros((A, S))
    ZT = np.ascontiguousarray(Z.transpose(0, 2, 1))
    up = np.zeros(B.shape[0])
    stages = []
    timed_out = False
    for _t in range(horizon):
        if time.perf_counter() > deadline:
            timed_out = True
            break
        new, na, _ = backup(alphas, B, T, Z, R, g)
        alphas, acts = prune(new, na, B)
        stages.append(AlphaVectorPolicy(model.to_file_sense(alphas), acts, values=model.values, model=model))
        corners = Q.max(axis=0)
        ub, _ = upper_backup(B, T, Z, R, g, corners, B, up)
        # finite-horizon FIB for the corners of the next stage
        X = (ZT[:, None, :, :] * Q[None, :, None, :]).transpose(0, 3, 2, 1)       # (a, s', o, a')
        Y = np.einsum("ast,atoc->asoc", T, X)
        Q = R + g * Y.max(axis=3).sum(axis=2)
        up = np.minimum(ub, B @ Q.max(axis=0))
    if timed_out:
        return None
    lo = float((alphas @ model.start).max())
    return lo, float(up[0]), tuple(reversed(stages)), B.shape[0]


def finite_horizon_value(model: FinitePOMDP, horizon: int, *, method: str = "auto", max_beliefs: int = 200_000,
                         n_beliefs: int = 500, time_limit: float = 600.0, seed=0) -> SolveResult:
    """The best ``horizon``-step value from the start belief (any discount in [0, 1], 1 included).

    Parameters
    ----------
    model : FinitePOMDP
    horizon : number of decisions N >= 1 (rewards at t = 0..N-1, no terminal value).
    method : ``"tree"`` (exact belief-tree recursion), ``"point"`` (point-based bounds) or ``"auto"``
        (tree when every level has at most ``max_beliefs`` distinct beliefs).
    max_beliefs : largest tree level for ``"tree"``/``"auto"``.
    n_beliefs : size of the belief set of ``"point"``.
    time_limit : seconds; past it the result has status ``TIME_LIMIT`` and no value.
    seed : random-walk beliefs of ``"point"``.

    Returns
    -------
    SolveResult
        ``value``, ``lower``, ``upper`` in the file's sense (``lower == upper`` for ``"tree"``), ``policy`` a
        :class:`StagePolicy` (``horizon`` alpha-vector sets, decision 0 first), ``method``
        (``"finite-horizon-tree"`` or ``"finite-horizon-point"``), ``extra`` (``horizon``, ``n_beliefs``,
        ``discount``, ``values``).
    """
    _check(model, horizon, method, max_beliefs)
    t0 = time.perf_counter()
    deadline = t0 + time_limit
    horizon = int(horizon)
    if method in ("auto", "tree"):
        lv = _tree_levels(model, horizon, max_beliefs, deadline)
        if lv is None and method == "tree":
            if time.perf_counter() > deadline:
                return _limit(model, horizon, "finite-horizon-tree", time_limit, t0)
            raise InputError("max_beliefs", max_beliefs,
                             f"a level of the belief tree to horizon {horizon} has more distinct beliefs; "
                             "raise max_beliefs or use method='point'")
        if lv is not None:
            v, stages = _tree(model, horizon, *lv)
            fv = float(model.to_file_sense(v))
            return SolveResult(Status.OPTIMAL, f"exact {horizon}-step value by belief-tree recursion",
                               StagePolicy(stages), fv, fv, fv, "finite-horizon-tree", horizon,
                               time.perf_counter() - t0, (),
                               {"horizon": horizon, "n_beliefs": int(sum(x.shape[0] for x in lv[0])),
                                "discount": model.discount, "values": model.values})
    out = _point(model, horizon, n_beliefs, seed, deadline)
    if out is None:
        return _limit(model, horizon, "finite-horizon-point", time_limit, t0)
    lo, up, stages, nb = out
    flo, fup = model.bounds_to_file_sense(lo, up)
    return SolveResult(Status.CONVERGED if up - lo <= 1e-9 * (1 + abs(lo)) else Status.MAX_ITER,
                       f"point-based {horizon}-step bounds on {nb} beliefs: gap {up - lo:.3g}",
                       StagePolicy(stages), float(model.to_file_sense(lo)), flo, fup, "finite-horizon-point",
                       horizon, time.perf_counter() - t0, (),
                       {"horizon": horizon, "n_beliefs": nb, "discount": model.discount, "values": model.values})


def _limit(model, horizon, method, time_limit, t0) -> SolveResult:
    return SolveResult(Status.TIME_LIMIT, f"time limit {time_limit:g} s reached before the {horizon}-step value",
                       None, math.nan, math.nan, math.nan, method, 0, time.perf_counter() - t0, (),
                       {"horizon": horizon, "discount": model.discount, "values": model.values})
