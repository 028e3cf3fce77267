"""The grid controller: the belief-grid LP's policy run as a controller of the CBM POMDP.

:class:`GridPolicy` runs the exact belief filter (:mod:`cbm_pomdp.observe.belief`) and acts by
``argmin_a Q(b, a)`` with the barycentric lookup of the grid MDP's values for NONE,
``Q(b, NONE) = sum_k lambda_k Q(v_k, NONE)`` over the vertices ``v_k`` of the Freudenthal simplex
containing ``b`` (:meth:`~cbm_pomdp.finite.grid.FreudenthalGrid.barycentric`), the exact linear
``Q(b, IN) = c_i + b . h(e_s)`` and the constants ``c_p`` (PM) and ``c_i + c_p`` (IN+PM). Its Monte
Carlo cost is achievable (an upper bound on ``g*`` up to sampling error). The grid MDP, its LP and the
construction of this policy from the LP's bias are in :mod:`cbm_pomdp.solvers.grid_lp`.

:meth:`GridPolicy.mc_kernel` supplies compiled decision functions for
:func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc`; :func:`_interp4` is the scalar, compiled form of
:meth:`FreudenthalGrid.barycentric` for 4 states that the per-step kernel needs (the vectorised numpy
method serves whole batches of beliefs and cannot run inside a numba loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from cbm_pomdp.finite.grid import SNAP, FreudenthalGrid
from cbm_pomdp.model import Action, State
from cbm_pomdp.observe.belief import E_H, MaintenancePOMDP
from cbm_pomdp.policies._belief_kernels import belief_init, belief_update, filter_step
from cbm_pomdp.protocols import MCKernel

__all__ = ["GridPolicy"]


@dataclass(frozen=True, eq=False)
class GridPolicy:
    """The grid MDP's policy as a controller of the POMDP (see the module docstring).

    ``info`` is the last decision belief (``e_H`` after a renewal or a clean inspection).

    Attributes
    ----------
    grid:
        The Freudenthal grid.
    q_none:
        ``(N,)`` ``Q(v, NONE) - Q``-offset-free values ``-g + P h`` at the grid points.
    h_vertex:
        ``(4,)`` bias at ``e_H, e_O, e_I, e_B`` (the value after an inspection reveals the state).
    c_i, c_p:
        Inspection and preventive replacement costs.
    dyn:
        Belief dynamics (filter).
    """

    grid: FreudenthalGrid
    q_none: np.ndarray
    h_vertex: np.ndarray
    c_i: float
    c_p: float
    dyn: MaintenancePOMDP
    name: str = "GridLP"

    def initial_info(self) -> np.ndarray:
        return E_H.copy()

    def _belief(self, info: np.ndarray, posterior: np.ndarray) -> np.ndarray:
        o = int(self.dyn.obs.encode(posterior)[0])
        return self.dyn.update(info, o)

    def q_values(self, b: np.ndarray) -> np.ndarray:
        """``(n, 4)`` Q-values of NONE, PM, IN, IN+PM at decision beliefs ``b`` ``(n, 4)``."""
        b = np.atleast_2d(b)
        idx, lam = self.grid.barycentric(b)
        q = np.empty((len(b), 4))
        q[:, Action.NONE] = np.einsum("nk,nk->n", lam, self.q_none[idx])
        q[:, Action.PM] = self.c_p
        q[:, Action.IN] = self.c_i + b @ self.h_vertex
        q[:, Action.IN_PM] = self.c_i + self.c_p
        at_vertex = b.max(axis=1) >= 1.0 - 1e-12
        q[at_vertex, Action.IN] = np.inf  # inspecting a known state is pointless
        q[at_vertex, Action.IN_PM] = np.inf
        return q

    def act_belief(self, b: np.ndarray) -> Action:
        """The action at a decision belief ``b`` ``(4,)``."""
        return Action(int(np.argmin(self.q_values(b)[0])))

    def action(self, info: np.ndarray, posterior: np.ndarray) -> Action:
        return self.act_belief(self._belief(info, posterior))

    def update(self, info: np.ndarray, action: Action, posterior: np.ndarray, revealed: State | None) -> np.ndarray:
        if revealed is not None:
            return np.eye(4)[int(revealed)]
        return self._belief(info, posterior)

    def mc_kernel(self, probs: np.ndarray):
        """Compiled decision functions for :func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc` (the ``hook`` engine).

        The evaluator replaces a defect that an inspection finds (the step loop of
        :mod:`cbm_pomdp.protocols`); the grid policy agrees when PM is optimal at ``e_O, e_I, e_B``
        (``SolveResult.extra['known_fault_actions']``).
        """
        sym = np.ascontiguousarray(self.dyn.obs.encode(probs), dtype=np.int64)
        binom = np.ascontiguousarray(self.grid._binom)
        params = (np.ascontiguousarray(self.dyn.P4), np.ascontiguousarray(self.dyn.Z), sym,
                  np.ascontiguousarray(self.q_none, dtype=np.float64), np.ascontiguousarray(self.h_vertex),
                  binom, float(self.grid.m), float(self.c_i), float(self.c_p))
        return MCKernel(belief_init, _grid_act, belief_update, params, 12)


@nb.njit(cache=True)
def _interp4(b, q, binom, m):
    """Barycentric interpolation of grid values ``q`` at one belief ``b`` (4 states; as FreudenthalGrid)."""
    x = np.empty(4)
    x[3] = m * b[3]
    x[2] = m * (b[2] + b[3])
    x[1] = m * (b[1] + b[2] + b[3])
    x[0] = m
    v = np.empty(4, dtype=np.int64)
    d = np.empty(4)
    for i in range(4):
        r = np.floor(x[i] + 0.5)
        if abs(x[i] - r) < SNAP * m:
            x[i] = r
        v[i] = np.int64(np.floor(x[i]))
        d[i] = x[i] - v[i]
    d[0] = 0.0
    order = np.array([1, 2, 3])
    for i in range(1, 3):  # stable insertion sort, decreasing d
        j = i
        while j > 0 and d[order[j]] > d[order[j - 1]]:
            t = order[j]
            order[j] = order[j - 1]
            order[j - 1] = t
            j -= 1
    lam = np.empty(4)
    lam[0] = 1.0 - d[order[0]]
    lam[1] = d[order[0]] - d[order[1]]
    lam[2] = d[order[1]] - d[order[2]]
    lam[3] = d[order[2]]
    out = 0.0
    vert = v.copy()
    for k in range(4):
        if k > 0:
            vert[order[k - 1]] += 1
        w = min(max(lam[k], 0.0), 1.0)
        if w > 0.0:
            rank = binom[vert[1] + 2, 3] + binom[vert[2] + 1, 2] + binom[vert[3], 1]
            out += w * q[rank]
    return out


@nb.njit(cache=True)
def _grid_act(mem, r, params):
    P4, Z, sym, q_none, h_vertex, binom, m, c_i, c_p = params
    filter_step(mem, P4, Z, sym[r])
    b = mem[4:8]
    best = _interp4(b, q_none, binom, m)
    a = 0
    if c_p < best:
        best = c_p
        a = 1
    bmax = max(max(b[0], b[1]), max(b[2], b[3]))
    if bmax < 1.0 - 1e-12:
        q_in = c_i + b[0] * h_vertex[0] + b[1] * h_vertex[1] + b[2] * h_vertex[2] + b[3] * h_vertex[3]
        if q_in < best:
            best = q_in
            a = 2
        if c_i + c_p < best:
            a = 3
    return a
