"""Numba kernels of the heuristic-search solver (:mod:`cbm_pomdp.finite.hsvi`).

The sawtooth upper bound is stored as CSR rows of its points: for point ``i`` the non-zero states
``indices[indptr[i]:indptr[i+1]]``, the inverses ``inv`` of the belief there, and the point's excess
``exc[i] = v_i - b_i . corners`` (only negative excesses lower the bound).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["sawtooth_excluding_self", "sawtooth_ordered"]


@njit(cache=True, inline="always")
def _tooth(X, j, indptr, indices, inv, i, e, best):  # pragma: no cover - compiled
    """``min_{k in row i} X[j, indices[k]] * inv[k]``, stopped early once ``r * e >= best`` (e < 0)."""
    r = np.inf
    for k in range(indptr[i], indptr[i + 1]):
        v = X[j, indices[k]] * inv[k]
        if v < r:
            r = v
            if r * e >= best:
                break
    return r


@njit(cache=True)
def sawtooth_excluding_self(X, indptr, indices, inv, exc, out):  # pragma: no cover - compiled
    """``out[j] = min(0, min_{i != j} exc[i] * min_{k in row i} X[j, indices[k]] * inv[k])``.

    ``X (P, S)`` are the points themselves (row j of X is point j): the sawtooth correction that the
    *other* points give at each point, used to drop points that the rest already dominate.
    """
    for j in range(X.shape[0]):
        best = 0.0
        for i in range(exc.shape[0]):
            if i == j or exc[i] >= 0.0:
                continue
            r = _tooth(X, j, indptr, indices, inv, i, exc[i], best)
            if r * exc[i] < best:
                best = r * exc[i]
        out[j] = best


@njit(cache=True)
def sawtooth_ordered(Q, mass, order, indptr, indices, inv, exc, out):  # pragma: no cover - compiled
    """``out[m] = min(0, min_i exc[i] * min_{k in row i} Q[m, indices[k]] * inv[k])``, points visited by ``order``.

    ``order`` sorts the points by ``exc`` ascending (most negative first). Since the ratio
    ``min_s q(s) / b_i(s)`` is at most the mass ``sum(q)`` of the query (both are distributions up to
    scale), point i can lower the result only while ``exc[i] * mass[m] < best``: the scan stops there.
    """
    for m in range(Q.shape[0]):
        best = 0.0
        cap = mass[m]
        for j in range(order.shape[0]):
            i = order[j]
            e = exc[i]
            if e * cap >= best:
                break
            r = _tooth(Q, m, indptr, indices, inv, i, e, best)
            if r * e < best:
                best = r * e
        out[m] = best
