"""The belief-grid lower bound on the CBM POMDP's optimal cost rate ``g*``, and its grid controller.

The grid MDP
------------
Decision beliefs ``b`` over the ``m`` alive states (:mod:`cbm_pomdp.observe.belief`: after the step's
observation; canonical order, 0 = new) are restricted to the Freudenthal grid of resolution ``r``
(:mod:`cbm_pomdp.finite.grid`). Two more states: ``F`` (failed, found at the step's start) and ``R`` (a
new component before its first step). One period is one Markov move. With ``step_op = Q op`` (the
expected operating cost of a continue step, :mod:`cbm_pomdp.model`), rows (``tau`` = expected duration
in periods, :class:`~cbm_pomdp.finite.lp_mdp.SparseMDP`):

============ ========== ========================== ================================================
row          tau        cost                       next state
============ ========== ========================== ================================================
NONE at b    1          ``b . step_op``            ``F`` w.p. ``P(F | b)``; else for each symbol ``o``
                                                   (probability ``P(o, not F | b)``) the vertices
                                                   of the Freudenthal simplex of ``b'_o`` with its
                                                   barycentric weights
PM at b      0          ``b . cp``                 ``R``
IN at b      ``p``      ``c_i + b . (det cp)       ``R`` w.p. ``1 - p`` (a reported defect is replaced);
                        + p b_clean . step_op``    w.p. ``p = P(clean | b)`` the NONE successors of
                                                   ``b_clean`` (the component goes on); under perfect
                                                   inspection ``b_clean = e_new``: ``R`` w.p. 1, tau 0
IN+PM at b   0          ``c_i + b . cp``           ``R`` (dominated; kept for completeness)
F            0          ``c_c``                    ``R``
R            1          ``e_new . step_op``        as NONE at ``e_new`` (the new component's first step)
============ ========== ========================== ================================================

The time of a cycle is thus the number of Markov moves from the new component to the replacement
step inclusive, exactly the cycle length of ``docs/decision-model.md``, and the average
cost per period of this semi-Markov MDP is comparable with ``g*`` (perfect observations: every
successor is a vertex, the grid MDP *is* the fully observed problem and gives 2.5 on the paper's
case). ``R`` is reached by every policy (:func:`~cbm_pomdp.finite.lp_mdp.check_renewal`, checked), so the
unichain LP of :func:`~cbm_pomdp.finite.lp_mdp.average_cost_lp` applies.

Why it is a lower bound (Lovejoy 1991; Yu and Bertsekas 2004)
------------------------------------------------------------
For any discount (per period) the optimal cost ``V`` of the belief MDP is concave in ``b``: the
continue term ``sum_o P(o | b) V(b'_o)`` is the perspective of a concave function composed with the
linear prediction, the inspection term ``c_i + b . (det cp) + P(clean | b) C(b_clean)`` is such a
perspective too (of the continue value at the linear map ``b * (1 - det)``), replacements are linear, and
minima of concave functions are concave. The barycentric interpolant of a concave function lies
below it (``sum_k lambda_k V(v_k) <= V(sum_k lambda_k v_k)``), so the grid Bellman operator satisfies
``T_grid V <= T V = V``; by monotonicity its fixed point is ``<= V`` at the grid points, and the
discounted costs' vanishing-discount limit gives ``g_grid <= g*`` (Yu and Bertsekas, Theorem 1). The
certificate of :func:`~cbm_pomdp.finite.lp_mdp.average_certificate` makes the reported bound a lower bound
on ``g_grid`` whatever the LP's tolerance, hence on ``g*``.

The grid controller
-------------------
:class:`~cbm_pomdp.policies.grid_policy.GridPolicy` (in :mod:`cbm_pomdp.policies.grid_policy`; built here from the
LP's bias by :class:`GridLP`) runs the exact belief filter and acts by the barycentric lookup of the grid
MDP's Q-values ``Q(b, a) = sum_k lambda_k Q(v_k, a)`` for NONE (and at ``b_clean`` for IN), with
``b . cp`` (PM) and ``c_i + b . cp`` (IN+PM); its Monte Carlo
cost is achievable (an upper bound on ``g*`` up to sampling error). It supplies a compiled
``mc_kernel`` for :func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc`.

Size and memory: ``N = C(r + m - 1, m - 1)`` grid points and about ``N * (m n_obs + m + 4)`` nonzeros
(twice the continue part under imperfect inspection)
(:func:`grid_lp_size`); a resolution whose LP would not fit in the available memory is refused
before anything is built (:class:`~cbm_common.InputError` naming ``--resolution``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

from cbm_common import InputError
from cbm_common.memory import available_memory
from cbm_common.progress import progress_bar
from cbm_pomdp.evaluation.montecarlo import evaluate_mc
from cbm_pomdp.finite.grid import FreudenthalGrid, n_grid_points
from cbm_pomdp.finite.lp_mdp import SparseMDP, average_cost_lp
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP, e_new
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.grid_policy import GridPolicy
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.pbvi import require_average

__all__ = [
    "DEFAULT_RESOLUTION",
    "GRID_SOLVER_OPTS",
    "GridMDP",
    "GridPolicy",
    "build_grid_mdp",
    "check_resolution",
    "grid_bound_table",
    "grid_lp_size",
    "merge_symbols",
]

#: Default resolution of the CBM grid (certified gap <= 1 % with the default bank; docs/lp-bounds.md).
DEFAULT_RESOLUTION = 30
#: Bytes of solver memory per LP nonzero (cvxpy canonicalisation + Clarabel's KKT factor), measured
#: on the CBM grid LPs (docs/lp-bounds.md) with a safety factor of 2.
BYTES_PER_NNZ = 600
_CHUNK_BELIEFS = 200_000
#: Clarabel settings of the grid LP: 1e-7 tolerances (enough to identify the optimal policy; the
#: reported bound is the certificate, valid at any tolerance). The default ``qdldl`` factorisation;
#: ``faer`` (supernodal, multithreaded) was not faster on 2 shared cores (benchmarks/bench_grid_lp.py).
GRID_SOLVER_OPTS = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}


@dataclass(frozen=True, eq=False)
class GridMDP:
    """The grid MDP of a CBM problem (see the module docstring).

    Attributes
    ----------
    grid:
        The Freudenthal grid (states ``0..N-1``).
    mdp:
        The semi-Markov MDP restricted to the states reachable from ``R`` (:func:`_reachable`).
    states:
        ``(n,)`` original indices of the states of :attr:`mdp`: grid indices, ``N`` (= ``F``) and
        ``N + 1`` (= ``R``, the renewal state).
    full:
        The MDP over all ``N + 2`` states (used to extend the controller to unreachable points).
    vertex:
        ``(m,)`` grid indices of the corners ``e_s`` (``e_new`` first).
    pomdp:
        The belief dynamics it was built from.
    build_seconds:
        Construction time.
    """

    grid: FreudenthalGrid
    mdp: SparseMDP
    vertex: np.ndarray
    pomdp: MaintenancePOMDP
    build_seconds: float
    states: np.ndarray
    full: SparseMDP

    @property
    def n_points(self) -> int:
        return self.grid.size

    @property
    def renewal_state(self) -> int:
        """Index of ``R`` in :attr:`mdp` (the last kept state)."""
        return int(np.searchsorted(self.states, self.grid.size + 1))


def grid_lp_size(m: int, n_obs: int, n_states: int = 4, perfect_inspection: bool = True) -> dict[str, int]:
    """Sizes of the grid LP at resolution ``m`` over ``n_states`` alive states: points, rows, an upper
    bound on nonzeros, bytes needed.

    The memory estimate is ``BYTES_PER_NNZ`` per nonzero plus a dense ``N x N`` float64 block: each
    continue-row links ~``n_states n_obs`` states, so the KKT factor fills in almost densely (measured:
    0.37 GB peak at m = 30 on the paper's 4 states, of which the factor is about a third).
    """
    k = int(n_states)
    N = n_grid_points(k, m)
    rows = 4 * N + 2
    cont = k * n_obs + 1
    nnz = N * cont + N * 3 + (N * (cont + 1) if not perfect_inspection else 0) + 2 + cont
    return {"points": N, "rows": rows, "nnz": nnz, "bytes": nnz * BYTES_PER_NNZ + 8 * N * N}


def check_resolution(m: Any, n_obs: int, memory_bytes: int | None = None, n_states: int = 4,
                     perfect_inspection: bool = True) -> int:
    """Validate the grid ``resolution`` and refuse, up front, one whose LP would not fit in memory."""
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or int(m) < 1:
        raise InputError("resolution", m, "must be an integer >= 1")
    m = int(m)
    size = grid_lp_size(m, n_obs, n_states, perfect_inspection)
    avail = available_memory() if memory_bytes is None else int(memory_bytes)
    if size["bytes"] > avail:
        raise InputError(
            "resolution", m,
            f"the grid LP would need about {size['bytes'] / 2**30:.1f} GiB ({size['points']} grid points, "
            f"{size['nnz']:.3g} nonzeros), more than the {avail / 2**30:.1f} GiB available; use a smaller "
            "resolution",
        )
    return m


def merge_symbols(obs: ObservationModel, decimals: int = 12) -> ObservationModel:
    """The observation model with proportional columns of ``Z`` merged (an exact reduction).

    Symbols whose likelihood vectors ``Z[:, o]`` are proportional give the same successor belief;
    summing them changes no belief and no probability. The bank estimator's smoothing makes every
    unseen symbol such a duplicate (64 -> 47 symbols for the default bank).
    """
    Z = obs.Z
    tot = Z.sum(axis=0)
    key = np.round(Z / np.where(tot > 0, tot, 1.0), decimals)
    _, group = np.unique(key.T, axis=0, return_inverse=True)
    group = np.asarray(group).ravel()
    if group.max() + 1 == Z.shape[1]:
        return obs
    merged = np.zeros((Z.shape[0], group.max() + 1))
    np.add.at(merged.T, group, Z.T)
    return ObservationModel(merged, kind="matrix", smoothing=obs.smoothing, source=obs.source)


def _transition_block(grid: FreudenthalGrid, pomdp: MaintenancePOMDP, B: np.ndarray) -> tuple[np.ndarray, ...]:
    """COO pieces ``(row, col, val)`` of the continue-transition from beliefs ``B`` (local row numbers).

    Columns are grid indices, and ``grid.size`` for ``F``.
    """
    n, n_obs, k = len(B), pomdp.n_obs, pomdp.m
    rows, cols, vals = [], [], []
    step = max(1, _CHUNK_BELIEFS // max(1, n_obs))
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        p_fail, joint, succ = pomdp.successors(B[lo:hi])
        idx, lam = grid.barycentric(succ.reshape(-1, k))
        w = (joint.reshape(-1, 1) * lam).ravel()
        r = np.repeat(np.arange(lo, hi), n_obs * k)
        keep = w > 0
        # int32 indices (a grid of 2^31 states would need terabytes): a third less memory in the assembly
        rows += [r[keep].astype(np.int32), np.arange(lo, hi, dtype=np.int32)[p_fail > 0]]
        cols += [idx.ravel()[keep].astype(np.int32), np.full(int(np.count_nonzero(p_fail > 0)), grid.size, np.int32)]
        vals += [w[keep], p_fail[p_fail > 0]]
        del p_fail, joint, succ, idx, lam, w, r, keep
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def build_grid_mdp(pomdp: MaintenancePOMDP, m: int, memory_bytes: int | None = None, lp: bool = True) -> GridMDP:
    """The grid MDP at resolution ``m`` (sparse; see the module docstring for its rows).

    The LP merges symbols with identical likelihoods (:func:`merge_symbols`: same bound, fewer rows).
    ``lp=False`` (for value iteration, :mod:`cbm_pomdp.solvers.grid_vi`): no LP memory check (the caller
    checks its own), and :attr:`GridMDP.mdp` is the full MDP (no reachability pass).
    """
    t0 = time.perf_counter()
    problem = pomdp.problem
    k = pomdp.m
    perfect = problem.perfect_inspection
    m = check_resolution(m, pomdp.n_obs, memory_bytes if lp else 2**62, k, perfect)
    lp_dyn = MaintenancePOMDP(problem, merge_symbols(pomdp.obs))
    grid = FreudenthalGrid(k, m)
    N = grid.size
    F, R = N, N + 1
    S = N + 2
    pts = grid.points
    vertex = grid.index_of(np.eye(k))
    c_i, c_c = problem.c_i, problem.c_c
    cp, det = problem.c_p, problem.detection
    step_op = problem.transition[:k, :k] @ problem.operating
    # row blocks: NONE (N), PM (N), IN (N), IN+PM (N), F, R
    r_none, c_none, v_none = _transition_block(grid, lp_dyn, pts)
    r_r, c_r, v_r = _transition_block(grid, lp_dyn, e_new(k)[None, :])
    off_pm, off_in, off_inpm = N, 2 * N, 3 * N
    off_f = 4 * N
    off_r = off_f + 1
    n_rows = off_r + 1
    found = c_i + pts @ (det * cp)
    if perfect:
        in_row, in_col, in_val = off_in + np.arange(N), np.full(N, R), np.ones(N)
        in_cost, in_tau = found, np.zeros(N)
    else:
        p_clean, clean = lp_dyn.inspect(pts)
        r_c, c_c2, v_c = _transition_block(grid, lp_dyn, clean)
        det_p = 1.0 - p_clean
        has = det_p > 0
        in_row = np.concatenate([off_in + r_c, off_in + np.flatnonzero(has)])
        in_col = np.concatenate([c_c2, np.full(int(has.sum()), R)])
        in_val = np.concatenate([v_c * p_clean[r_c], det_p[has]])
        in_cost, in_tau = found + p_clean * (clean @ step_op), p_clean
    i32 = np.int32 if n_rows < 2**31 - 1 else np.int64
    row = np.concatenate([r_none, off_pm + np.arange(N, dtype=i32), in_row, off_inpm + np.arange(N, dtype=i32),
                          np.array([off_f], i32), off_r + r_r]).astype(i32, copy=False)
    del r_none, r_r, in_row
    col = np.concatenate([c_none, np.full(N, R, i32), in_col, np.full(N, R, i32), np.array([R], i32),
                          c_r]).astype(i32, copy=False)
    del c_none, c_r, in_col
    val = np.concatenate([v_none, np.ones(N), in_val, np.ones(N), [1.0], v_r])
    del v_none, v_r, in_val
    # the memory peak of the build: the assembly (sums duplicates), then the row renormalisation in place
    P = sp.coo_matrix((val, (row, col)), shape=(n_rows, S)).tocsr()
    del row, col, val
    P.sum_duplicates()
    P.eliminate_zeros()
    # renormalise the tiny rounding of the barycentric weights (rows sum to 1 within ~1e-15)
    sums = np.asarray(P.sum(axis=1)).ravel()
    P.data *= np.repeat(1.0 / sums, np.diff(P.indptr))
    ar = np.arange(N)
    row_state = np.concatenate([ar, ar, ar, ar, [F], [R]])
    row_action = np.concatenate([np.full(N, int(Action.NONE)), np.full(N, int(Action.PM)),
                                 np.full(N, int(Action.IN)), np.full(N, int(Action.IN_PM)),
                                 [int(Action.PM)], [int(Action.NONE)]])
    cost = np.concatenate([pts @ step_op, pts @ cp, in_cost, c_i + pts @ cp, [c_c], [step_op[0]]])
    tau = np.concatenate([np.ones(N), np.zeros(N), in_tau, np.zeros(N), [0.0], [1.0]])
    full = SparseMDP(S, row_state, row_action, P.tocsr(), cost, tau, tuple(a.name for a in Action))
    mdp, states = _reachable(full, R) if lp else (full, np.arange(S))
    return GridMDP(grid, mdp, vertex, pomdp, time.perf_counter() - t0, states, full)


def _reachable(mdp: SparseMDP, root: int) -> tuple[SparseMDP, np.ndarray]:
    """The sub-MDP of the states reachable from ``root`` under some policy (closed under every row).

    The optimal gain from ``root`` depends only on these states; dropping the others (about 30 %
    of the grid) shrinks the LP's factorisation several-fold. Returns the sub-MDP and the kept
    original state indices (ascending; new index ``i`` is ``states[i]``).
    """
    G = (mdp.incidence() @ mdp.P).tocsr()
    states = np.sort(breadth_first_order(G, root, directed=True, return_predecessors=False))
    new = np.full(mdp.n_states, -1, dtype=np.int64)
    new[states] = np.arange(len(states))
    rows = np.flatnonzero(new[mdp.row_state] >= 0)
    P = mdp.P[rows][:, states].tocsr()
    sub = SparseMDP(len(states), new[mdp.row_state[rows]], mdp.row_action[rows], P, mdp.cost[rows],
                    mdp.tau[rows], mdp.action_names)
    return sub, states


def _full_bias(gm: GridMDP, h: np.ndarray, g: float, tol: float = 1e-10, max_sweeps: int = 2000) -> np.ndarray:
    """Bias at every grid point: the LP's ``h`` on reachable states, Bellman sweeps on the others.

    Unreachable points matter only to the controller (a real belief may fall in their simplex). With
    ``g`` fixed their equations ``h(u) = min_rows c - g tau + P h`` form a stochastic shortest path into
    the reachable states (every policy reaches ``R``), solved by value iteration.
    """
    full = gm.full
    out = np.zeros(full.n_states)
    out[gm.states] = h
    unreach = np.ones(full.n_states, dtype=bool)
    unreach[gm.states] = False
    if not unreach.any():
        return out
    rows = np.flatnonzero(unreach[full.row_state])
    Pu, cu, st = full.P[rows], full.cost[rows] - g * full.tau[rows], full.row_state[rows]
    for _ in range(max_sweeps):
        q = cu + Pu @ out
        new = np.full(full.n_states, np.inf)
        np.minimum.at(new, st, q)
        delta = np.max(np.abs(new[unreach] - out[unreach]))
        out[unreach] = new[unreach]
        if delta < tol:
            break
    return out


def _policy_from(gm: GridMDP, res: SolveResult) -> GridPolicy:
    g = float(res.value)
    h = _full_bias(gm, np.asarray(res.extra["bias"]), g)
    none_rows = np.arange(gm.n_points)  # NONE rows come first, in grid order
    q_none = gm.full.cost[none_rows] - g + gm.full.P[none_rows] @ h
    pr = gm.pomdp.problem
    return GridPolicy(gm.grid, np.asarray(q_none), float(h[gm.grid.size + 1]), pr.c_i, np.asarray(pr.c_p, float),
                      gm.pomdp, name=f"GridLP(m={gm.grid.m})")


# ---------------------------------------------------------------------- solve
@dataclass(frozen=True)
class GridLP:
    """The certified Freudenthal-grid lower bound on ``g*`` (configuration only; module docstring).

    Parameters
    ----------
    resolution : grid resolution ``r`` (``C(r + m - 1, m - 1)`` points over ``m`` alive states); refused
        up front when the LP would not fit in ``memory_bytes`` (default: the available memory), with the
        size it would need.
    solver_opts : Clarabel settings (default :data:`GRID_SOLVER_OPTS`).
    """

    resolution: int = DEFAULT_RESOLUTION
    memory_bytes: int | None = None
    solver_opts: dict | None = None

    def __post_init__(self) -> None:
        m = self.resolution
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or int(m) < 1:
            raise InputError("resolution", m, "must be an integer >= 1")

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        """``lower`` = the certified bound, ``value`` = the LP optimum (``>= lower`` by the solver's
        tolerance), ``upper`` = nan (the grid policy's cost in the grid MDP is not a POMDP cost),
        ``policy`` = :class:`GridPolicy`; ``extra`` has ``resolution``, ``grid_points``, ``nnz``,
        ``build_seconds``, ``lp_seconds`` and ``methods`` (one row, role ``lower``)."""
        t0 = time.perf_counter()
        require_average(pomdp.problem, "GridLP")
        gm = build_grid_mdp(pomdp, self.resolution, self.memory_bytes)
        opts = dict(GRID_SOLVER_OPTS if self.solver_opts is None else self.solver_opts)
        res = average_cost_lp(gm.mdp, renewal=gm.renewal_state, solver_opts=opts, method="grid-lp")
        extra = {k: v for k, v in res.extra.items()
                 if k in ("lp_seconds", "solver", "cvxpy_status", "solver_iterations")}
        extra.update(resolution=gm.grid.m, grid_points=gm.n_points, lp_states=gm.mdp.n_states,
                     n_rows=gm.mdp.n_rows, nnz=int(gm.mdp.P.nnz), build_seconds=gm.build_seconds,
                     n_obs=pomdp.n_obs)
        if not res.success:
            return SolveResult(res.status, res.message, None, math.nan, method="grid-lp",
                               wall_time_s=time.perf_counter() - t0, extra=extra)
        if not res.extra.get("unichain", False):
            return SolveResult(Status.ERROR, "the grid MDP's renewal state is not reached by every policy", None,
                               math.nan, method="grid-lp", wall_time_s=time.perf_counter() - t0, extra=extra)
        pol = _policy_from(gm, res)
        extra["grid_mdp_policy_cost"] = float(res.upper)
        pos = np.minimum(np.searchsorted(gm.states, gm.vertex[1:]), len(gm.states) - 1)
        extra["known_fault_actions"] = {n: Action(int(res.policy.actions[i])).name if gm.states[i] == v else "n/a"
                                        for n, i, v in zip(pomdp.problem.degraded, pos, gm.vertex[1:], strict=True)}
        out = SolveResult(Status.OPTIMAL, f"grid lower bound at resolution {gm.grid.m}", pol, float(res.value),
                          lower=float(res.lower), method="grid-lp", n_iter=res.n_iter,
                          wall_time_s=time.perf_counter() - t0, extra=extra)
        extra["methods"] = [method_row(out, "lower")]
        return out


def grid_bound_table(
    problem: CBMProblem,
    bank: PosteriorBank | None = None,
    resolutions: tuple[int, ...] = (5, 10, 20, 30),
    obs: ObservationModel | None = None,
    progress: bool = True,
    mc_cycles: int = 0,
    seed: Any = 0,
) -> pd.DataFrame:
    """The certified lower bound as ``m`` grows: one row per resolution.

    Columns: ``resolution``, ``grid_points``, ``nnz``, ``lower_bound``, ``lp_value``, ``build_s``,
    ``lp_s``, ``total_s``, ``status``; with ``mc_cycles > 0`` also ``controller_cost`` and
    ``controller_half_width``: the Monte Carlo cost rate (95 % half-width) of the grid controller
    on i.i.d. draws from ``bank`` (an achievable cost; common random numbers across ``m``).
    """
    if obs is None:
        obs = ObservationModel.from_bank(bank if bank is not None else default_bank())
    rows = []
    for m in progress_bar(resolutions, enabled=progress, desc="grid LP"):
        r = GridLP(m).solve(MaintenancePOMDP(problem, obs))
        rows.append({
            "resolution": int(m), "grid_points": r.extra.get("grid_points"), "nnz": r.extra.get("nnz"),
            "lower_bound": r.lower, "lp_value": r.value, "build_s": r.extra.get("build_seconds"),
            "lp_s": r.extra.get("lp_seconds"), "total_s": r.wall_time_s, "status": r.status.value,
        })
        if mc_cycles and r.success:
            ev = evaluate_mc(problem, r.policy, bank if bank is not None else default_bank(), cycles=mc_cycles,
                             seed=seed)
            rows[-1].update(controller_cost=ev.cost_rate, controller_half_width=ev.cost_rate_half_width)
    return pd.DataFrame(rows)


def method_row(res: SolveResult, role: str) -> dict[str, Any]:
    """One row of ``extra['methods']``: which method gave which bound (``role``), at what resolution and cost."""
    return {"method": res.method, "role": role, "status": res.status.value, "value": res.value,
            "lower_bound": res.lower, "upper_bound": res.upper, "resolution": res.extra.get("resolution"),
            "seconds": res.wall_time_s}
