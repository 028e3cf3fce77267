"""Compiled loops of the CBM POMDP: the sawtooth lower bound and the belief-policy Monte Carlo hook.

* :func:`sawtooth_lower` is the cost-minimisation form of :func:`cbm_pomdp.finite.pbvi.sawtooth` (the same
  interpolation on the negated problem), with points sorted by excess so that the scan stops early:
  ``phi_i(q) <= sum(q)`` for a normalised point, so once ``excess_i * sum(q)`` is below the best
  value found, no later point can beat it. It is tested against the numpy reference.
* ``belief_init`` / ``belief_act`` / ``belief_update`` follow the ``mc_kernel`` hook of
  :mod:`cbm_pomdp.evaluation.montecarlo` for ``m`` alive states (canonical order, 0 = new);
  ``mem[0:m]`` is the decision belief of the previous step (``e_new`` after a renewal),
  ``mem[m:2m]`` the belief after this step's observation and ``mem[2m:3m]`` the prediction
  (``mem`` has ``3 m`` entries). ``params`` is ``(detect (m,), Pa (m, m+1), Z (m, O), sym (N,) int64,
  A (K, m), act (K,) int64)`` with the plans' values ``A = cost - g * length`` at the solved rate and
  ``sym[r]`` the symbol of bank row ``r``. Every belief-based controller puts ``detect`` (the
  inspection's report probabilities) first in its ``params``: after a clean inspection
  (``revealed == 0``) :func:`belief_update` sets the belief to ``b(s) (1 - detect[s])`` normalised
  (``e_new`` under perfect inspection).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["belief_act", "belief_init", "belief_update", "filter_step", "sawtooth_lower"]


@nb.njit(cache=True)
def _sawtooth_sorted(Q, corners, alphas, pts_inv, pts_pos, pts_c, pts_a, vals, exc, out):
    m = Q.shape[0]
    n = Q.shape[1]
    P = exc.shape[0]
    K = alphas.shape[0]
    qa = np.empty(K)
    for j in range(m):
        base_c = 0.0
        tot = 0.0
        for s in range(n):
            base_c += Q[j, s] * corners[s]
            tot += Q[j, s]
        base = base_c
        for k in range(K):
            v = 0.0
            for s in range(n):
                v += Q[j, s] * alphas[k, s]
            qa[k] = v
        if K > 0:
            fq = qa.min()
            if fq > base:
                base = fq
        best = base
        for i in range(P):
            if base + exc[i] * tot <= best:
                break
            phi = np.inf
            for s in range(n):
                if pts_pos[i, s]:
                    r = Q[j, s] * pts_inv[i, s]
                    if r < phi:
                        phi = r
            if K == 0:  # the plain sawtooth (the same arithmetic as the reference)
                v = base + phi * exc[i]
            else:  # the residual q - phi b_i on the corners or on the linear lower bounds
                rest = base_c - phi * pts_c[i]
                fr = qa[0] - phi * pts_a[i, 0]
                for k in range(1, K):
                    fr = min(fr, qa[k] - phi * pts_a[i, k])
                v = phi * vals[i] + max(rest, fr)
            if v > best:
                best = v
        out[j] = best


def sawtooth_lower(Q: np.ndarray, corners: np.ndarray, points: np.ndarray, values: np.ndarray,
                   alphas: np.ndarray | None = None) -> np.ndarray:
    """Sawtooth **lower** bound of a concave (cost) value at ``Q (k, m)`` (unnormalised allowed).

    ``Q . corners + max(0, max_i (values_i - points_i . corners) * min_{s: points_i(s) > 0} Q(s) / points_i(s))``
    for lower bounds ``corners (m,)`` at the corners and ``values (P,)`` at normalised ``points (P, m)``.

    With ``alphas (K, m)``, vectors whose minimum ``f(b) = min_k b . alphas_k`` is a lower bound too
    (e.g. the fast informed bound), the residual ``r = q - phi_i b_i`` is bounded by the larger of
    ``r . corners`` and ``f(r)``, and ``f(q)`` joins the base: for a concave value extended with degree 1,
    ``V(q) >= V(phi b_i) + V(r) >= phi v_i + max(r . corners, f(r))``. The early exit uses
    ``f(r) <= f(q) - phi f(b_i)`` (superadditivity of ``f``) with ``exc_i`` the larger of both excesses.
    """
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    corners = np.ascontiguousarray(corners, dtype=np.float64)
    A = np.zeros((0, Q.shape[1])) if alphas is None else np.ascontiguousarray(alphas, dtype=np.float64)
    out = np.empty(Q.shape[0])
    pc = points @ corners
    pa = points @ A.T                                  # (P, K)
    exc = values - pc
    if len(A):
        exc = np.maximum(exc, values - pa.min(axis=1))
    useful = exc > 0
    order = np.argsort(-exc[useful])
    pts, exc = points[useful][order], np.ascontiguousarray(exc[useful][order])
    pos = pts > 0
    inv = np.where(pos, 1.0 / np.where(pos, pts, 1.0), 0.0)
    _sawtooth_sorted(Q, corners, A, np.ascontiguousarray(inv), np.ascontiguousarray(pos),
                     np.ascontiguousarray(pc[useful][order]), np.ascontiguousarray(pa[useful][order]),
                     np.ascontiguousarray(values[useful][order], dtype=np.float64), exc, out)
    return out


@nb.njit(cache=True)
def belief_init(mem, params):
    m = params[0].shape[0]
    mem[0] = 1.0
    for s in range(1, m):
        mem[s] = 0.0


@nb.njit(cache=True)
def filter_step(mem, Pa, Z, o):
    """One belief-filter step in place: ``mem[m:2m]`` <- posterior after symbol ``o``, ``mem[2m:3m]`` <- prediction.

    ``mem[0:m]`` is the previous decision belief; ``Pa (m, m+1)`` the transition rows of the alive
    states and ``Z (m, O)`` the observation model. The step is conditioned on survival (failure is
    observed); a symbol the model deems impossible keeps the (normalised) prediction. Shared by
    every belief-based controller (the POMDP policy and the grid policy).
    """
    m = Pa.shape[0]
    tot = 0.0
    alive = 0.0
    for t in range(m):
        q = 0.0
        for s in range(m):
            q += mem[s] * Pa[s, t]
        alive += q
        u = q * Z[t, o]
        mem[m + t] = u
        mem[2 * m + t] = q
        tot += u
    for t in range(m):
        mem[m + t] = mem[m + t] / tot if tot > 0.0 else mem[2 * m + t] / alive


@nb.njit(cache=True)
def belief_act(mem, r, params):
    _, Pa, Z, sym, A, act = params
    m = Pa.shape[0]
    filter_step(mem, Pa, Z, sym[r])
    best = np.inf
    a = 0
    for k in range(A.shape[0]):
        v = 0.0
        for s in range(m):
            v += A[k, s] * mem[m + s]
        if v < best:
            best = v
            a = act[k]
    return a


@nb.njit(cache=True)
def belief_update(mem, action, r, revealed, params):
    det = params[0]
    m = det.shape[0]
    if revealed == 0:  # a clean inspection: b(s) (1 - detect[s]), normalised (e_new if impossible)
        tot = 0.0
        for s in range(m):
            tot += mem[m + s] * (1.0 - det[s])
        for s in range(m):
            if tot > 0.0:
                mem[s] = mem[m + s] * (1.0 - det[s]) / tot
            else:
                mem[s] = 1.0 if s == 0 else 0.0
    else:
        for s in range(m):
            mem[s] = mem[m + s]
