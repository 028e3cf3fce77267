"""Point-based bounds for the CBM belief POMDP's renewal problem (a stochastic shortest path).

The inner problem of the average-cost solver (:mod:`cbm_pomdp.solvers.dinkelbach`): for a trial cost
rate ``g``, every step of a cycle costs ``-g`` on top of the maintenance costs, and the cycle ends
at the renewal (``docs/decision-model.md``). With decision beliefs ``b`` (after the step's
observation, :mod:`cbm_pomdp.observe.belief`)::

    C_g(b) = -g + P(F | b) c_c + sum_o P(o, not F | b) V_g(b'_o)       # continue (NONE)
    V_g(b) = min( C_g(b),  c_p,  c_i + sum_s b(s) V_g(e_s) )            # NONE, PM, IN
    V_g(e_f) = min(c_p, c_c - g / p_f)  for a fault f (it stays until it fails)
    V_g(e_H) = min(c_p, C_g(e_H))                                      # after a clean inspection
    h_g = C_g(e_H)                                                     # from a renewal

(IN+PM costs ``c_i + c_p >= c_p`` and is never needed.) Every policy renews with probability 1,
so the Bellman operator is monotone at gamma = 1 and both bounds below stay valid under any number
of (point-based) backups.

Why a dedicated backup (not :func:`cbm_pomdp.finite.pbvi.backup`)
---------------------------------------------------------
* the inspection happens *inside* the step and does not advance time: its Q-value is the linear
  function ``c_i + b . V(e_s)`` of the known-state values, not a transition of a flat POMDP;
* renewals end the problem (gamma = 1, stage cost ``-g``), and the value after a clean inspection
  refers back to the renewal value ``C_g(e_H)`` itself;
* each alpha vector carries the plan's expected **cost** and **length** separately
  (``alpha_g = cost - g * length``), so that the same plans are re-valued exactly at every ``g`` and
  the renewal plan's ``ECC / ECL`` is the Dinkelbach update and an upper bound on ``g*``.

The lower bound is :func:`cbm_pomdp.finite.pbvi.sawtooth` on the negated (convex) problem, compiled with
an early exit in :func:`cbm_pomdp.policies._belief_kernels.sawtooth_lower` (tested against it).

Upper bound (plans)
-------------------
Alpha vectors ``(cost_k, length_k, action_k)``, each the exact expectation of a realizable plan from
a decision belief: PM ``(c_p, 0)``; IN ``c_i +`` known-state plans (replace, or for a fault run to
failure ``(c_c, 1/p_f)``; for H the best renewal plan); NONE ``fail * c_c + sum_o M[o] cost_{k(o)}``
with ``length = 1 + sum_o M[o] length_{k(o)}``. ``V_g(b) <= min_k b . (cost_k - g length_k)``.

Lower bound (sawtooth)
----------------------
Corner values ``v_c`` (exact for faults, ``min(c_p, C_g(e_H))`` for H, starting from the fully
observed MDP, the oracle) and point values ``(b_i, v_i)``; since ``V_g`` is concave,
``LB(b) = b . v_c + max_i phi_i(b) (v_i - b_i . v_c)`` with ``phi_i(b) = min_s b(s) / b_i(s)``
lies below ``V_g``. Backups only raise point values. The bound is kept at a cost rate ``g_lb``;
raising it to ``g'`` subtracts ``(g' - g_lb) * rtf(b)``, where ``rtf(b)`` (linear in b) is the expected
number of remaining steps if nothing is ever done, an upper bound on the remaining steps of any
policy, so the shifted bound stays valid.

Belief points come from simulated cycles from ``e_H``, taking the action greedy for either bound
(the lower one is optimistic) and drawing the symbols from the model; a new belief joins the set
when its L1 distance to every point exceeds ``resolution``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import Delaunay

from cbm_pomdp.model import Action
from cbm_pomdp.observe.belief import E_H, MaintenancePOMDP
from cbm_pomdp.policies._belief_kernels import sawtooth_lower

__all__ = ["CBMBounds"]

_CHUNK = 2_000_000  # elements per temporary array


def _chunks(n: int, per_row: int):
    step = max(1, _CHUNK // max(1, per_row))
    for i in range(0, n, step):
        yield slice(i, min(n, i + step))


class CBMBounds:
    """Mutable solver state: plan vectors (upper bound) and sawtooth points (lower bound).

    Parameters
    ----------
    dyn:
        The belief dynamics (problem and observation model).
    resolution:
        Minimum L1 distance between belief points.
    """

    def __init__(self, dyn: MaintenancePOMDP, resolution: float = 1e-3) -> None:
        pr = dyn.problem
        self.dyn = dyn
        self.c_i, self.c_p, self.c_c = pr.c_i, pr.c_p, pr.c_c
        self.fail = dyn.fail                          # (4,)
        self.M = dyn.M                                # (O, 4, 4)
        self.resolution = float(resolution)
        pf = self.fail[1:]
        onset = pr.transition[0, 1:4]
        t_h = (1.0 + onset @ (1.0 / pf)) / (1.0 - pr.p_hh)
        #: (4,) expected steps to failure from a decision belief e_s (run to failure), linear in b.
        self.rtf = np.concatenate([[t_h], 1.0 / pf])
        # plans: PM
        self.cost = np.full((1, 4), self.c_p)
        self.length = np.zeros((1, 4))
        self.action = np.array([int(Action.PM)])
        self.h_plan = (self.c_p, 1.0)                 # renewal plan: continue one step, then PM
        # belief points (index 0 is e_H, which is a corner for the lower bound)
        self.points = E_H[None, :].copy()
        self.g_lb = np.nan
        self.corners = np.zeros(4)
        self.values = np.zeros(0)                     # lower bounds at points[1:]
        self.use_delaunay = True
        self._tri = None
        self._tri_n = -1

    # ------------------------------------------------------------------ known-state values
    def _known(self, g: float) -> tuple[np.ndarray, np.ndarray]:
        """Best known-state plans ``(cost (4,), length (4,))`` at ``g`` (H: replace or the renewal plan)."""
        c = np.empty(4)
        ln = np.empty(4)
        run_c, run_l = self.c_c, 1.0 / self.fail[1:]
        rep = self.c_p <= run_c - g * run_l
        c[1:] = np.where(rep, self.c_p, run_c)
        ln[1:] = np.where(rep, 0.0, run_l)
        hc, hl = self.h_plan
        if self.c_p <= hc - g * hl:
            c[0], ln[0] = self.c_p, 0.0
        else:
            c[0], ln[0] = hc, hl
        return c, ln

    def exact_corners(self, g: float) -> np.ndarray:
        """``V_g(e_f)`` for the faults (index 1..3; index 0 is left as nan)."""
        return np.concatenate([[np.nan], np.minimum(self.c_p, self.c_c - g / self.fail[1:])])

    # ------------------------------------------------------------------ upper bound
    def ub_values(self, B: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray]:
        """``(values (n,), index (n,))`` of the best plan at each belief for cost rate ``g``."""
        A = self.cost - g * self.length
        S = B @ A.T
        k = S.argmin(axis=1)
        return S[np.arange(len(B)), k], k

    def ub_backup(self, B: np.ndarray, g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Backed-up plans at beliefs ``B (n, 4)``: ``(cost (n, 4), length (n, 4), action (n,), value (n,))``.

        Also returns the NONE plan of each belief in ``self._last_none`` (used for the renewal plan).
        """
        A = self.cost - g * self.length
        O = self.M.shape[0]
        n = B.shape[0]
        cn = np.empty((n, 4))
        ln = np.empty((n, 4))
        for sl in _chunks(n, O * max(4, A.shape[0])):
            BM = np.einsum("ns,ost->not", B[sl], self.M)          # (m, O, 4) unnormalised successors
            kb = (BM @ A.T).argmin(axis=2)                        # (m, O)
            cn[sl] = self.fail * self.c_c + np.einsum("ost,mot->ms", self.M, self.cost[kb])
            ln[sl] = 1.0 + np.einsum("ost,mot->ms", self.M, self.length[kb])
        kc, kl = self._known(g)
        ci, li = self.c_i + kc, kl
        v_none = np.einsum("ns,ns->n", B, cn - g * ln)
        v_in = B @ (ci - g * li)
        v_pm = np.full(n, self.c_p)
        V = np.stack([v_none, v_pm, v_in], axis=1)
        a = V.argmin(axis=1)
        cost = np.where((a == 0)[:, None], cn, np.where((a == 1)[:, None], self.c_p, ci[None, :]))
        length = np.where((a == 0)[:, None], ln, np.where((a == 1)[:, None], 0.0, li[None, :]))
        acts = np.array([int(Action.NONE), int(Action.PM), int(Action.IN)])[a]
        self._last_none = (cn, ln)
        return cost, length, acts, V[np.arange(n), a]

    def ub_sweep(self, g: float) -> None:
        """Back up every point; keep, per point, the better of the new and the current best plan."""
        B = self.points
        cost, length, acts, v_new = self.ub_backup(B, g)
        cn, ln = self._last_none
        hc, hl = float(cn[0] @ E_H), float(ln[0] @ E_H)
        if hc - g * hl < self.h_plan[0] - g * self.h_plan[1]:
            self.h_plan = (hc, hl)
        v_old, k_old = self.ub_values(B, g)
        keep_old = v_old <= v_new
        keep = np.unique(np.concatenate([k_old[keep_old], np.flatnonzero(self.action == int(Action.PM))[:1]]))
        new = ~keep_old
        self.cost = np.concatenate([self.cost[keep], cost[new]])
        self.length = np.concatenate([self.length[keep], length[new]])
        self.action = np.concatenate([self.action[keep], acts[new]])
        # IN plan with the current known-state values (so that the policy always has it)
        kc, kl = self._known(g)
        self.cost = np.concatenate([self.cost, (self.c_i + kc)[None]])
        self.length = np.concatenate([self.length, kl[None]])
        self.action = np.append(self.action, int(Action.IN))
        self._dedupe()

    def _dedupe(self) -> None:
        key = np.concatenate([self.cost, self.length, self.action[:, None]], axis=1)
        _, idx = np.unique(np.round(key, 12), axis=0, return_index=True)
        idx = np.sort(idx)
        self.cost, self.length, self.action = self.cost[idx], self.length[idx], self.action[idx]

    def prune(self, g: float) -> None:
        """Keep only the plans that are best at some belief point (and PM, IN)."""
        _, k = self.ub_values(self.points, g)
        keep = np.union1d(k, np.flatnonzero(self.action != int(Action.NONE)))
        self.cost, self.length, self.action = self.cost[keep], self.length[keep], self.action[keep]

    def renewal_upper(self, g: float) -> tuple[float, float, float]:
        """``(h_upper, ECC, ECL)`` of the best renewal plan at ``g`` (continue from e_H)."""
        cost, length, _, _ = self.ub_backup(E_H[None, :], g)
        cn, ln = self._last_none
        hc, hl = float(cn[0, 0]), float(ln[0, 0])
        if hc - g * hl < self.h_plan[0] - g * self.h_plan[1]:
            self.h_plan = (hc, hl)
        c, l = self.h_plan
        return c - g * l, c, l

    # ------------------------------------------------------------------ lower bound
    def set_lb_rate(self, g: float) -> None:
        """Move the lower bound to cost rate ``g`` (initialised from the fully observed MDP).

        Lowering ``g`` keeps every value valid (``V_g`` decreases in ``g``); raising it by ``d``
        subtracts ``d * rtf(b)``. The fault corners are exact at any ``g``.
        """
        if np.isnan(self.g_lb):
            self.corners = self._mdp_corners(g)
            self.values = self.points[1:] @ self.corners
        elif g > self.g_lb:
            d = g - self.g_lb
            self.corners = self.corners - d * self.rtf
            self.values = self.values - d * (self.points[1:] @ self.rtf)
        self.corners[1:] = self.exact_corners(g)[1:]
        self.g_lb = float(g)

    def _mdp_corners(self, g: float) -> np.ndarray:
        """Values of the fully observed problem (a lower bound on the POMDP's)."""
        v = self.exact_corners(g)
        P = self.dyn.problem.transition
        rest = -g + P[0, 1:4] @ v[1:]
        c_cont = rest / (1.0 - P[0, 0])                 # continue at H forever (until a fault)
        if c_cont > self.c_p:
            c_cont = rest + P[0, 0] * self.c_p
        v[0] = min(self.c_p, c_cont)
        return v

    def lb_eval(self, Q: np.ndarray) -> np.ndarray:
        """Lower bound at (unnormalised) beliefs ``Q (m, 4)``; homogeneous of degree 1."""
        out = sawtooth_lower(Q, self.corners, self.points[1:], self.values)
        if self.use_delaunay and self._tri is not None:
            out = np.maximum(out, self._delaunay_eval(Q))
        return out

    def retriangulate(self) -> None:
        """Rebuild the Delaunay triangulation over the corners and the current points.

        Points added later join at the next call (until then only the sawtooth uses them)."""
        n = len(self.values)
        if n >= 4 and n != self._tri_n:
            X = np.concatenate([np.eye(4)[:, 1:], self.points[1:, 1:]])
            self._tri = Delaunay(X, qhull_options="QJ Qbb")
            self._tri_n = n

    def _delaunay_eval(self, Q: np.ndarray) -> np.ndarray:
        """Barycentric interpolation of (corner and point) lower bounds on a Delaunay triangulation.

        Concavity makes any convex combination of lower bounds a lower bound. The barycentric
        coordinates are recomputed from the exact (not joggled) vertices; a query that falls
        outside its simplex by more than 1e-12 gets ``-inf`` (the sawtooth then decides).
        """
        tri = self._tri
        X = np.concatenate([np.eye(4), self.points[1: 1 + self._tri_n]])
        vals = np.concatenate([self.corners, self.values[: self._tri_n]])
        tot = Q.sum(axis=1)
        q = Q / np.where(tot > 0, tot, 1.0)[:, None]
        simp = tri.find_simplex(q[:, 1:])
        out = np.full(len(Q), -np.inf)
        ok = np.flatnonzero(simp >= 0)
        if ok.size:
            V = tri.simplices[simp[ok]]                                  # (m, 4) vertex ids
            Aeq = np.transpose(X[V], (0, 2, 1))                          # (m, 4 coords, 4 vertices)
            lam = np.linalg.solve(Aeq, q[ok][:, :, None])[:, :, 0]      # exact: rows of a belief sum to 1
            good = lam.min(axis=1) >= -1e-12
            val = np.einsum("nj,nj->n", np.clip(lam, 0.0, None), vals[V]) * tot[ok]
            out[ok[good]] = val[good]
        return out

    def lb_backup(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(V_lower (n,), C_lower (n,))`` one backup of the lower bound at beliefs ``B`` (at ``g_lb``)."""
        g = self.g_lb
        O = self.M.shape[0]
        n = B.shape[0]
        cont = np.empty(n)
        for sl in _chunks(n, O * max(4, len(self.values)) * 4):
            BM = np.einsum("ns,ost->not", B[sl], self.M)
            m = BM.shape[0]
            cont[sl] = self.lb_eval(BM.reshape(m * O, 4)).reshape(m, O).sum(axis=1)
        c_none = -g + B @ (self.fail * self.c_c) + cont
        v = np.minimum(np.minimum(c_none, self.c_p), self.c_i + B @ self.corners)
        return v, c_none

    def lb_sweep(self) -> float:
        """Back up every point (after re-triangulating); returns ``C_lower(e_H)``."""
        if self.use_delaunay:
            self.retriangulate()
        B = self.points
        v, c_none = self.lb_backup(B)
        self.corners[0] = max(self.corners[0], min(self.c_p, c_none[0]))
        self.values = np.maximum(self.values, v[1:])
        return float(self.lb_backup(E_H[None, :])[1][0])

    # ------------------------------------------------------------------ belief points
    def expand(self, g: float, rng: np.random.Generator, n_traj: int = 64, max_depth: int = 60,
               max_new: int = 400) -> int:
        """Add decision beliefs visited by simulated cycles; returns the number added."""
        dyn = self.dyn
        B = np.repeat(E_H[None, :], n_traj, axis=0)
        found = []
        alive = np.ones(n_traj, dtype=bool)
        for _ in range(max_depth):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            pf, joint, succ = dyn.successors(B[idx])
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
        if not found:
            return 0
        return self.add_points(np.concatenate(found), max_new, rng)

    def trial(self, g: float, eps: float, max_depth: int = 200) -> int:
        """One HSVI-style trial from ``e_H``; returns the number of beliefs it backed up.

        At each belief the action is greedy for the lower bound (optimistic for a cost); the trial
        follows the symbol with the largest weighted gap ``P(o, not F | b) (UB - LB)(b'_o)`` and
        stops when it is below ``eps`` or the action stops the cycle. The visited beliefs join the
        set (or map to a point within ``resolution``) and are backed up in reverse order.
        """
        b = E_H
        path = []
        for _ in range(max_depth):
            _, joint, succ = self.dyn.successors(b)
            S = succ[0]
            w = joint[0] * (self.ub_values(S, g)[0] - self.lb_eval(S))
            o = int(np.argmax(w))
            if w[o] <= eps:
                break
            b = S[o]
            path.append(b)
            v, c = self.lb_backup(b[None, :])
            if c[0] > v[0]:
                break
        if not path:
            return 0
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
        return len(idx)

    def _index_of(self, b: np.ndarray) -> int:
        """Index of the point within ``resolution`` of ``b`` (appended if none; never 0 = e_H)."""
        d = np.abs(self.points[1:] - b).sum(axis=1)
        if d.size and d.min() <= self.resolution:
            return int(np.argmin(d)) + 1
        v = self.lb_backup(b[None, :])[0] if not np.isnan(self.g_lb) else b[None, :] @ self.corners
        self.values = np.concatenate([self.values, v])
        self.points = np.concatenate([self.points, b[None, :]])
        return len(self.points) - 1

    def add_points(self, C: np.ndarray, max_new: int, rng: np.random.Generator) -> int:
        """Add the beliefs of ``C (m, 4)`` farther than ``resolution`` (L1) from every point."""
        C = C[rng.permutation(len(C))]
        added = []
        for sl in _chunks(len(C), 4 * len(self.points)):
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

    def __init__(self, bounds: CBMBounds, seed: int = 0, sweeps: int = 2, expand_every: int = 4,
                 trials: int = 20, target: float = 1e-3, max_sweeps: int = 300) -> None:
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
        self._last_g: float | None = None
        #: Trials stop after this ``time.perf_counter()`` value (the driver sets it from its time limit).
        self.deadline = np.inf

    def improve(self, g_upper: float, g_lower: float) -> None:
        """One round: expand (every ``expand_every`` rounds), trials once the rate has settled
        (within 1 % of the previous round's), then ``sweeps`` sweeps of both bounds and a prune.
        Trials stop at :attr:`deadline` (``time.perf_counter()`` seconds, set by the driver)."""
        b = self.b
        b.set_lb_rate(g_lower)
        if self.rounds % self.expand_every == 0:
            b.expand(g_upper, self.rng, max_depth=int(min(1000, 3 * b.rtf[0] + 20)))
        settled = self._last_g is not None and abs(g_upper - self._last_g) <= 0.01 * abs(g_upper)
        if settled:
            eps = max(self.target, 0.25 * self._h_gap) if np.isfinite(self._h_gap) else 1.0
            for _ in range(self.trials):
                if b.trial(g_upper, eps, max_depth=int(min(1000, 3 * b.rtf[0] + 20))) == 0:
                    break
                b.prune(g_upper)
                if time.perf_counter() > self.deadline:
                    break
        prev = (np.inf, np.inf)
        for k in range(self.max_sweeps):
            b.ub_sweep(g_upper)
            self._h_lo = b.lb_sweep()
            now = (b.renewal_upper(g_upper)[0], self._h_lo)
            change = max(abs(now[0] - prev[0]), abs(now[1] - prev[1]))
            prev = now
            if k + 1 >= self.sweeps and (change <= self.target or time.perf_counter() > self.deadline):
                break
        b.prune(g_upper)
        self._last_g = g_upper
        self.rounds += 1

    def upper(self, g: float) -> tuple[float, float, float]:
        out = self.b.renewal_upper(g)
        self._h_gap = out[0] - self._h_lo
        return out

    def lower(self, g: float) -> float:
        return self._h_lo
