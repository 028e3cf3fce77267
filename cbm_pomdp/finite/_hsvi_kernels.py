"""Numba kernels of the heuristic-search solver (:mod:`cbm_pomdp.finite.hsvi`).

The sawtooth upper bound is stored as CSR rows of its points: for point ``i`` the non-zero states
``indices[indptr[i]:indptr[i+1]]``, the inverses ``inv`` of the belief there, and the point's excess
``exc[i] = v_i - b_i . corners`` (only negative excesses lower the bound).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["lp_prune_points", "lp_sweep", "lp_upper", "lp_weights", "sawtooth_excluding_self", "sawtooth_ordered",
           "support_masks"]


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


@njit(cache=True)
def support_masks(X):  # pragma: no cover - compiled
    """Bit masks of the supports of the rows of ``X (M, S)``: ``(M, ceil(S / 64))`` unsigned words."""
    M, S = X.shape
    nw = (S + 63) // 64
    out = np.zeros((M, nw), dtype=np.uint64)
    for m in range(M):
        for s in range(S):
            if X[m, s] > 0.0:
                out[m, s // 64] |= np.uint64(1) << np.uint64(s % 64)
    return out


@njit(cache=True)
def _lp_one(Qm, tot, dense, val, c, pmask, active, max_iter, basis, lam):  # pragma: no cover - compiled
    """The LP of :func:`lp_upper` at one query ``Qm (S,)`` of mass ``tot``; returns ``(value, n)``.

    ``basis (S,)`` holds on return the final basis over the ``n`` support rows (point i >= 0, slack of
    support row r: ``-1 - r``) and ``lam (S,)`` the certified weight of each (the clipped and scaled
    simplex weight of a point, 0 for a slack), so that ``sum_r lam[r] dense[basis[r]] <= b``.
    (A warm start from the last sweep's basis was tried: equal values, but the chains' gaps at 60 s
    were worse, 0.65-0.75 % against 0.52 % on 9 states, degenerate pivots likely.)
    """
    S = Qm.shape[0]
    P = dense.shape[0]
    nw = pmask.shape[1]
    qm = np.zeros(nw, dtype=np.uint64)
    sup = np.empty(S, dtype=np.int64)
    n = 0
    for s in range(S):
        if Qm[s] > 0.0:
            sup[n] = s
            n += 1
            qm[s // 64] |= np.uint64(1) << np.uint64(s % 64)
    b = np.empty(n)
    base = 0.0
    for r in range(n):
        b[r] = Qm[sup[r]] / tot
        base += b[r] * c[sup[r]]
    elig = np.empty(P, dtype=np.int64)
    ne = 0
    for i in range(P):
        if not active[i]:
            continue
        ok = True
        for w in range(nw):
            if pmask[i, w] & ~qm[w]:
                ok = False
                break
        if ok:
            elig[ne] = i
            ne += 1
    if ne == 0:
        for r in range(n):
            basis[r] = -1 - r
            lam[r] = 0.0
        return base, n
    Binv = np.zeros((n, n))
    x = b.copy()
    cB = np.empty(n)
    inbasis = np.zeros(P, dtype=np.bool_)
    slack_in = np.zeros(n, dtype=np.bool_)
    for r in range(n):
        basis[r] = -1 - r
        Binv[r, r] = 1.0
        cB[r] = c[sup[r]]
        slack_in[r] = True
    y = np.empty(n)
    col = np.empty(n)
    scale = 1.0 + abs(base)
    for _ in range(max_iter):
        for r in range(n):
            acc = 0.0
            for q in range(n):
                acc += cB[q] * Binv[q, r]
            y[r] = acc
        best = -1e-12 * scale
        enter = 0
        found = False
        for r in range(n):
            if not slack_in[r]:
                d = c[sup[r]] - y[r]
                if d < best:
                    best, enter, found = d, -1 - r, True
        for e in range(ne):
            i = elig[e]
            if inbasis[i]:
                continue
            d = val[i]
            for r in range(n):
                d -= dense[i, sup[r]] * y[r]
            if d < best:
                best, enter, found = d, i, True
        if not found:
            break
        for r in range(n):
            acc = 0.0
            if enter >= 0:
                for q in range(n):
                    acc += Binv[r, q] * dense[enter, sup[q]]
            else:
                acc = Binv[r, -1 - enter]
            col[r] = acc
        leave = -1
        theta = np.inf
        for r in range(n):
            if col[r] > 1e-11:
                t = x[r] / col[r]
                if t < theta:
                    theta, leave = t, r
        if leave < 0:
            break
        piv = col[leave]
        for q in range(n):
            Binv[leave, q] /= piv
        for r in range(n):
            if r != leave and col[r] != 0.0:
                f = col[r]
                for q in range(n):
                    Binv[r, q] -= f * Binv[leave, q]
                x[r] -= f * theta
        x[leave] = theta
        old = basis[leave]
        if old >= 0:
            inbasis[old] = False
        else:
            slack_in[-1 - old] = False
        basis[leave] = enter
        if enter >= 0:
            inbasis[enter] = True
            cB[leave] = val[enter]
        else:
            slack_in[-1 - enter] = True
            cB[leave] = c[sup[-1 - enter]]
    # certificate: clipped weights, scaled so that their mixture stays inside b
    mix = np.zeros(n)
    corr = 0.0
    for r in range(n):
        i = basis[r]
        if i >= 0 and x[r] > 0.0:
            e = val[i]
            for q in range(n):
                mix[q] += x[r] * dense[i, sup[q]]
                e -= dense[i, sup[q]] * c[sup[q]]
            corr += x[r] * e
    t = 1.0
    for q in range(n):
        if mix[q] > b[q]:
            t = min(t, b[q] / mix[q])
    for r in range(n):
        lam[r] = t * x[r] if (basis[r] >= 0 and x[r] > 0.0) else 0.0
    return base + min(t * corr, 0.0), n


@njit(cache=True)
def lp_upper(Q, mass, dense, val, c, pmask, active, out, max_iter):  # pragma: no cover - compiled
    """Lower convex envelope of the points ``(dense[i], val[i])`` and the corners ``c`` at each row of ``Q``.

    For ``b = Q[m] / mass[m]`` the LP ``min sum_i lam_i val_i + mu . c`` s.t. ``sum_i lam_i dense[i] + mu = b``,
    ``lam, mu >= 0`` (only points with ``active[i]`` and support inside b's, since ``mu >= 0``) is solved by
    the primal simplex from the slack basis ``mu = b`` (Dantzig's rule, at most ``max_iter`` pivots), on the
    support of b only. Every simplex iterate is feasible, so any of them is an upper bound; the result is
    certified from the final weights: ``lam`` clipped at 0 and scaled by ``t <= 1`` so that
    ``sum_i lam_i dense[i] <= b`` holds in floating point, then ``out[m] = mass[m] * (b . c +
    sum_i lam_i (val_i - dense[i] . c))`` (never above ``mass[m] * b . c``).
    """
    basis = np.empty(Q.shape[1], dtype=np.int64)
    lam = np.empty(Q.shape[1])
    for m in range(Q.shape[0]):
        if mass[m] <= 0.0:
            out[m] = 0.0
            continue
        v, _ = _lp_one(Q[m], mass[m], dense, val, c, pmask, active, max_iter, basis, lam)
        out[m] = mass[m] * v


@njit(cache=True, parallel=True)
def lp_weights(Q, mass, dense, val, c, pmask, active, max_iter, idx, w):  # pragma: no cover - compiled
    """The mixtures that :func:`lp_upper` finds, returned instead of their values (rows in parallel).

    For each row ``m`` of ``Q (k, S)`` (mass ``mass[m]``): ``idx[m, :]`` the points of the final basis (-1
    for a slack or an unused slot) and ``w[m, :]`` their weights scaled by the mass, so that
    ``sum_r w[m, r] dense[idx[m, r]] <= Q[m]`` (the remainder goes to the corners). Every row is solved on
    its own, so the result does not depend on the number of threads."""
    S = Q.shape[1]
    for m in prange(Q.shape[0]):
        basis = np.empty(S, dtype=np.int64)
        lam = np.empty(S)
        for r in range(S):
            idx[m, r] = -1
            w[m, r] = 0.0
        if mass[m] > 0.0:
            _, n = _lp_one(Q[m], mass[m], dense, val, c, pmask, active, max_iter, basis, lam)
            k = 0
            for r in range(n):
                if basis[r] >= 0 and lam[r] > 0.0:
                    idx[m, k] = basis[r]
                    w[m, k] = mass[m] * lam[r]
                    k += 1


@njit(cache=True)
def lp_prune_points(dense, val, c, pmask, keep, max_iter):  # pragma: no cover - compiled
    """Mark in ``keep`` the points that the lower envelope of the *other kept* points and the corners does
    not reach at their own belief (``val[j]`` below it by more than a relative 1e-12); visited in order, a
    dropped point is out of the envelope for the later ones, so the envelope stays the same everywhere.
    Points with ``keep[j]`` False on entry are out from the start; ``keep`` is updated in place."""
    P = dense.shape[0]
    one = np.ones(1)
    out = np.empty(1)
    for j in range(P):
        if not keep[j]:
            continue
        keep[j] = False
        lp_upper(dense[j:j + 1], one, dense, val, c, pmask, keep, out, max_iter)
        if out[0] > val[j] + 1e-12 * (1.0 + abs(val[j])):
            keep[j] = True


@njit(cache=True)
def lp_sweep(order, dense, val, c, pmask, T, ZT, R, g, planesT, max_iter):  # pragma: no cover - compiled
    """One Gauss-Seidel pass of upper-bound backups over the points, visited by ``order``.

    For point ``j``: ``v <- min(v, max_a R[a] . b_j + g sum_o U(tau[a, o]))`` with ``tau[a, o] = (b_j @ T[a]) *
    ZT[a, o]`` and ``U = min(lp_upper, max_k tau . planesT[:, k])``, the envelope of the current values, so a
    point visited later already sees the new values of the earlier ones. Every value stays an upper bound
    (the backup of an upper bound is one). Returns the number of points whose value fell.
    """
    A, S, _ = T.shape
    O = ZT.shape[1]
    P = dense.shape[0]
    keep = np.ones(P, dtype=np.bool_)
    basis = np.empty(S, dtype=np.int64)
    lam = np.empty(S)
    n_better = 0
    for j in order:
        best = -np.inf
        for a in range(A):
            pred = np.zeros(S)
            for s in range(S):
                bs = dense[j, s]
                if bs != 0.0:
                    for s2 in range(S):
                        pred[s2] += bs * T[a, s, s2]
            q = 0.0
            for s in range(S):
                q += dense[j, s] * R[a, s]
            Qo = np.empty(S)
            for o in range(O):
                tot = 0.0
                for s2 in range(S):
                    Qo[s2] = pred[s2] * ZT[a, o, s2]
                    tot += Qo[s2]
                if tot <= 0.0:
                    continue
                v, _ = _lp_one(Qo, tot, dense, val, c, pmask, keep, max_iter, basis, lam)
                fv = -np.inf
                for kk in range(planesT.shape[1]):
                    acc = 0.0
                    for s2 in range(S):
                        acc += Qo[s2] * planesT[s2, kk]
                    if acc > fv:
                        fv = acc
                q += g * min(tot * v, fv)
            if q > best:
                best = q
        if best < val[j]:
            val[j] = best
            n_better += 1
    return n_better
