"""A certified LP upper bound on ``V*(b0)`` for any finite discounted POMDP (grid/interpolation MDP).

For a reward problem the optimal value ``V*`` is convex in the belief, so any convex combination of
point values lies above it: ``V*(b') <= sum_k lambda_k V*(p_k)`` when ``sum_k lambda_k p_k = b'``. Fix
a point set ``B`` and, for every successor ``b'`` of a point (one per action and observation), such a
combination of points; the *grid MDP* over ``B`` with rows
``r(b, a) = b . R[a]`` and ``P(p_k | b, a) = sum_o P(o | b, a) lambda_k(b'_{a,o})`` then has the
Bellman operator ``T_B V >= T V`` at ``V*``, so its optimal value is ``>= V*`` on ``B`` (monotone
contraction). It is solved with the discounted LP of :mod:`cbm_pomdp.finite.lp_mdp`, whose certificate
(a super-solution shifted by ``delta / (1 - gamma)``) keeps the bound valid at any solver tolerance.
(Lovejoy 1991; Hauskrecht 2000, "Value-function approximations for POMDPs", JAIR 13: the
interpolation/sawtooth bounds; Yu and Bertsekas 2004 for the average-cost analogue.)

Point set: the corners ``e_s``, the start belief, the beliefs reachable from it by breadth-first
search (at most ``max_points``), and optionally a Freudenthal grid of resolution ``m``.

Combinations (sawtooth form): for a successor ``b'`` and a non-corner point ``p_i`` let
``theta_i = min_{s: p_i(s) > 0} b'(s) / p_i(s)`` (``<= 1``); then
``b' = theta_i p_i + sum_s (b'(s) - theta_i p_i(s)) e_s`` with nonnegative weights summing to 1 (exact,
so a successor that is itself a point gets weight 1 on it). The first round takes the point with the
largest ``theta``; later rounds take the point with the largest sawtooth gain
``theta_i (p_i . v_corner - v_i)`` under the previous round's values. Every round is a valid bound;
the smallest is reported.

Cost files are handled in the maximisation sense (``sign * R``): the bound is then a **lower** bound
on the optimal cost, reported in the file's sense.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from cbm_common import InputError
from cbm_pomdp.finite.lp_mdp import SparseMDP, _dense_mdp_lp, discounted_lp
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pbvi import successors
from cbm_pomdp.results import SolveResult, Status

__all__ = ["DEFAULT_MAX_POINTS", "discounted_grid_bound", "mdp_bound"]

#: Default size of the reachable point set.
DEFAULT_MAX_POINTS = 400
_KEY = 1e-9
_CHUNK = 4_000_000


def _key(b: np.ndarray) -> bytes:
    return np.round(b / _KEY).astype(np.int64).tobytes()


def _reachable(model: FinitePOMDP, max_points: int, time_limit: float) -> np.ndarray:
    """Breadth-first search of beliefs from the start belief (corners first), deduplicated to 1e-9."""
    S = model.n_states
    pts = [np.eye(S)[s] for s in range(S)]
    seen = {_key(p) for p in pts}
    frontier = [model.start]
    if _key(model.start) not in seen:
        seen.add(_key(model.start))
        pts.append(model.start)
    t0 = time.perf_counter()
    while frontier and len(pts) < max_points and time.perf_counter() - t0 < time_limit:
        tau = successors(np.array(frontier), model.T, model.Z)  # (n, A, O, S)
        p = tau.sum(axis=-1)
        nxt = []
        for b in (tau[p > 1e-12] / p[p > 1e-12][:, None]):
            k = _key(b)
            if k not in seen:
                seen.add(k)
                pts.append(b)
                nxt.append(b)
                if len(pts) >= max_points:
                    break
        frontier = nxt
    return np.array(pts)


def _combination(succ: np.ndarray, pts: np.ndarray, inner: np.ndarray, gain_c: np.ndarray | None):
    """For each successor ``(n, S)``: the chosen point index ``(n,)`` and its ``theta`` ``(n,)``."""
    P = pts[inner]  # (k, S)
    pos = P > 0
    inv = np.where(pos, 1.0 / np.where(pos, P, 1.0), 0.0)
    n, S = succ.shape
    best = np.full(n, -1, dtype=np.int64)
    theta = np.zeros(n)
    step = max(1, _CHUNK // max(1, len(P) * S))
    for lo in range(0, n, step):
        X = succ[lo:lo + step]
        th = np.min(np.where(pos[None], X[:, None, :] * inv[None], np.inf), axis=2)  # (c, k)
        th = np.minimum(th, 1.0)
        score = th if gain_c is None else th * gain_c[None, :] + 1e-12 * th
        j = np.argmax(score, axis=1)
        best[lo:lo + step] = inner[j]
        theta[lo:lo + step] = th[np.arange(len(X)), j]
    return best, theta


def _grid_mdp(model: FinitePOMDP, pts: np.ndarray, tau: np.ndarray, values: np.ndarray | None) -> SparseMDP:
    N, S = pts.shape
    A, O = model.n_actions, model.n_obs
    p = tau.sum(axis=-1)  # (N, A, O)
    succ = tau / np.where(p > 0, p, 1.0)[..., None]
    inner = np.flatnonzero(pts.max(axis=1) < 1.0)
    flat = succ.reshape(-1, S)
    gain = None
    if values is not None:
        gain = pts[inner] @ values[:S] - values[inner]  # corners are points 0..S-1
    if len(inner):
        j, th = _combination(flat, pts, inner, gain)
    else:
        j, th = np.zeros(len(flat), dtype=np.int64), np.zeros(len(flat))
    rest = np.clip(flat - th[:, None] * pts[j], 0.0, None)  # corner weights (rounding clipped)
    w = p.reshape(-1)
    row = np.repeat(np.arange(N * A), O)  # row (n, a) = n * A + a
    rows = np.concatenate([row, np.repeat(row, S)])
    cols = np.concatenate([j, np.tile(np.arange(S), len(flat))])
    vals = np.concatenate([w * th, (w[:, None] * rest).ravel()])
    keep = vals > 0
    Pm = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(N * A, N))
    sums = np.asarray(Pm.sum(axis=1)).ravel()
    Pm = (sp.diags(1.0 / sums) @ Pm).tocsr()
    reward = pts @ model.rewards().T  # (N, A)
    return SparseMDP(N, np.repeat(np.arange(N), A), np.tile(np.arange(A), N), Pm, -reward.ravel(),
                     None, tuple(model.actions))


def discounted_grid_bound(
    model: FinitePOMDP,
    max_points: int = DEFAULT_MAX_POINTS,
    resolution: int | None = None,
    rounds: int = 3,
    time_limit: float = 60.0,
    solver_opts: dict | None = None,
) -> SolveResult:
    """Certified bound on ``V*(b0)`` from the grid MDP (module docstring), in the file's sense.

    Returns
    -------
    SolveResult
        ``method="grid-lp"``; for reward files ``upper`` = the bound (``lower`` nan), for cost files
        ``lower`` = the bound. ``extra``: ``n_points``, ``rounds`` (bound per round), ``resolution``.
    """
    t0 = time.perf_counter()
    g = float(model.discount)
    if not g < 1.0:
        raise InputError("discount", model.discount, "the grid bound needs a discount < 1")
    if int(max_points) < model.n_states + 1:
        raise InputError("max_points", max_points, f"must be at least S + 1 = {model.n_states + 1}")
    pts = _reachable(model, int(max_points), 0.3 * time_limit)
    if resolution is not None:
        from cbm_pomdp.finite.grid import FreudenthalGrid, n_grid_points

        m = int(resolution)
        size = n_grid_points(model.n_states, m) if m >= 1 else 0
        if m < 1 or size > 200_000:
            raise InputError("resolution", resolution, f"grid of {size} points over {model.n_states} states is "
                             "too large for the .pomdp grid bound (at most 200000)")
        pts = np.unique(np.vstack([pts, FreudenthalGrid(model.n_states, m).points]), axis=0)
        pts = _corners_first(pts, model)
    b0 = _index(pts, model.start)
    tau = successors(pts, model.T, model.Z)
    weights = np.zeros(len(pts))
    weights[b0] = 1.0
    best, values, history, res = math.inf, None, [], None
    for _ in range(max(1, int(rounds))):
        mdp = _grid_mdp(model, pts, tau, values)
        r = discounted_lp(mdp, g, weights=weights, solver_opts=solver_opts, method="grid-lp")
        if not r.success:
            if res is None:
                return replace(r, extra={**r.extra, "n_points": len(pts)})
            break
        ub = -r.lower  # certified bound on the maximised reward
        history.append(ub)
        if ub < best:
            best, res = ub, r
        values = -np.asarray(r.extra["values"])
        if time.perf_counter() - t0 > time_limit:
            break
    lo, up = model.bounds_to_file_sense(-math.inf, best)
    lo = math.nan if not math.isfinite(lo) else lo
    up = math.nan if not math.isfinite(up) else up
    extra = {"n_points": int(len(pts)), "rounds": history, "resolution": resolution, "discount": g,
             "lp_seconds": res.extra.get("lp_seconds"), "values": model.values}
    return SolveResult(Status.OPTIMAL, f"grid upper bound on the maximised value over {len(pts)} points",
                       None, float(model.to_file_sense(best)), lo, up, "grid-lp", len(history),
                       time.perf_counter() - t0, extra=extra)


def _corners_first(pts: np.ndarray, model: FinitePOMDP) -> np.ndarray:
    S = model.n_states
    corner = pts.max(axis=1) >= 1.0
    order = np.argsort(pts[corner].argmax(axis=1))
    return np.vstack([pts[corner][order][:S], pts[~corner]])


def _index(pts: np.ndarray, b: np.ndarray) -> int:
    d = np.abs(pts - b[None]).sum(axis=1)
    i = int(np.argmin(d))
    if d[i] > 1e-9:
        raise InputError("start", b.tolist(), "start belief missing from the point set")
    return i


def mdp_bound(model: FinitePOMDP, solver_opts: dict | None = None) -> SolveResult:
    """The fully observed MDP's optimum at the start belief, ``b0 . V_MDP`` (``method="lp-mdp"``).

    An upper bound on ``V*(b0)`` for reward files (a lower bound on the cost for cost files), from the
    certified side of the discounted (or, for ``discount = 1``, multichain average) LP.
    """
    T, R, d, values = model.mdp()
    res = _dense_mdp_lp(T, R, discount=d, sense=values, start=model.start, solver_opts=solver_opts)
    if not res.success:
        return res
    if values == "reward":
        lo, up = math.nan, (res.upper if d < 1 else res.value)
    else:
        lo, up = (res.lower if d < 1 else res.value), math.nan
    return replace(res, lower=lo, upper=up, method="lp-mdp",
                   message=f"fully observed MDP at the start belief ({res.message})",
                   extra={k: v for k, v in res.extra.items() if not isinstance(v, np.ndarray)})
