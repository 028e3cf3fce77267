"""Point-based bounds for the CBM belief POMDP's renewal problem (a stochastic shortest path).

The inner problem of the average-cost solver (:mod:`cbm_pomdp.solvers.dinkelbach`): for a trial cost
rate ``g``, every step of a cycle costs ``-g`` on top of the maintenance costs, and the cycle ends
at the renewal (``docs/decision-model.md``, the timing of :mod:`cbm_pomdp.model`). With ``m`` alive
states (canonical order, 0 = new), decision beliefs ``b`` (after the step's observation,
:mod:`cbm_pomdp.observe.belief`), ``Q = Pa[:, :m]``, ``step = fail c_c + Q op`` (the expected
failure and operating cost of one continue step) and ``det`` the inspection's report probabilities::

    C_g(b) = -g + b . step + sum_o P(o, not F | b) V_g(b'_o)            # continue (NONE)
    PM(b)  = b . cp
    IN(b)  = c_i + b . (det cp) + P(clean | b) C_g(b_clean)              # a clean report: go on
    V_g(b) = min(C_g(b), PM(b), IN(b)),        h_g = C_g(e_new)           # from a renewal

(IN+PM costs ``c_i + b . cp >= PM`` and is never needed; under perfect inspection ``b_clean = e_new``
and ``IN(b) = c_i + b . (det cp) + b(0) h_g``.) Every policy renews with probability 1, so the
Bellman operator is monotone at gamma = 1 and both bounds below stay valid under any number of
(point-based) backups.

Why a dedicated backup (not :func:`cbm_pomdp.finite.pbvi.backup`)
---------------------------------------------------------
* the inspection happens *inside* the step and does not advance time;
* renewals end the problem (gamma = 1, stage cost ``-g``), and the value after a clean inspection
  refers back to a continue value (the renewal value itself under perfect inspection);
* each alpha vector carries the plan's expected **cost** and **length** separately
  (``alpha_g = cost - g * length``), so that the same plans are re-valued exactly at every ``g`` and
  the renewal plan's ``ECC / ECL`` is the Dinkelbach update and an upper bound on ``g*``.

The lower bound is :func:`cbm_pomdp.finite.pbvi.sawtooth` on the negated (concave) problem, compiled with
an early exit in :func:`cbm_pomdp.policies._belief_kernels.sawtooth_lower` (tested against it).

Upper bound (plans)
-------------------
Alpha vectors ``(cost_k, length_k, action_k)`` over the ``m`` states, each the exact expectation of a
realizable plan from a decision belief ``e_s``: PM ``(cp, 0)``; IN ``c_i + det cp + (1 - det) cost_j``
(length ``(1 - det) length_j``) for a continue plan ``j`` (the renewal plan under perfect inspection,
else the best stored continue plan at ``b_clean``); NONE ``step + sum_o M[o] cost_{k(o)}`` with
``length = 1 + sum_o M[o] length_{k(o)}``. ``V_g(b) <= min_k b . (cost_k - g length_k)``.

Lower bound (sawtooth)
----------------------
Corner values ``v_c`` start from the fully observed problem (:mod:`cbm_pomdp.policies.full_info`, a lower
bound at every ``g``), exact at states that only stay or fail (recomputed at every ``g``), backed up
at the others; point values ``(b_i, v_i)``; since ``V_g`` is concave,
``LB(b) = b . v_c + max_i phi_i(b) (v_i - b_i . v_c)`` with ``phi_i(b) = min_s b(s) / b_i(s)``
lies below ``V_g`` (homogeneous of degree 1: it bounds ``P(clean | b) V_g(b_clean)`` at the
unnormalised ``b * (1 - det)``, and ``V_g <= C_g``). The fast informed bound (:meth:`CBMBounds.informed_vectors`:
three vectors whose minimum ``f`` is a lower bound, the next vector chosen per current state and symbol)
tightens it: ``LB(b) = max(b . v_c, f(b), max_i phi_i v_i + max(r_i . v_c, f(r_i)))`` with the residual
``r_i = b - phi_i b_i`` (superadditivity of the degree-1 extension of the concave ``V_g``); on a mixed
belief ``f`` keeps the minimum over actions that the linear corner interpolation loses. Belief points
drop probabilities below :data:`SUPPORT_FLOOR`. Backups only raise values (Gauss-Seidel sweeps).
The bound is kept at a cost rate ``g_lb`` (the informed vectors are recomputed at each rate); raising
it to ``g'`` subtracts ``(g' - g_lb) * rtf(b)`` from the corner and point values, where
``rtf(b) = b . (I - Q)^{-1} 1`` is the expected number of remaining steps if nothing is ever done, an
upper bound on the remaining steps of any policy, so the shifted bound stays valid.

Hull bound (informed scheme)
----------------------------
From its second round on, :class:`CBMRenewal` ends each round by building
:class:`~cbm_pomdp.solvers.hull_bound.HullSSP` on the points: LP interpolation weights turn them into a
finite SSP whose value iteration (never below the sawtooth values) raises the point values, and whose
root is certified as a floor for ``g*`` (:meth:`CBMRenewal.rate_floor`). Once it exists it replaces the
lower-bound sweeps and the trials, the round's sweeps are the plans' alone (until they settle, as
before), and a build is skipped when its expected time (the last build's, scaled by the square of the
point count) would pass the deadline. Building it only once the rate had settled (within 1 %) left the
33-state chain of ``benchmarks/bench_general_pomdp.py`` at a 1.7 % gap after 60 s: the rounds before
spent 100 s in lower-bound sweeps of 8 s each, which one 2-s hull build outdoes; built from the second
round it reaches 0.5 % in 8 s.

Belief points come from simulated cycles from ``e_new``, taking the action greedy for either bound
(the lower one is optimistic) and drawing the symbols from the model; a new belief joins the set
when its L1 distance to every point exceeds ``resolution``.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np
from scipy.spatial import Delaunay

from cbm_pomdp.model import Action
from cbm_pomdp.observe.belief import MaintenancePOMDP, e_new
from cbm_pomdp.policies._belief_kernels import sawtooth_lower
from cbm_pomdp.policies.full_info import fi_values, stay_or_fail
from cbm_pomdp.solvers.hull_bound import HullSSP

__all__ = ["CBMBounds", "CBMRenewal", "TrialCut", "remaining_steps"]

_CHUNK = 2_000_000  # elements per temporary array
#: The Delaunay interpolation of the lower bound is used for 3..5 alive states (1-D is not supported by
#: Qhull; in more dimensions the triangulation's size grows too fast to pay off).
DELAUNAY_STATES = (3, 5)
#: A new belief point drops the probabilities below this floor (renormalised): a point's sawtooth weight
#: ``phi_i(q) = min_s q(s) / b_i(s)`` is otherwise set by its tiniest coordinates (1e-13 is common in
#: 9 states), and any belief is a valid point (its value is a backup there).
SUPPORT_FLOOR = 1e-6
#: Points per block of the lower bound's Gauss-Seidel sweep.
GS_BLOCK = 128
#: Above the Delaunay range (more than 5 alive states) the lower bound is *informed*: the fast informed
#: bound joins the sawtooth, points drop tiny probabilities, sweeps are Gauss-Seidel, and every round
#: expands the belief set with at most 8 sweeps. In 3..5 states the Delaunay interpolation already
#: covers mixed beliefs and the plain scheme converges faster (the paper's case: 0.7 s against 2.6 s
#: to the 0.1 % gap); in 9 states the informed scheme brings a 10-state chain from 1.1 % to about
#: 0.35 % at 60 s (``benchmarks/bench_general_pomdp.py``), and with the hull bound
#: (:mod:`cbm_pomdp.solvers.hull_bound`, informed scheme only) to 0.1 % in about 35 s.
INFORMED_MIN_STATES = DELAUNAY_STATES[1] + 1


def _chunks(n: int, per_row: int):
    step = max(1, _CHUNK // max(1, per_row))
    for i in range(0, n, step):
        yield slice(i, min(n, i + step))


def remaining_steps(pomdp: MaintenancePOMDP) -> np.ndarray:
    """``(m,)`` expected steps to failure from a decision belief ``e_s`` if nothing is done, ``(I - Q)^{-1} 1``.

    Closed form when the degraded states only stay or fail (``1 / fail`` there)."""
    pr, m = pomdp.problem, pomdp.m
    if np.all(stay_or_fail(pr)[1:]):
        pf = pomdp.p_fail[1:]
        onset = pr.transition[0, 1:m]
        t_h = (1.0 + onset @ (1.0 / pf)) / (1.0 - pr.p_hh)
        return np.concatenate([[t_h], 1.0 / pf])
    A = -pr.transition[:m, :m].copy()
    off = pr.transition[:m].copy()
    off[np.arange(m), np.arange(m)] = 0.0
    np.fill_diagonal(A, off.sum(axis=1))  # I - Q with the diagonal as the outflow (exact for tiny rates)
    return np.linalg.solve(A, np.ones(m))


class TrialCut(Protocol):
    """What :meth:`CBMBounds.trial` asks of an early stop (SARSOP's, :mod:`cbm_pomdp.solvers.hsvi_renewal`)."""

    def start(self, bounds: CBMBounds, g: float, eps: float) -> None:
        """A trial starts at ``e_new`` (rate ``g``, precision ``eps``)."""

    def descend(self, bounds: CBMBounds, b: np.ndarray, S: np.ndarray, p: np.ndarray, ub: np.ndarray,
                lb: np.ndarray, o: int, g: float) -> bool:
        """Whether to stop instead of going from ``b`` (continue) to its successor ``S[o]``; ``S (O, m)`` the
        successors, ``p`` the symbols' probabilities ``P(o, not F | b)``, ``ub``/``lb`` the bounds at ``S``."""

    def inspect(self, bounds: CBMBounds, b: np.ndarray, p_clean: float) -> None:
        """The trial inspects at ``b`` and goes on from the clean-report belief (probability ``p_clean``)."""

    def record(self, bounds: CBMBounds, b: np.ndarray, cost: np.ndarray, length: np.ndarray) -> None:
        """``b`` was backed up; ``(cost, length)`` is its best plan now."""


class CBMBounds:
    """Mutable solver state: plan vectors (upper bound) and sawtooth points (lower bound).

    Parameters
    ----------
    pomdp:
        The belief dynamics (problem and observation model).
    resolution:
        Minimum L1 distance between belief points.
    """

    def __init__(self, pomdp: MaintenancePOMDP, resolution: float = 1e-3, support_floor: float = SUPPORT_FLOOR) -> None:
        pr = pomdp.problem
        m = pomdp.m
        self.pomdp = pomdp
        self.m = m
        self.c_i, self.c_c = pr.c_i, pr.c_c
        self.cp = np.ascontiguousarray(pr.c_p, dtype=float)
        #: one preventive cost for every state (then PM is the constant ``c_p``, as in the paper)
        self.c_p = float(self.cp[0]) if np.all(self.cp == self.cp[0]) else None
        self.fail = pomdp.p_fail                      # (m,)
        self.M = pomdp.M                              # (O, m, m)
        self.det = np.asarray(pomdp.detection, dtype=float)
        self.perfect = bool(pr.perfect_inspection)
        Q = pomdp.Pa[:, :m]
        #: (m,) expected failure and operating cost of one continue step from e_s
        self.step = self.fail * self.c_c + Q @ pr.operating
        self.resolution = float(resolution)
        self.support_floor = float(support_floor)
        #: (m,) expected steps to failure from a decision belief e_s (run to failure), linear in b.
        self.rtf = remaining_steps(pomdp)
        #: (m,) states whose corner value is exact (they only stay or fail)
        self.exact = stay_or_fail(pr)
        self.e0 = e_new(m)
        # plans: PM
        self.cost = self.cp[None, :].copy()
        self.length = np.zeros((1, m))
        self.action = np.array([int(Action.PM)])
        # renewal plan (a continue plan, vectors over the states): continue one step, then PM
        self.h_cost = self.step + Q @ self.cp
        self.h_len = np.ones(m)
        # belief points (index 0 is e_new, which is a corner for the lower bound)
        self.points = self.e0[None, :].copy()
        self.g_lb = np.nan
        self.corners = np.zeros(m)
        self.values = np.zeros(0)                     # lower bounds at points[1:]
        self.alphas = np.zeros((0, m))                # fast informed bound vectors at g_lb
        #: the informed lower-bound scheme (:data:`INFORMED_MIN_STATES`)
        self.informed = m >= INFORMED_MIN_STATES
        lo, hi = DELAUNAY_STATES
        self.use_delaunay = lo <= m <= hi
        self._tri = None
        self._tri_n = -1

    @property
    def h_plan(self) -> tuple[float, float]:
        """``(ECC, ECL)`` of the renewal plan (continue from ``e_new``)."""
        return float(self.h_cost[0]), float(self.h_len[0])

    def _set_h(self, cost: np.ndarray, length: np.ndarray, g: float) -> None:
        if cost[0] - g * length[0] < self.h_cost[0] - g * self.h_len[0]:
            self.h_cost, self.h_len = cost.copy(), length.copy()

    def _pm_values(self, B: np.ndarray) -> np.ndarray:
        return np.full(len(B), self.c_p) if self.c_p is not None else B @ self.cp

    # ------------------------------------------------------------------ known-state values
    def exact_corners(self, g: float) -> np.ndarray:
        """``(m,)`` the fully observed values ``V_g(e_s)``: lower bounds, exact where :attr:`exact`."""
        return fi_values(self.pomdp.problem, g)

    # ------------------------------------------------------------------ upper bound
    def ub_values(self, B: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray]:
        """``(values (n,), index (n,))`` of the best plan at each belief for cost rate ``g``."""
        A = self.cost - g * self.length
        S = B @ A.T
        k = S.argmin(axis=1)
        return S[np.arange(len(B)), k], k

    def _in_plans(self, B: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray]:
        """IN plans ``(cost, length)``: ``(m,)`` each under perfect inspection (continue with the renewal
        plan after a clean report), else ``(n, m)``: the best stored continue plan at each ``b_clean``."""
        keep = 1.0 - self.det
        base = self.c_i + self.det * self.cp
        if self.perfect:
            return base + keep * self.h_cost, keep * self.h_len
        none = np.flatnonzero(self.action == int(Action.NONE))
        cc = np.concatenate([self.h_cost[None, :], self.cost[none]])
        cl = np.concatenate([self.h_len[None, :], self.length[none]])
        _, clean = self.pomdp.inspect(B)
        j = (clean @ (cc - g * cl).T).argmin(axis=1)
        return base[None, :] + keep[None, :] * cc[j], keep[None, :] * cl[j]

    def ub_backup(self, B: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Backed-up plans at beliefs ``B (n, m)``: ``(cost (n, m), length (n, m), action (n,), value (n,))``.

        Also returns the NONE plan of each belief in ``self._last_none`` (used for the renewal plan).
        """
        A = self.cost - g * self.length
        O, m = self.M.shape[0], self.m
        n = B.shape[0]
        cn = np.empty((n, m))
        ln = np.empty((n, m))
        for sl in _chunks(n, O * max(m, A.shape[0])):
            BM = np.einsum("ns,ost->not", B[sl], self.M)          # (k, O, m) unnormalised successors
            kb = (BM @ A.T).argmin(axis=2)                        # (k, O)
            cn[sl] = self.step + np.einsum("ost,mot->ms", self.M, self.cost[kb])
            ln[sl] = 1.0 + np.einsum("ost,mot->ms", self.M, self.length[kb])
        ci, li = self._in_plans(B, g)
        v_none = np.einsum("ns,ns->n", B, cn - g * ln)
        v_in = B @ (ci - g * li) if ci.ndim == 1 else np.einsum("ns,ns->n", B, ci - g * li)
        v_pm = self._pm_values(B)
        V = np.stack([v_none, v_pm, v_in], axis=1)
        a = V.argmin(axis=1)
        ci2, li2 = np.broadcast_to(ci, (n, m)), np.broadcast_to(li, (n, m))
        cost = np.where((a == 0)[:, None], cn, np.where((a == 1)[:, None], self.cp[None, :], ci2))
        length = np.where((a == 0)[:, None], ln, np.where((a == 1)[:, None], 0.0, li2))
        acts = np.array([int(Action.NONE), int(Action.PM), int(Action.IN)])[a]
        self._last_none = (cn, ln)
        return cost, length, acts, V[np.arange(n), a]

    def ub_sweep(self, g: float) -> None:
        """Back up every point; keep, per point, the better of the new and the current best plan."""
        B = self.points
        cost, length, acts, v_new = self.ub_backup(B, g)
        cn, ln = self._last_none
        self._set_h(cn[0], ln[0], g)
        v_old, k_old = self.ub_values(B, g)
        keep_old = v_old <= v_new
        keep = np.unique(np.concatenate([k_old[keep_old], np.flatnonzero(self.action == int(Action.PM))[:1]]))
        new = ~keep_old
        self.cost = np.concatenate([self.cost[keep], cost[new]])
        self.length = np.concatenate([self.length[keep], length[new]])
        self.action = np.concatenate([self.action[keep], acts[new]])
        # IN plan continuing with the renewal plan (so that the policy always has one)
        keep_c = 1.0 - self.det
        self.cost = np.concatenate([self.cost, (self.c_i + self.det * self.cp + keep_c * self.h_cost)[None]])
        self.length = np.concatenate([self.length, (keep_c * self.h_len)[None]])
        self.action = np.append(self.action, int(Action.IN))
        self._dedupe()

    def _dedupe(self) -> None:
        key = np.concatenate([self.cost, self.length, self.action[:, None]], axis=1)
        _, idx = np.unique(np.round(key, 12), axis=0, return_index=True)
        idx = np.sort(idx)
        self.cost, self.length, self.action = self.cost[idx], self.length[idx], self.action[idx]

    def prune(self, g: float) -> None:
        """Keep only the plans that are best at some belief point, PM and the IN plans (under imperfect
        inspection, where IN plans differ per belief, only the last one of those not best anywhere)."""
        _, k = self.ub_values(self.points, g)
        other = np.flatnonzero(self.action != int(Action.NONE))
        if not self.perfect:
            is_in = self.action[other] == int(Action.IN)
            other = np.concatenate([other[~is_in], other[is_in][-1:]])
        keep = np.union1d(k, other)
        self.cost, self.length, self.action = self.cost[keep], self.length[keep], self.action[keep]

    def renewal_upper(self, g: float) -> tuple[float, float, float]:
        """``(h_upper, ECC, ECL)`` of the best renewal plan at ``g`` (continue from e_new)."""
        self.ub_backup(self.e0[None, :], g)
        cn, ln = self._last_none
        self._set_h(cn[0], ln[0], g)
        c, l = self.h_plan
        return c - g * l, c, l

    # ------------------------------------------------------------------ lower bound
    def informed_vectors(self, g: float, tol: float = 1e-12, max_iter: int = 20_000) -> np.ndarray:
        """``(3, m)`` the fast informed bound at rate ``g``: vectors (NONE, PM, IN) whose minimum is a lower bound.

        The relaxation lets each next-step vector be chosen per current state and symbol::

            aN(s) = -g + step(s) + sum_o min_k sum_t M[o, s, t] a_k(t)
            aPM = cp,    aIN = c_i + det cp + (1 - det) aN

        Starting from the fully observed values (a lower bound by concavity), every iterate stays one
        (``T_FIB f <= T f <= T V = V`` for ``f <= V``), so the cap on iterations costs no validity.
        """
        A = self.exact_corners(g)[None, :]
        keep, base = 1.0 - self.det, self.c_i + self.det * self.cp
        for _ in range(max_iter):
            W = np.einsum("ost,kt->oks", self.M, A).min(axis=1).sum(axis=0)
            aN = -g + self.step + W
            new = np.stack([aN, self.cp, base + keep * aN])
            done = new.shape == A.shape and np.max(np.abs(new - A)) <= tol
            A = new
            if done:
                break
        return A

    def set_lb_rate(self, g: float) -> None:
        """Move the lower bound to cost rate ``g`` (initialised from the fully observed problem).

        Lowering ``g`` keeps every value valid (``V_g`` decreases in ``g``); raising it by ``d``
        subtracts ``d * rtf(b)``. The exact corners are recomputed at any ``g``.
        """
        fi = self.exact_corners(g)
        if np.isnan(self.g_lb):
            self.corners = fi.copy()
            self.values = self.points[1:] @ self.corners
        elif g > self.g_lb:
            d = g - self.g_lb
            self.corners = self.corners - d * self.rtf
            self.values = self.values - d * (self.points[1:] @ self.rtf)
        self.corners[self.exact] = fi[self.exact]
        if self.informed:
            self.alphas = self.informed_vectors(g)
        self.g_lb = float(g)

    def lb_eval(self, Q: np.ndarray) -> np.ndarray:
        """Lower bound at (unnormalised) beliefs ``Q (k, m)``; homogeneous of degree 1."""
        out = sawtooth_lower(Q, self.corners, self.points[1:], self.values, self.alphas)
        if self.use_delaunay and self._tri is not None:
            out = np.maximum(out, self._delaunay_eval(Q))
        return out

    def retriangulate(self) -> None:
        """Rebuild the Delaunay triangulation over the corners and the current points.

        Points added later join at the next call (until then only the sawtooth uses them)."""
        n, m = len(self.values), self.m
        if n >= m and n != self._tri_n:
            X = np.concatenate([np.eye(m)[:, 1:], self.points[1:, 1:]])
            self._tri = Delaunay(X, qhull_options="QJ Qbb")
            self._tri_n = n

    def _delaunay_eval(self, Q: np.ndarray) -> np.ndarray:
        """Barycentric interpolation of (corner and point) lower bounds on a Delaunay triangulation.

        Concavity makes any convex combination of lower bounds a lower bound. The barycentric
        coordinates are recomputed from the exact (not joggled) vertices; a query that falls
        outside its simplex by more than 1e-12 gets ``-inf`` (the sawtooth then decides).
        """
        tri, m = self._tri, self.m
        X = np.concatenate([np.eye(m), self.points[1: 1 + self._tri_n]])
        vals = np.concatenate([self.corners, self.values[: self._tri_n]])
        tot = Q.sum(axis=1)
        q = Q / np.where(tot > 0, tot, 1.0)[:, None]
        simp = tri.find_simplex(q[:, 1:])
        out = np.full(len(Q), -np.inf)
        ok = np.flatnonzero(simp >= 0)
        if ok.size:
            V = tri.simplices[simp[ok]]                                  # (k, m) vertex ids
            Aeq = np.transpose(X[V], (0, 2, 1))                          # (k, m coords, m vertices)
            lam = np.linalg.solve(Aeq, q[ok][:, :, None])[:, :, 0]      # exact: rows of a belief sum to 1
            good = lam.min(axis=1) >= -1e-12
            val = np.einsum("nj,nj->n", np.clip(lam, 0.0, None), vals[V]) * tot[ok]
            out[ok[good]] = val[good]
        return out

    def lb_backup(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(V_lower (n,), C_lower (n,))`` one backup of the lower bound at beliefs ``B`` (at ``g_lb``)."""
        c_none, pm, v_in = self.lb_q(B)
        return np.minimum(np.minimum(c_none, pm), v_in), c_none

    def _lb_cont(self, B: np.ndarray) -> np.ndarray:
        """``(n,)`` the lower bound of ``sum_o V(B M[o])`` (homogeneous: ``B`` may be unnormalised)."""
        O, m = self.M.shape[0], self.m
        n = B.shape[0]
        cont = np.empty(n)
        for sl in _chunks(n, O * max(m, len(self.values)) * m):
            BM = np.einsum("ns,ost->not", B[sl], self.M)
            k = BM.shape[0]
            cont[sl] = self.lb_eval(BM.reshape(k * O, m)).reshape(k, O).sum(axis=1)
        return cont

    def lb_q(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lower bounds ``(NONE, PM, IN)`` (each ``(n,)``) on the Q-values at beliefs ``B`` (at ``g_lb``)."""
        g = self.g_lb
        c_none = -g + B @ self.step + self._lb_cont(B)
        if self.perfect:  # P(clean | b) C(b_clean) = b(0) C(e_new) >= b(0) V(e_new)
            v_in = self.c_i + B @ (self.det * self.cp + (1.0 - self.det) * self.corners)
        else:  # P(clean | b) C(b_clean) at the unnormalised q = b (1 - det): the component must go on
            q = B * (1.0 - self.det)[None, :]
            v_in = self.c_i + B @ (self.det * self.cp) + (-g * q.sum(axis=1) + q @ self.step + self._lb_cont(q))
        return c_none, self._pm_values(B), v_in

    def lb_sweep(self, deadline: float = np.inf) -> float:
        """Back up every point and the inexact corners (after re-triangulating); returns ``C_lower(e_new)``.

        Every backup of a lower bound is one, so the values may be raised in place (block by block); in the
        informed scheme the blocks stop once ``time.perf_counter()`` passes ``deadline`` (the corners and
        ``e_new`` are still backed up)."""
        if self.use_delaunay:
            self.retriangulate()
        if not self.informed:  # Jacobi: every point backed up with the values of the last sweep
            B = self.points
            v, _ = self.lb_backup(B)
            self.corners[0] = max(self.corners[0], v[0])
            others = np.flatnonzero(~self.exact[1:]) + 1
            if others.size:
                vc, _ = self.lb_backup(np.eye(self.m)[others])
                self.corners[others] = np.maximum(self.corners[others], vc)
            self.values = np.maximum(self.values, v[1:])
            return float(self.lb_backup(self.e0[None, :])[1][0])
        # Gauss-Seidel: the most worn points first (their successors are mostly more worn still), in
        # blocks, each block backed up with the values the earlier blocks raised
        order = np.argsort(self.points[1:] @ self.rtf, kind="stable")
        for i in range(0, len(order), GS_BLOCK):
            if time.perf_counter() > deadline:
                break
            idx = order[i: i + GS_BLOCK]
            v, _ = self.lb_backup(self.points[1 + idx])
            self.values[idx] = np.maximum(self.values[idx], v)
        others = np.flatnonzero(~self.exact[1:]) + 1
        if others.size:
            vc, _ = self.lb_backup(np.eye(self.m)[others])
            self.corners[others] = np.maximum(self.corners[others], vc)
        v0, c0 = self.lb_backup(self.e0[None, :])
        self.corners[0] = max(self.corners[0], v0[0])
        return float(c0[0])

    # ------------------------------------------------------------------ belief points
    def expand(self, g: float, rng: np.random.Generator, n_traj: int = 64, max_depth: int = 60,
               max_new: int = 400) -> int:
        """Add decision beliefs visited by simulated cycles; returns the number added."""
        pomdp = self.pomdp
        B = np.repeat(self.e0[None, :], n_traj, axis=0)
        found = []
        alive = np.ones(n_traj, dtype=bool)
        for _ in range(max_depth):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            pf, joint, succ = pomdp.successors(B[idx])
            u = rng.random(idx.size)
            cum = np.cumsum(np.concatenate([pf[:, None], joint], axis=1), axis=1)
            pick = (u[:, None] > cum).sum(axis=1)            # 0 = failure, 1 + o = symbol o
            pick = np.minimum(pick, cum.shape[1] - 1)
            failed = pick == 0
            alive[idx[failed]] = False
            go = idx[~failed]
            if go.size == 0:
                break
            nb = succ[np.flatnonzero(~failed), pick[~failed] - 1]
            B[go] = nb
            found.append(nb)
            # action: greedy for the upper bound (plans) or, half the time, for the lower bound
            _, k = self.ub_values(nb, g)
            a_ub = self.action[k]
            if not np.isnan(self.g_lb):
                vl, cl = self.lb_backup(nb)
                a_lb = np.where(cl <= vl + 1e-12, int(Action.NONE), int(Action.PM))
            else:
                a_lb = a_ub
            a = np.where(rng.random(go.size) < 0.5, a_ub, a_lb)
            alive[go[a != int(Action.NONE)]] = False
            if not self.perfect:  # after a clean inspection the cycle goes on from b_clean
                ins = np.flatnonzero(a == int(Action.IN))
                if ins.size:
                    p_clean, clean = pomdp.inspect(nb[ins])
                    ok = rng.random(ins.size) < p_clean
                    B[go[ins[ok]]] = clean[ok]
                    alive[go[ins[ok]]] = True
                    found.append(clean[ok])
        if not found:
            return 0
        return self.add_points(np.concatenate(found), max_new, rng)

    def trial(self, g: float, eps: float, max_depth: int = 200, excess: bool = False, cut: TrialCut | None = None,
              revisit: bool = False) -> int:
        """One HSVI-style trial from ``e_new``; returns the number of beliefs it backed up.

        At each belief the action is greedy for the lower bound (optimistic for a cost); the trial
        follows the symbol with the largest weighted gap ``P(o, not F | b) (UB - LB)(b'_o)`` and
        stops when it is below ``eps`` or the action stops the cycle (an inspection under imperfect
        inspection goes on from the clean-report belief). With ``excess`` the symbol is the one with the
        largest weighted *excess* gap ``P(o, not F | b) ((UB - LB)(b'_o) - eps)`` (HSVI2 at gamma = 1), and
        the trial stops when none is positive, i.e. at a belief whose gap is at most ``eps``. A ``cut``
        (:class:`TrialCut`, SARSOP's) may stop it earlier and learns from the backups. With ``revisit`` the
        trial never follows a symbol to a point it visited already, and stops when an inspection's clean
        belief is one: at gamma = 1 a loop (clean inspections, a belief that has settled) holds the largest
        gap and would take every trial round it, while the gap it carries lies in its other branches. The
        visited beliefs join the set (or map to a point within ``resolution``) and are backed up in reverse
        order.
        """
        b = self.e0
        path: list[np.ndarray] = []
        idx: list[int] = []
        if cut is not None:
            cut.start(self, g, eps)
        for _ in range(max_depth):
            _, joint, succ = self.pomdp.successors(b)
            S, p = succ[0], joint[0]
            ub, lb = self.ub_values(S, g)[0], self.lb_eval(S)
            w = p * (ub - lb - eps) if excess else p * (ub - lb)
            if revisit and idx:  # no successor that is (within resolution) a point of this trial
                d = np.abs(self._floored(S)[:, None, :] - self.points[idx][None, :, :]).sum(axis=2).min(axis=1)
                w = np.where(d <= self.resolution, -np.inf, w)
            o = int(np.argmax(w))
            if w[o] <= (0.0 if excess else eps):
                break
            if cut is not None and cut.descend(self, b, S, p, ub, lb, o, g):
                break
            b = S[o]
            path.append(b)
            if revisit and self._revisits(b, idx):
                break
            c, pm, v_in = (x[0] for x in self.lb_q(b[None, :]))
            if c > min(pm, v_in):
                if self.perfect or v_in > pm:
                    break
                p_clean, clean = self.pomdp.inspect(b[None, :])  # the optimistic action inspects: go on from b_clean
                if cut is not None:
                    cut.inspect(self, b, float(p_clean[0]))
                b = clean[0]
                path.append(b)
                if revisit and self._revisits(b, idx):
                    break
        if not path:
            return 0
        if not revisit:
            idx = [self._index_of(p) for p in path]
        for i in reversed(idx):
            pt = self.points[i][None, :]
            cost, length, acts, v_new = self.ub_backup(pt, g)
            if v_new[0] < self.ub_values(pt, g)[0][0] - 1e-12:
                self.cost = np.concatenate([self.cost, cost])
                self.length = np.concatenate([self.length, length])
                self.action = np.concatenate([self.action, acts])
            v, _ = self.lb_backup(pt)
            self.values[i - 1] = max(self.values[i - 1], v[0])
            if cut is not None:
                k = int(self.ub_values(pt, g)[1][0])
                cut.record(self, pt[0], self.cost[k], self.length[k])
        return len(idx)

    def _revisits(self, b: np.ndarray, idx: list[int]) -> bool:
        """Append the point index of ``b`` to ``idx``; whether it was there already."""
        i = self._index_of(b)
        seen = i in idx
        idx.append(i)
        return seen

    def _floored(self, C: np.ndarray) -> np.ndarray:
        """Beliefs ``C (k, m)`` with the probabilities below :attr:`support_floor` set to 0, renormalised
        (informed scheme only)."""
        if not self.informed:
            return C
        C = np.where(C < self.support_floor, 0.0, C)
        return C / C.sum(axis=-1, keepdims=True)

    def _index_of(self, b: np.ndarray) -> int:
        """Index of the point within ``resolution`` of ``b`` (appended if none; never 0 = e_new)."""
        b = self._floored(b)
        d = np.abs(self.points[1:] - b).sum(axis=1)
        if d.size and d.min() <= self.resolution:
            return int(np.argmin(d)) + 1
        v = self.lb_backup(b[None, :])[0] if not np.isnan(self.g_lb) else b[None, :] @ self.corners
        self.values = np.concatenate([self.values, v])
        self.points = np.concatenate([self.points, b[None, :]])
        return len(self.points) - 1

    def add_points(self, C: np.ndarray, max_new: int, rng: np.random.Generator) -> int:
        """Add the beliefs of ``C (k, m)`` (floored, :data:`SUPPORT_FLOOR`) farther than ``resolution`` (L1)
        from every point."""
        C = self._floored(C[rng.permutation(len(C))])
        added = []
        for sl in _chunks(len(C), self.m * len(self.points)):
            cand = C[sl]
            d = np.abs(cand[:, None, :] - self.points[None, :, :]).sum(axis=2).min(axis=1)
            cand = cand[d > self.resolution]
            for c in cand:  # greedy thinning within the batch (small batches)
                if added and np.min(np.abs(np.asarray(added) - c).sum(axis=1)) <= self.resolution:
                    continue
                added.append(c)
                if len(added) >= max_new:
                    break
            if len(added) >= max_new:
                break
        if not added:
            return 0
        new = np.asarray(added)
        if not np.isnan(self.g_lb):
            self.values = np.concatenate([self.values, self.lb_backup(new)[0]])
        self.points = np.concatenate([self.points, new])
        return len(added)


class CBMRenewal:
    """:class:`~cbm_pomdp.solvers.dinkelbach.RenewalSSP` over :class:`CBMBounds` (one round = expand + sweeps)."""

    def __init__(self, bounds: CBMBounds, seed: int = 0, sweeps: int = 2, expand_every: int | None = None,
                 trials: int = 20, target: float = 1e-3, max_sweeps: int | None = None,
                 hull: bool | None = None) -> None:
        # the informed scheme expands every round and caps its sweeps (module docstring)
        if expand_every is None:
            expand_every = 1 if bounds.informed else 4
        if max_sweeps is None:
            max_sweeps = 8 if bounds.informed else 300
        self.b = bounds
        self.rng = np.random.default_rng(seed)
        self.sweeps = int(sweeps)
        self.expand_every = int(expand_every)
        self.rounds = 0
        self.trials = int(trials)
        self.max_sweeps = int(max_sweeps)
        self.target = float(target)
        self._h_lo = -np.inf
        self._h_gap = np.inf
        self._floor = -np.inf
        self._last_g: float | None = None
        #: the hull lower bound (:mod:`cbm_pomdp.solvers.hull_bound`), in the informed scheme only
        self.hull = bounds.informed if hull is None else bool(hull)
        self._hull: HullSSP | None = None
        #: hull builds so far
        self.hull_builds = 0
        #: Trials stop after this ``time.perf_counter()`` value (the driver sets it from its time limit).
        self.deadline = np.inf

    def improve(self, g_upper: float, g_lower: float) -> None:
        """One round: expand (every ``expand_every`` rounds), trials once the rate has settled
        (within 1 % of the previous round's), then ``sweeps`` sweeps of both bounds and a prune.
        Trials stop at :attr:`deadline` (``time.perf_counter()`` seconds, set by the driver).

        With the hull bound (:attr:`hull`), every round after the first ends with a hull build (while the
        deadline allows); once one exists, its value iteration replaces the lower-bound sweeps and the
        trials, and the sweeps are the plans' alone."""
        b = self.b
        b.set_lb_rate(g_lower)
        settled = self._last_g is not None and abs(g_upper - self._last_g) <= 0.01 * abs(g_upper)
        hull_on = self._hull is not None
        if hull_on:  # the renewal value at the new rate (the shifted values; the hull raises it)
            self._h_lo = float(b.lb_backup(b.e0[None, :])[1][0])
        self.explore(g_upper, settled, hull_on)
        self.sweep_bounds(g_upper, hull_on)
        b.prune(g_upper)
        if self.hull and self._last_g is not None and self._hull_fits():
            self._hull_round(g_upper)
        self._last_g = g_upper
        self.rounds += 1

    @property
    def trial_depth(self) -> int:
        """Depth cap of a simulated cycle or a trial (three expected lifetimes, at most 1000 steps)."""
        return int(min(1000, 3 * self.b.rtf[0] + 20))

    def explore(self, g_upper: float, settled: bool, hull_on: bool) -> None:
        """The round's new beliefs: simulated cycles (every ``expand_every`` rounds), then, once the rate has
        settled and until the hull bound exists, up to :attr:`trials` trials of :meth:`CBMBounds.trial`."""
        b = self.b
        self.expand_cycles(g_upper)
        if settled and not hull_on:
            eps = max(self.target, 0.25 * self._h_gap) if np.isfinite(self._h_gap) else 1.0
            for _ in range(self.trials):
                if b.trial(g_upper, eps, max_depth=self.trial_depth) == 0:
                    break
                b.prune(g_upper)
                if time.perf_counter() > self.deadline:
                    break

    def expand_cycles(self, g_upper: float) -> None:
        """Every ``expand_every`` rounds, add the beliefs of simulated cycles (:meth:`CBMBounds.expand`)."""
        if self.rounds % self.expand_every == 0:
            self.b.expand(g_upper, self.rng, max_depth=self.trial_depth)

    def sweep_bounds(self, g_upper: float, hull_on: bool) -> None:
        """Sweeps of both bounds (only the plans once the hull bound exists) until the renewal bounds move
        by at most :attr:`target` (at least :attr:`sweeps`, at most :attr:`max_sweeps`; none begins after the
        deadline, and the lower bound's stops between blocks there)."""
        b = self.b
        prev = (np.inf, np.inf)
        for k in range(self.max_sweeps):
            b.ub_sweep(g_upper)
            if not hull_on:
                self._h_lo = b.lb_sweep(self.deadline)
            now = (b.renewal_upper(g_upper)[0], self._h_lo)
            change = max(abs(now[0] - prev[0]), abs(now[1] - prev[1]))
            prev = now
            if time.perf_counter() > self.deadline or (k + 1 >= self.sweeps and change <= self.target):
                break

    def _hull_fits(self) -> bool:
        """Whether a hull build is expected to end before the deadline (its LPs grow with the square of
        the number of points)."""
        now = time.perf_counter()
        if self._hull is None:
            return now < self.deadline
        grow = len(self.b.points) / len(self._hull.beliefs)
        return now + self._hull.seconds * grow * grow < self.deadline

    def _hull_round(self, g_upper: float) -> None:
        """Build the hull SSP on the current points (mixtures for the current values), raise the lower
        values to its solution at ``g_lb`` and certify its root as a floor for ``g*``; nothing if the
        deadline passes during the LPs."""
        b = self.b
        hull = HullSSP.build(b, self.deadline)
        if hull is None:  # the time limit came first: nothing changes
            return
        self._hull = hull
        self.hull_builds += 1
        ref = np.concatenate([b.corners, b.values])
        V, h = hull.values(b.g_lb, ref, floor=ref)
        b.corners, b.values = V[:b.m], V[b.m:]
        self._h_lo = max(self._h_lo, h)
        self._floor = max(self._floor, hull.rate_floor(g_upper, V, b.g_lb))

    def upper(self, g: float) -> tuple[float, float, float]:
        out = self.b.renewal_upper(g)
        self._h_gap = out[0] - self._h_lo
        return out

    def lower(self, g: float) -> float:
        return self._h_lo

    def rate_floor(self) -> float:
        return self._floor
