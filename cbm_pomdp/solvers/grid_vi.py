"""The belief-grid lower bound by value iteration on refining Freudenthal grids, for both objectives.

:class:`GridVI` (method ``grid-vi``) certifies a lower bound on the optimum of a maintenance POMDP
with few alive states: the long-run average cost ``g*`` or, with ``problem.discount = gamma``, the
expected discounted cost ``V*`` from a new component. It solves the grid MDP of
:mod:`cbm_pomdp.solvers.grid_lp` (Lovejoy 1991: successor beliefs interpolated at the vertices of
their Freudenthal simplex; a lower bound because the optimal cost is concave in the belief) by
value iteration instead of an LP, on grids of growing resolution, each warm-started from the
interpolated values of the last, until the time or the memory budget is spent. Each grid's bound is
certified from whatever values the iteration reached, so convergence only decides how tight it is.

Why value iteration, not the LP
-------------------------------
The bound's error falls slowly with the resolution ``r`` while the grid grows like ``r^(m-1)``, so a
tight bound on a problem with long cycles needs 10^5 to 10^6 grid states. The interior-point LP of
``grid-lp`` needs a dense ``N x N`` block and loses accuracy at that size, and exact policy iteration
needs a sparse LU per step; a sweep of value iteration is one pass over the nonzeros, and a warm start
from the coarser grid leaves a few dozen sweeps per grid (measurements: docs/pomdp-solver.md).

The iteration (rows of :func:`~cbm_pomdp.solvers.grid_lp.build_grid_mdp`: cost ``c``, duration ``tau``,
next-state distribution ``P``; ``R`` the renewal state, a new component before its first step)
---------------------------------------------------------------------------------------------
Both objectives take the same form. With ``u(R) = 0`` as the terminal value and a trial rate ``g``::

    u(s) = min_rows  c_r - g tau_r + P_r u,          H(g) = the renewal row's value,

swept Gauss-Seidel (:func:`_gauss_seidel`: from the most worn beliefs, where continuing leads, to the new
one; a row's weight on its own state solved for, since a clean label maps a near-stationary belief into
its own simplex), then ``g <- g + H / L_max`` with ``L_max`` the expected steps to failure if nothing is
done: ``H`` falls with ``g`` at the rate of the expected (discounted) cycle length, never more than
``L_max``, so the step is a damped Newton step that cannot overshoot.

* **Average cost**: the rows as built. **Certificate**:
  :func:`~cbm_pomdp.finite.sparse_mdp.average_certificate`, ``min_rows (c + P u - u(s)) / tau``, a lower
  bound on the grid MDP's optimal gain for any ``u``, hence on ``g*``.
* **Discounted**: rows of duration 1 (continue, and the renewal row) are discounted once, ``c_d = gamma c``,
  ``P_d = gamma P`` (the costs of the coming step are weighted like the next decision, as in
  :mod:`cbm_pomdp.model`); instantaneous rows (replacement, the failure's corrective cost) are not; an
  imperfect inspection's clean-report branch is discounted, its reported-defect branch (to ``R``) is not.
  Writing the values as ``v = u + K`` with ``K = v(R)`` turns ``v = min_rows c_d + P_d v`` into the form
  above with ``g = (1 - gamma) K`` (each row loses ``(1 - gamma) K`` per discounted step). ``V* = v(R) /
  gamma`` (the new component's first step has weight 1). **Certificate**: with
  ``delta = max_s (v(s) - T v(s))^+``, the values ``v - k w`` with ``w = 1`` off ``R``,
  ``w(R) = (1 + gamma) / 2`` and ``k = 2 delta / (1 - gamma)`` satisfy ``T (v - k w) >= v - k w`` (every
  kind of row has a margin of at least ``(1 - gamma) / 2`` in that weighting: a continue row
  ``1 - gamma``, a replacement ``1 - w(R)``, the renewal row ``w(R) - gamma``, an inspection between
  them), so ``v(R) - k w(R) <= `` the grid MDP's optimum ``<= V*(R)``.

Stopping: each grid iterates until the sup-norm change of a sweep is below a small fraction of the
gap asked for (the certificate then matches the grid's fixed point to well within the gap), or until
the bound meets ``rel_gap`` against a known ``upper`` bound; a new, finer grid starts only when its
predicted time (the last grid's, scaled by the nonzeros) fits before ``time_limit`` and its matrix in
``memory_bytes``: ``GROWTH`` times the points, or else the finest grid that fits, if it is at least
``LAST_GROWTH`` times finer.

The result carries the lower bound only (``upper`` nan, no policy): the grid policy's cost in the grid
MDP is not a cost of the POMDP. :mod:`cbm_pomdp.solvers.auto` pairs it with a solver whose policy gives
the upper bound.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from cbm_common import InputError
from cbm_common.memory import available_memory
from cbm_common.progress import progress_bar
from cbm_pomdp.finite.grid import FreudenthalGrid, n_grid_points
from cbm_pomdp.finite.sparse_mdp import SparseMDP, average_certificate
from cbm_pomdp.model import Action
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.policies.grid_policy import GridPolicy
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.grid_lp import build_grid_mdp, grid_lp_size
from cbm_pomdp.solvers.pbvi import check_limits
from cbm_pomdp.solvers.renewal_bounds import remaining_steps

__all__ = ["GridVI", "grid_vi_bytes"]

#: Bytes per nonzero of the grid MDP at the peak of its construction and iteration (the assembly's int32
#: COO arrays and the CSR matrix, then the row-sorted copy, discounted in place), measured at 51-54 on the
#: gearbox (resolution 100, both objectives; 97 before the assembly dropped its int64 pieces), with a margin.
BYTES_PER_NNZ = 60
#: Default cap on the grid's memory (within the 2 GiB budget of a report at realistic size).
DEFAULT_MEMORY = 3 * 2**29
#: The first grid has about this many points; each next one about ``GROWTH`` times as many.
FIRST_POINTS = 2_000
GROWTH = 2.5
#: When a grid GROWTH times finer would not finish in the time (or fit in memory) left, the finest that would
#: is solved instead, if it has at least this many times the points.
LAST_GROWTH = 1.25
#: A grid stops iterating when a sweep changes no value by more than this fraction of the gap asked for.
SWEEP_TOL = 0.02


def grid_vi_bytes(m: int, n_obs: int, resolution: int, perfect_inspection: bool) -> int:
    """Bytes the iteration of the resolution-``resolution`` grid over ``m`` alive states takes (estimate)."""
    return int(grid_lp_size(resolution, n_obs, m, perfect_inspection)["nnz"] * BYTES_PER_NNZ)


@dataclass(frozen=True)
class GridVI:
    """Certified grid lower bound by value iteration on refining grids (configuration; module docstring).

    Parameters
    ----------
    rel_gap : with ``upper``, stop once ``(upper - lower) / upper <= rel_gap``; also sets the sweep tolerance.
    time_limit : seconds for all grids together.
    upper : a known upper bound on the optimum (e.g. a policy's cost), for the stopping rule; ``None``: none.
    max_resolution : the finest grid allowed, solved last when the time and memory allow (``None``: no cap).
    memory_bytes : cap on the memory of the finest grid (default 1.5 GiB, never more than is available).
    progress : tqdm bar (grids, bound) on stderr, only when stderr is a terminal.
    """

    rel_gap: float = 1e-3
    time_limit: float = 60.0
    upper: float | None = None
    max_resolution: int | None = None
    memory_bytes: int | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        check_limits(rel_gap=self.rel_gap, time_limit=self.time_limit)
        r = self.max_resolution
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 1):
            raise InputError("max_resolution", r, "must be an integer >= 1 (or None)")
        if self.memory_bytes is not None and not (isinstance(self.memory_bytes, (int, np.integer))
                                                   and self.memory_bytes > 0):
            raise InputError("memory_bytes", self.memory_bytes, "must be a positive integer (bytes)")
        if self.upper is not None and not math.isfinite(self.upper):
            raise InputError("upper", self.upper, "must be a finite number (or None)")

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        """``lower`` = the certified bound (model units: cost rate, or expected discounted cost from a new
        component), ``value`` = the same, ``upper`` = nan, ``policy`` = None; ``extra`` has ``resolution``
        (the finest grid solved), ``grid_points``, ``nnz``, ``sweeps``, ``levels`` (one row per grid:
        resolution, points, nonzeros, sweeps, bound, seconds) and ``objective``."""
        return self.solve_with_controller(pomdp)[0]

    def solve_with_controller(self, pomdp: MaintenancePOMDP) -> tuple[SolveResult, GridPolicy | None]:
        """:meth:`solve`, and the finest grid's controller (:class:`~cbm_pomdp.policies.grid_policy.GridPolicy`
        over the values of the iteration, in either objective; it picks the action of least ``Q``, so its
        beliefs are reasonable ones for :mod:`cbm_pomdp.solvers.controller_bound`; its cost is not certified)."""
        t0 = time.perf_counter()
        deadline = t0 + self.time_limit
        pr = pomdp.problem
        gamma = pr.discount
        m, perfect = pomdp.m, pr.perfect_inspection
        budget = min(DEFAULT_MEMORY if self.memory_bytes is None else int(self.memory_bytes), available_memory())
        l_max = float(remaining_steps(pomdp)[0])
        r_cap = self.max_resolution if self.max_resolution is not None else 10**9
        r = min(_first_resolution(m), r_cap)
        if grid_vi_bytes(m, pomdp.n_obs, r, perfect) > budget:
            raise InputError("memory_bytes", budget, f"too small for the coarsest grid ({r} over {m} alive states)")
        best, prev, levels, sweeps_all, controller = -math.inf, None, [], 0, None
        level_s, level_nnz = None, None
        bar = progress_bar(enabled=self.progress, desc="grid-vi", unit="grid")
        while True:
            t_start = time.perf_counter()
            gm = build_grid_mdp(pomdp, r, lp=False)
            it = _Iteration(gm, pomdp, gamma, l_max)
            points, nnz = gm.grid.size, int(gm.full.P.nnz)
            del gm                                                 # the iteration keeps what it needs
            if prev is not None:
                it.warm_start(*prev)
            elif gamma is None:
                it.g = average_certificate(it.mdp, it.u)
            bound, sweeps, done = it.run(deadline, self.rel_gap, self.upper)
            sweeps_all += sweeps
            best = max(best, bound)
            secs = time.perf_counter() - t_start
            levels.append({"resolution": r, "points": points, "nnz": nnz, "sweeps": sweeps,
                           "bound": bound, "seconds": secs})
            bar.update(1)
            bar.set_postfix_str(f"r={r} lower {best:.6g}", refresh=False)
            prev = (it.grid, it.u, it.g)
            controller = it.controller(pomdp)
            del it
            level_s, level_nnz = secs, nnz
            if self.upper is not None and self.upper - best <= self.rel_gap * max(abs(self.upper), abs(best)):
                break
            if not done or r >= r_cap:                             # the clock stopped this grid, or the last
                break
            # a finer grid only when it is expected to finish (its time scales with the nonzeros) and fits in
            # memory: GROWTH times the points, or else the finest that fits if it is still LAST_GROWTH times finer
            def fits(s: int, _s=level_s, _nnz=level_nnz) -> bool:
                nnz_s = grid_lp_size(s, pomdp.n_obs, m, perfect)["nnz"]
                return (time.perf_counter() + _s * nnz_s / max(_nnz, 1) * 1.2 <= deadline
                        and grid_vi_bytes(m, pomdp.n_obs, s, perfect) <= budget)

            r_next = min(_next_resolution(m, r), r_cap)
            while r_next > r and not fits(r_next):
                r_next -= 1
            if r_next <= r or n_grid_points(m, r_next) < LAST_GROWTH * n_grid_points(m, r):
                break
            r = r_next
        bar.close()
        seconds = time.perf_counter() - t0
        last = levels[-1]
        extra = {"resolution": last["resolution"], "grid_points": last["points"], "nnz": last["nnz"],
                 "sweeps": sweeps_all, "levels": levels, "objective": "average" if gamma is None else "discounted",
                 "memory_bytes": budget}
        status = Status.OPTIMAL if self.upper is not None and self.upper - best <= self.rel_gap * abs(self.upper) \
            else Status.TIME_LIMIT if time.perf_counter() >= deadline else Status.MAX_ITER
        msg = f"grid lower bound at resolution {last['resolution']} ({last['points']} points)"
        return SolveResult(status, msg, None, best, lower=best, method="grid-vi", n_iter=len(levels),
                           wall_time_s=seconds, extra=extra), controller


@njit(cache=True)
def _gauss_seidel(order, row_ptr, indptr, indices, data, c, u):  # pragma: no cover - compiled
    """One Gauss-Seidel sweep ``u(s) <- min_rows c + P u`` over the states ``s = order[k]`` in turn (the rows of
    the ``k``-th are ``row_ptr[k]..row_ptr[k + 1]``, stored in sweep order); returns the largest change.

    A row's weight ``p`` on ``s`` itself is solved for, ``(c + sum_{j != s} P_j u_j) / (1 - p)``: the fixed point
    of ``u(s) = min_rows c + p u(s) + ...`` is the minimum of these (the grid's near-stationary beliefs,
    which a clean label maps into their own simplex, would otherwise converge at the rate ``p`` per sweep)."""
    d = 0.0
    for k in range(order.shape[0]):
        s = order[k]
        best = np.inf
        for r in range(row_ptr[k], row_ptr[k + 1]):
            q = c[r]
            p = 0.0
            for j in range(indptr[r], indptr[r + 1]):
                if indices[j] == s:
                    p += data[j]
                else:
                    q += data[j] * u[indices[j]]
            if p < 1.0 - 1e-9:
                q /= 1.0 - p
            else:
                q += p * u[s]
            if q < best:
                best = q
        ch = abs(best - u[s])
        if ch > d:
            d = ch
        u[s] = best
    return d


def _first_resolution(m: int) -> int:
    r = 1
    while n_grid_points(m, r + 1) <= FIRST_POINTS:
        r += 1
    return max(r, 2)


def _next_resolution(m: int, r: int) -> int:
    n = n_grid_points(m, r)
    s = r + 1
    while n_grid_points(m, s) < GROWTH * n:
        s += 1
    return s


class _Iteration:
    """Jacobi value iteration on one grid MDP (module docstring), rows sorted by state."""

    def __init__(self, gm, pomdp: MaintenancePOMDP, gamma: float | None, l_max: float) -> None:
        full = gm.full
        self.grid, self.gamma = gm.grid, gamma
        N = gm.grid.size
        self.F, self.R = N, N + 1
        # Gauss-Seidel order: F first, then the grid points from the most worn (fewest expected steps to
        # failure, where a continue step mostly leads) to the new belief, R last (its row is evaluated apart
        # from the sweep); the rows are stored in that order so that a sweep streams through them
        wear = gm.grid.points @ remaining_steps(pomdp)
        self.order = np.concatenate([[self.F], np.argsort(wear, kind="stable"), [self.R]]).astype(np.int64)
        rank = np.empty(full.n_states, dtype=np.int64)
        rank[self.order] = np.arange(full.n_states)
        order = np.argsort(rank[full.row_state], kind="stable")
        st = full.row_state[order]
        self.starts = np.flatnonzero(np.r_[True, st[1:] != st[:-1]])       # rows of order[k] from starts[k]
        self.row_ptr = np.append(self.starts, len(order)).astype(np.int64)
        P = full.P[order].tocsr()
        c, tau, act = full.cost[order], full.tau[order], full.row_action[order]
        self.step = 1.0 / l_max                            # g <- g + H / L_max
        if gamma is None:
            self.P, self.c = P, c
            # the certificate's MDP: the same rows, sorted (shares the arrays; the grid MDP can go)
            self.mdp = SparseMDP(full.n_states, st, act, P, c, tau, full.action_names)
        else:
            pr = pomdp.problem
            # which nonzeros a step separates from the decision: continue rows, the renewal row, and an
            # imperfect inspection's clean branch (every column but R)
            stepped = (act == int(Action.NONE)) & (tau > 0)
            insp = (act == int(Action.IN)) & (tau > 0)
            per_row = np.diff(P.indptr)
            mask = np.repeat(stepped, per_row) | (np.repeat(insp, per_row) & (P.indices != self.R))
            np.multiply(P.data, gamma, out=P.data, where=mask)           # P is this iteration's own copy
            del mask
            Pd = P
            pts = gm.grid.points
            found = np.zeros_like(c)
            rs = st[insp]
            found[insp] = pr.c_i + pts[rs] @ (pr.detection * pr.c_p)
            cd = np.where(stepped, gamma * c, np.where(insp, found + gamma * (c - found), c))
            self.P, self.c = Pd, cd
        self.tau = tau
        self.row_state, self.row_action = st, act
        self.u = np.zeros(full.n_states)
        self.g = 0.0

    def controller(self, pomdp: MaintenancePOMDP) -> GridPolicy:
        """The grid controller of the current values, ``Q(v, NONE) = c - g tau + P u`` at the grid points (the
        discounted rows when discounted: the inspection's and replacement's values then follow as in the rows)."""
        pr = pomdp.problem
        rows = np.flatnonzero((self.row_action == int(Action.NONE)) & (self.row_state < self.F))
        q = np.empty(self.F)
        pu = self.P @ self.u
        q[self.row_state[rows]] = self.c[rows] - self.g * self.tau[rows] + pu[rows]
        return GridPolicy(self.grid, q, float(self.u[self.R]), pr.c_i, np.asarray(pr.c_p, float), pomdp,
                          name=f"GridVI(r={self.grid.m})")

    def warm_start(self, grid: FreudenthalGrid, u: np.ndarray, g: float) -> None:
        """Start from the values and the rate of a coarser grid, interpolated at this grid's points."""
        N = grid.size
        self.u[:self.F] = grid.interpolate(u[:N], self.grid.points)
        self.u[self.F], self.u[self.R] = u[N], u[N + 1]
        self.g = g

    def sweep(self) -> float:
        """One Gauss-Seidel sweep at the trial rate ``g``, then the rate's update; returns the largest change."""
        u, P = self.u, self.P
        c = self.c - self.g * self.tau
        d = _gauss_seidel(self.order[:-1], self.row_ptr, P.indptr, P.indices, P.data, c, u)
        r0 = self.row_ptr[-2]                                               # R's one row, last
        lo, hi = P.indptr[r0], P.indptr[r0 + 1]
        H = float(c[r0] + P.data[lo:hi] @ u[P.indices[lo:hi]])              # u(R) = 0: the renewal is terminal
        self.g += H * self.step
        return max(d, abs(H) * self.step)

    def certificate(self) -> float:
        """The certified lower bound from the current values (module docstring)."""
        if self.gamma is None:
            return average_certificate(self.mdp, self.u)
        gam = self.gamma
        v = self.u + self.level                                             # v = h + K, v(R) = K
        tv = np.minimum.reduceat(self.c + self.P @ v, self.starts)          # T v at order[k]
        delta = max(float(np.max(v[self.order] - tv)), 0.0)
        return (self.level - delta * (1.0 + gam) / (1.0 - gam)) / gam

    @property
    def level(self) -> float:
        """Discounted: the renewal value ``K = v(R) = g / (1 - gamma)``."""
        return self.g / (1.0 - self.gamma)

    def run(self, deadline: float, rel_gap: float, upper: float | None) -> tuple[float, int, bool]:
        """Sweep until a sweep changes no value by more than ``SWEEP_TOL * rel_gap`` of the bound (scaled by
        ``(1 - gamma) / (1 + gamma)`` when discounted, the certificate's factor), the bound meets ``rel_gap``
        against ``upper``, or the deadline; returns ``(bound, sweeps, finished)``."""
        shrink = 1.0 if self.gamma is None else (1.0 - self.gamma) / (1.0 + self.gamma)
        n, best = 0, -math.inf
        while True:
            d = self.sweep()
            n += 1
            # the scale of the optimum: the trial rate, or the renewal value
            tol = SWEEP_TOL * rel_gap * shrink * abs(self.g if self.gamma is None else self.level)
            if not math.isfinite(d):
                raise ArithmeticError(f"grid value iteration diverged at resolution {self.grid.m}")
            if n % 25 == 0 or d <= tol:
                best = max(best, self.certificate())
                if upper is not None and upper - best <= rel_gap * max(abs(upper), abs(best)):
                    return best, n, True
                if d <= tol:
                    return best, n, True
            if time.perf_counter() > deadline:
                return max(best, self.certificate()), n, False
