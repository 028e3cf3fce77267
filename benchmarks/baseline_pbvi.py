"""Baseline: plain point-based value iteration (Pineau, Gordon and Thrun 2003) in vectorised numpy.

What a researcher writes for a paper's baseline, independent of ``cbm_pomdp``'s solvers: a lower bound
only (no certificate), synchronous backups of every belief at once through the projections
``G[a, o] = gamma T[a] diag(Z[a, :, o]) alpha^T``, and belief expansion by stochastic simulation with
exploratory actions (SSEA: from every belief, one simulated successor per action; the one farthest in L1
from the set joins it). Starts from the blind-policy vectors.

``pbvi_time_to(model, target, time_limit)`` returns the seconds until ``max_k alpha_k . b0 >= target``
(``inf`` if not reached), the measure the suite benchmark compares with.
"""

from __future__ import annotations

import time

import numpy as np


def _blind(T: np.ndarray, R: np.ndarray, g: float) -> np.ndarray:
    S = T.shape[1]
    return np.stack([np.linalg.solve(np.eye(S) - g * T[a], R[a]) for a in range(T.shape[0])])


def pbvi_backup(B: np.ndarray, alpha: np.ndarray, T: np.ndarray, Z: np.ndarray, R: np.ndarray,
                g: float, chunk: int = 2_000_000) -> np.ndarray:
    """One synchronous point-based backup at beliefs ``B (N, S)``; returns the new vectors (N, S)."""
    A, S, O = Z.shape
    K = alpha.shape[0]
    G = g * np.einsum("ast,ato,kt->aosk", T, Z, alpha)                 # (A, O, S, K)
    out = np.empty_like(B)
    step = max(1, chunk // (A * O * K))
    for i in range(0, B.shape[0], step):
        Bi = B[i:i + step]
        sc = np.einsum("ns,aosk->naok", Bi, G)                         # (n, A, O, K)
        best = sc.argmax(axis=3)
        # alpha_{n,a} = R[a] + sum_o G[a, o, :, best]
        vec = R[None] + np.stack([G[a, np.arange(O)[None, :], :, best[:, a]].sum(axis=1) for a in range(A)], 1)
        a_star = np.einsum("ns,nas->na", Bi, vec).argmax(axis=1)
        out[i:i + step] = vec[np.arange(Bi.shape[0]), a_star]
    return out


def expand(B: np.ndarray, T: np.ndarray, Z: np.ndarray, rng: np.random.Generator,
           deadline: float = float("inf")) -> np.ndarray:
    """SSEA: for each belief and action, simulate one step; add each belief's farthest successor
    (until ``deadline``, a ``time.perf_counter()`` value)."""
    A, S, O = Z.shape
    new = []
    for b in B:
        if time.perf_counter() > deadline:
            break
        cands = []
        for a in range(A):
            s = rng.choice(S, p=b)
            s2 = rng.choice(S, p=T[a, s])
            o = rng.choice(O, p=Z[a, s2])
            un = (b @ T[a]) * Z[a, :, o]
            cands.append(un / un.sum())
        cands = np.array(cands)
        pool = np.vstack([B] + new) if new else B
        dist = np.abs(cands[:, None, :] - pool[None]).sum(axis=2).min(axis=1)
        if dist.max() > 1e-9:
            new.append(cands[dist.argmax()][None])
    return np.vstack([B] + new) if new else B


def pbvi_time_to(model, target: float, time_limit: float = 60.0, backups_per_expansion: int = 5,
                 seed: int = 0) -> tuple[float, float]:
    """Seconds until the lower bound at b0 reaches ``target`` (maximisation sense of ``model.rewards()``).

    Returns ``(seconds or inf, lower bound reached)``.
    """
    T, Z, R, g = np.asarray(model.T), np.asarray(model.Z), model.rewards(), model.discount
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    b0 = np.asarray(model.start)
    alpha = _blind(T, R, g)
    B = b0[None]
    lower = float((alpha @ b0).max())
    while time.perf_counter() - t0 < time_limit:
        for _ in range(backups_per_expansion):
            alpha = np.unique(np.round(pbvi_backup(B, alpha, T, Z, R, g), 12), axis=0)
            lower = max(lower, float((alpha @ b0).max()))
            if lower >= target:
                return time.perf_counter() - t0, lower
            if time.perf_counter() - t0 > time_limit:
                break
        B = expand(B, T, Z, rng, deadline=t0 + time_limit)
    return float("inf"), lower
