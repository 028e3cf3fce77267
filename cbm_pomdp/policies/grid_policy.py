"""The grid controller: the belief-grid LP's policy run as a controller of the CBM POMDP.

:class:`GridPolicy` runs the exact belief filter (:mod:`cbm_pomdp.observe.belief`) and acts by
``argmin_a Q(b, a)`` with the barycentric lookup of the grid MDP's values for NONE,
``Q(b, NONE) = sum_k lambda_k Q(v_k, NONE)`` over the vertices ``v_k`` of the Freudenthal simplex
containing ``b`` (:meth:`~cbm_pomdp.finite.grid.FreudenthalGrid.barycentric`), the inspection
``Q(b, IN) = c_i + b . (det cp) + P(clean | b) Q(b_clean, NONE)`` (a clean report: the component goes
on; ``c_i + b . (det cp) + b(0) h(R)`` under perfect inspection), and ``b . cp`` (PM) and
``c_i + b . cp`` (IN+PM). Beliefs range over the ``m`` alive states (0 = new). Its Monte
Carlo cost is achievable (an upper bound on ``g*`` up to sampling error). The grid MDP, its LP and the
construction of this policy from the LP's bias are in :mod:`cbm_pomdp.solvers.grid_lp`.

:meth:`GridPolicy.mc_kernel` supplies compiled decision functions for
:func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc`; :func:`_interp` is the scalar, compiled form of
:meth:`FreudenthalGrid.barycentric` that the per-step kernel needs (the vectorised numpy method serves
whole batches of beliefs and cannot run inside a numba loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from cbm_pomdp.finite.grid import SNAP, FreudenthalGrid
from cbm_pomdp.model import Action, State
from cbm_pomdp.observe.belief import MaintenancePOMDP, e_new
from cbm_pomdp.policies._belief_kernels import belief_init, belief_update, filter_step
from cbm_pomdp.protocols import MCKernel

__all__ = ["GridPolicy"]


@dataclass(frozen=True, eq=False)
class GridPolicy:
    """The grid MDP's policy as a controller of the POMDP (see the module docstring).

    ``info`` is the last decision belief (``e_new`` after a renewal, the clean-inspection update after
    a clean inspection).

    Attributes
    ----------
    grid:
        The Freudenthal grid over the ``m`` alive states.
    q_none:
        ``(N,)`` continue values ``-g + P h`` at the grid points.
    h_renewal:
        The bias of the renewal state ``R`` (a new component before its first step): the continue value
        after a clean inspection under perfect inspection.
    c_i:
        Inspection cost.
    c_p:
        ``(m,)`` preventive replacement cost per alive state.
    pomdp:
        Belief dynamics (filter, inspection).
    """

    grid: FreudenthalGrid
    q_none: np.ndarray
    h_renewal: float
    c_i: float
    c_p: np.ndarray
    pomdp: MaintenancePOMDP
    name: str = "GridLP"

    def initial_info(self) -> np.ndarray:
        return e_new(self.pomdp.m)

    def _belief(self, info: np.ndarray, posterior: np.ndarray) -> np.ndarray:
        o = int(self.pomdp.obs.encode(posterior)[0])
        return self.pomdp.update(info, o)

    def q_values(self, b: np.ndarray) -> np.ndarray:
        """``(n, 4)`` Q-values of NONE, PM, IN, IN+PM at decision beliefs ``b`` ``(n, m)``."""
        b = np.atleast_2d(b)
        idx, lam = self.grid.barycentric(b)
        q = np.empty((len(b), 4))
        q[:, Action.NONE] = np.einsum("nk,nk->n", lam, self.q_none[idx])
        pm = b @ self.c_p
        det = self.pomdp.detection
        q[:, Action.PM] = pm
        p_clean, clean = self.pomdp.inspect(b)
        if self.pomdp.problem.perfect_inspection:
            q_clean = np.full(len(b), float(self.h_renewal))
        else:
            ci, cl = self.grid.barycentric(clean)
            q_clean = np.einsum("nk,nk->n", cl, self.q_none[ci])
        q[:, Action.IN] = self.c_i + b @ (det * self.c_p) + p_clean * q_clean
        q[:, Action.IN_PM] = self.c_i + pm
        return q

    def act_belief(self, b: np.ndarray) -> Action:
        """The action at a decision belief ``b`` ``(m,)``."""
        return Action(int(np.argmin(self.q_values(b)[0])))

    def action(self, info: np.ndarray, posterior: np.ndarray) -> Action:
        return self.act_belief(self._belief(info, posterior))

    def update(self, info: np.ndarray, action: Action, posterior: np.ndarray, revealed: State | None) -> np.ndarray:
        b = self._belief(info, posterior)
        if revealed is not None and int(revealed) == 0:  # a clean inspection
            return self.pomdp.inspect(b)[1][0]
        return b

    def mc_kernel(self, probs: np.ndarray):
        """Compiled decision functions for :func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc` (the ``hook`` engine)."""
        sym = np.ascontiguousarray(self.pomdp.obs.encode(probs), dtype=np.int64)
        binom = np.ascontiguousarray(self.grid._binom)
        params = (np.ascontiguousarray(self.pomdp.detection, dtype=np.float64), np.ascontiguousarray(self.pomdp.Pa),
                  np.ascontiguousarray(self.pomdp.Z), sym, np.ascontiguousarray(self.q_none, dtype=np.float64),
                  float(self.h_renewal), binom, float(self.grid.m), float(self.c_i),
                  np.ascontiguousarray(self.c_p, dtype=np.float64), bool(self.pomdp.problem.perfect_inspection))
        return MCKernel(belief_init, _grid_act, belief_update, params, 4 * self.pomdp.m)


@nb.njit(cache=True)
def _interp(b, q, binom, m):
    """Barycentric interpolation of grid values ``q`` at one belief ``b`` (``n`` states; as FreudenthalGrid)."""
    n = b.shape[0]
    x = np.empty(n)
    acc = 0.0
    for i in range(n - 1, 0, -1):
        acc += b[i]
        x[i] = m * acc
    x[0] = m
    v = np.empty(n, dtype=np.int64)
    d = np.empty(n)
    for i in range(n):
        r = np.floor(x[i] + 0.5)
        if abs(x[i] - r) < SNAP * m:
            x[i] = r
        v[i] = np.int64(np.floor(x[i]))
        d[i] = x[i] - v[i]
    d[0] = 0.0
    order = np.arange(1, n)
    for i in range(1, n - 1):  # stable insertion sort, decreasing d
        j = i
        while j > 0 and d[order[j]] > d[order[j - 1]]:
            t = order[j]
            order[j] = order[j - 1]
            order[j - 1] = t
            j -= 1
    lam = np.empty(n)
    if n == 1:
        lam[0] = 1.0
    else:
        lam[0] = 1.0 - d[order[0]]
        for k in range(1, n - 1):
            lam[k] = d[order[k - 1]] - d[order[k]]
        lam[n - 1] = d[order[n - 2]]
    out = 0.0
    vert = v.copy()
    for k in range(n):
        if k > 0:
            vert[order[k - 1]] += 1
        w = min(max(lam[k], 0.0), 1.0)
        if w > 0.0:
            rank = 0
            for i in range(1, n):
                rank += binom[vert[i] + n - 1 - i, n - i]
            out += w * q[rank]
    return out


@nb.njit(cache=True)
def _grid_act(mem, r, params):
    det, Pa, Z, sym, q_none, h_renewal, binom, m, c_i, cp, perfect = params
    n = Pa.shape[0]
    filter_step(mem, Pa, Z, sym[r])
    b = mem[n:2 * n]
    best = _interp(b, q_none, binom, m)
    a = 0
    pm = 0.0
    for s in range(n):
        pm += b[s] * cp[s]
    if pm < best:
        best = pm
        a = 1
    # inspection: c_i + b . (det cp) + P(clean) Q(b_clean, NONE); mem[3n:4n] holds b_clean
    found = 0.0
    p_clean = 0.0
    for s in range(n):
        found += b[s] * det[s] * cp[s]
        p_clean += b[s] * (1.0 - det[s])
    if perfect:
        q_clean = h_renewal
    elif p_clean > 0.0:
        for s in range(n):
            mem[3 * n + s] = b[s] * (1.0 - det[s]) / p_clean
        q_clean = _interp(mem[3 * n:4 * n], q_none, binom, m)
    else:
        q_clean = 0.0
    q_in = c_i + found + p_clean * q_clean
    if q_in < best:
        best = q_in
        a = 2
    if c_i + pm < best:
        a = 3
    return a
