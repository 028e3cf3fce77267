"""Compiled loops of the CBM POMDP: the sawtooth lower bound and the belief-policy Monte Carlo hook.

* :func:`sawtooth_lower` is the cost-minimisation form of :func:`cbm_pomdp.finite.pbvi.sawtooth` (the same
  interpolation on the negated problem), with points sorted by excess so that the scan stops early:
  ``phi_i(q) <= sum(q)`` for a normalised point, so once ``excess_i * sum(q)`` is below the best
  value found, no later point can beat it. It is tested against the numpy reference.
* ``belief_init`` / ``belief_act`` / ``belief_update`` follow the ``mc_kernel`` hook of
  :mod:`cbm_pomdp.evaluation.montecarlo`; ``mem[0:4]`` is the decision belief of the previous step (``e_H`` after a
  renewal or a clean inspection), ``mem[4:8]`` the belief after this step's observation. ``params`` is
  ``(P4 (4, 5), Z (4, O), sym (N,) int64, A (K, 4), act (K,) int64)`` with the plans' values
  ``A = cost - g * length`` at the solved rate and ``sym[r]`` the symbol of bank row ``r``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["belief_act", "belief_init", "belief_update", "filter_step", "sawtooth_lower"]


@nb.njit(cache=True)
def _sawtooth_sorted(Q, corners, pts_inv, pts_pos, exc, out):
    m = Q.shape[0]
    P = exc.shape[0]
    for j in range(m):
        base = 0.0
        tot = 0.0
        for s in range(4):
            base += Q[j, s] * corners[s]
            tot += Q[j, s]
        best = 0.0
        for i in range(P):
            if exc[i] * tot <= best:
                break
            phi = np.inf
            for s in range(4):
                if pts_pos[i, s]:
                    r = Q[j, s] * pts_inv[i, s]
                    if r < phi:
                        phi = r
            v = phi * exc[i]
            if v > best:
                best = v
        out[j] = base + best


def sawtooth_lower(Q: np.ndarray, corners: np.ndarray, points: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sawtooth **lower** bound of a concave (cost) value at ``Q (m, 4)`` (unnormalised allowed).

    ``Q . corners + max(0, max_i (values_i - points_i . corners) * min_{s: points_i(s) > 0} Q(s) / points_i(s))``
    for lower bounds ``corners (4,)`` at the corners and ``values (P,)`` at normalised ``points (P, 4)``.
    """
    Q = np.ascontiguousarray(Q, dtype=np.float64)
    out = np.empty(Q.shape[0])
    exc = values - points @ corners
    useful = exc > 0
    pts, exc = points[useful], exc[useful]
    order = np.argsort(-exc)
    pts, exc = pts[order], np.ascontiguousarray(exc[order])
    pos = pts > 0
    inv = np.where(pos, 1.0 / np.where(pos, pts, 1.0), 0.0)
    _sawtooth_sorted(Q, np.ascontiguousarray(corners, dtype=np.float64), np.ascontiguousarray(inv),
                     np.ascontiguousarray(pos), exc, out)
    return out


@nb.njit(cache=True)
def belief_init(mem, params):
    mem[0] = 1.0
    mem[1] = 0.0
    mem[2] = 0.0
    mem[3] = 0.0


@nb.njit(cache=True)
def filter_step(mem, P4, Z, o):
    """One belief-filter step in place: ``mem[4:8]`` <- posterior after symbol ``o``, ``mem[8:12]`` <- prediction.

    ``mem[0:4]`` is the previous decision belief; ``P4 (4, 5)`` the transition rows of H, O, I, B and
    ``Z (4, O)`` the observation model. The step is conditioned on survival (failure is observed); a
    symbol the model deems impossible keeps the (normalised) prediction. Shared by every belief-based
    controller (the POMDP policy and the grid policy).
    """
    tot = 0.0
    alive = 0.0
    for t in range(4):
        q = 0.0
        for s in range(4):
            q += mem[s] * P4[s, t]
        alive += q
        u = q * Z[t, o]
        mem[4 + t] = u
        mem[8 + t] = q
        tot += u
    for t in range(4):
        mem[4 + t] = mem[4 + t] / tot if tot > 0.0 else mem[8 + t] / alive


@nb.njit(cache=True)
def belief_act(mem, r, params):
    P4, Z, sym, A, act = params
    filter_step(mem, P4, Z, sym[r])
    best = np.inf
    a = 0
    for k in range(A.shape[0]):
        v = A[k, 0] * mem[4] + A[k, 1] * mem[5] + A[k, 2] * mem[6] + A[k, 3] * mem[7]
        if v < best:
            best = v
            a = act[k]
    return a


@nb.njit(cache=True)
def belief_update(mem, action, r, revealed, params):
    if revealed == 0:
        mem[0] = 1.0
        mem[1] = 0.0
        mem[2] = 0.0
        mem[3] = 0.0
    else:
        for s in range(4):
            mem[s] = mem[4 + s]
