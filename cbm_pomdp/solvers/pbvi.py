"""The POMDP optimum of the CBM problem: Dinkelbach iterations over point-based renewal bounds.

:class:`RenewalPBVI` is the solver configuration; ``RenewalPBVI(...).solve(pomdp)`` takes a
:class:`~cbm_pomdp.observe.belief.MaintenancePOMDP` and returns a :class:`~cbm_pomdp.results.SolveResult`:
``value`` = the upper bound (the cost rate of the returned policy's renewal plan, a realizable policy),
``lower``/``upper`` certified bounds on the optimum ``g*``, ``status`` ``CONVERGED`` when
``(upper - lower) / upper <= rel_gap``, else ``TIME_LIMIT`` / ``MAX_ITER`` with the bounds reached.
``policy`` is a :class:`~cbm_pomdp.policies.belief_policy.POMDPPolicy`. The math is in
:mod:`cbm_pomdp.solvers.dinkelbach` (outer iteration) and :mod:`cbm_pomdp.solvers.renewal_bounds`
(inner bounds).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.full_info import fi_rate
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.dinkelbach import dinkelbach
from cbm_pomdp.solvers.limits import check_limits
from cbm_pomdp.solvers.renewal_bounds import CBMBounds, CBMRenewal

__all__ = ["RenewalPBVI", "check_limits", "require_average"]


def require_average(problem: CBMProblem, method: str) -> None:
    """Refuse a discounted problem in an average-cost solver (naming the objective and what to use)."""
    if problem.discount is not None:
        raise InputError("objective.kind", "discounted", f"{method} solves the long-run average cost; solve a "
                         "discounted problem with solve(pomdp, 'auto' | 'hsvi' | 'sarsop' | 'pbvi')")


@dataclass(frozen=True)
class RenewalPBVI:
    """Dinkelbach over point-based renewal bounds (configuration only; see the module docstring).

    Parameters
    ----------
    rel_gap : stop when ``(upper - lower) / upper <= rel_gap``.
    time_limit : wall-time limit in seconds (the result then says ``TIME_LIMIT`` and keeps its bounds).
    seed : seed of the belief sampling (int, numpy Generator or SeedSequence).
    belief_resolution : minimum L1 distance between belief points.
    max_iter : Dinkelbach rounds.
    lower_bound : a certified lower bound on ``g*`` from another method (e.g. the grid of
        :mod:`cbm_pomdp.solvers.grid_vi`): the bound side starts there, and the solver stops once its upper
        bound is within ``rel_gap`` of it; ``None``: the full-information optimum only.
    """

    rel_gap: float = 1e-3
    time_limit: float = 60.0
    seed: Any = 0
    belief_resolution: float = 1e-3
    max_iter: int = 100_000
    lower_bound: float | None = None

    def __post_init__(self) -> None:
        check_limits(rel_gap=self.rel_gap, time_limit=self.time_limit)
        if not self.belief_resolution > 0:
            raise InputError("belief_resolution", self.belief_resolution, "must be > 0")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise InputError("max_iter", self.max_iter, "must be an integer >= 1")
        if self.lower_bound is not None and not math.isfinite(self.lower_bound):
            raise InputError("lower_bound", self.lower_bound, "must be a finite number (or None)")

    #: the result's ``method``
    method: ClassVar[str] = "pbvi"

    def _inner(self, bounds: CBMBounds, seed: int, target: float) -> CBMRenewal:
        """The renewal problem that :func:`dinkelbach` drives (a subclass may explore differently)."""
        return CBMRenewal(bounds, seed=seed, target=target)

    def _extra(self, inner: CBMRenewal) -> dict[str, Any]:
        """More entries of the result's ``extra`` (a subclass's counters)."""
        return {}

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        """The POMDP optimum with certified bounds (module docstring)."""
        t0 = time.perf_counter()
        problem, gap, time_limit, max_iter = pomdp.problem, self.rel_gap, self.time_limit, self.max_iter
        require_average(problem, type(self).__name__)
        bounds = CBMBounds(pomdp, resolution=self.belief_resolution)
        inner = self._inner(bounds, seed=_seed_int(self.seed), target=max(gap, 1e-9) * 0.1)
        g0 = _start_rate(problem)
        inner.deadline = t0 + time_limit
        res = dinkelbach(inner, g0=g0, ecl_max=float(bounds.rtf[0]), gap=gap, time_limit=time_limit,
                         max_iter=max_iter, lower0=max(_oracle_rate(problem), self.lower_bound or -math.inf))
        policy = POMDPPolicy(pomdp, bounds.cost, bounds.length, bounds.action, res.upper, res.lower, res.upper)
        msg = {Status.CONVERGED: f"relative gap <= {gap:g}", Status.TIME_LIMIT: f"time limit {time_limit:g} s reached",
               Status.MAX_ITER: f"{max_iter} iterations reached"}[res.status]
        obs = pomdp.obs
        extra = {"cost_rate": res.upper, "ecc": res.ecc, "ecl": res.ecl, "n_alpha": int(len(bounds.action)),
                 "n_beliefs": int(len(bounds.points)), "observation": obs.kind, "n_obs": obs.n_obs,
                 "smoothing": obs.smoothing, "hull_builds": inner.hull_builds}
        extra.update(self._extra(inner))
        return SolveResult(res.status, msg, policy, res.upper, res.lower, res.upper, method=self.method,
                           n_iter=res.n_iter, wall_time_s=time.perf_counter() - t0, history=res.history, extra=extra)


def _seed_int(seed: Any) -> int:
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(2**63))
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.generate_state(1, dtype=np.uint64)[0])
    return 0 if seed is None else int(seed)


def _start_rate(problem: CBMProblem) -> float:
    """The first trial rate: the better of "replace at every step" and "inspect at every step" (the rate of
    a realizable policy under perfect inspection; only a starting point otherwise)."""
    m = problem.n_alive
    Q = problem.transition[0, :m]
    step = problem.p_fail[0] * problem.c_c + Q @ problem.operating
    replace = step + Q @ problem.c_p
    inspect = step + problem.c_i * Q.sum() + Q @ (problem.detection * problem.c_p)
    return float(min(replace, inspect))


def _oracle_rate(problem: CBMProblem) -> float:
    """A floor for ``g*``: the optimal rate of the fully observed problem
    (:func:`~cbm_pomdp.policies.full_info.fi_rate`; ``c_p (1 - p_HH)`` on the paper's case)."""
    return fi_rate(problem)[0]
