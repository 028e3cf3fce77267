"""``auto`` for the maintenance POMDP: a policy's upper bound against the tightest lower bound in the time.

:class:`AutoMaintenance` (method ``auto`` for both objectives) runs two solvers one after the other and
reports the tightest certified bounds of the two:

* the **policy solver**, whose returned policy's exact cost is the upper bound and which has a lower
  bound of its own: :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI` for the long-run average,
  :class:`~cbm_pomdp.solvers.discounted.DiscountedSolver` with the heuristic search (HSVI on the flat
  discounted model) when ``problem.discount`` is set;
* when the belief simplex is small (at most :data:`GRID_MAX_ALIVE` alive states), the **grid lower bound**
  :class:`~cbm_pomdp.solvers.grid_vi.GridVI`. For the average: RenewalPBVI first for ``PROBE_SHARE`` of
  the time (the easy problems certify there); if not, the grid (at most ``1 - POLICY_SHARE`` of the time,
  stopping once the gap against the probe's policy is met), then RenewalPBVI again, starting from the
  grid's bound and stopping once its policy's cost is within ``rel_gap`` of it, with all the time left;
  the better of the two policies is returned. When discounted: the policy solver first
  (``POLICY_SHARE`` of the time), then the grid, which stops as soon as the gap against the policy's cost
  meets ``rel_gap``.

The rule follows the measurements of ``benchmarks/bench_pomdp_suite.py --sections maintenance``
(docs/pomdp-solver.md): on the realistic problems with few alive states and long cycles (the gearbox:
4 alive states, 28-week cycles), the policy solvers' upper bound settles within seconds while their
point-based lower bound lags, and the grid's lower bound overtakes it; with more alive states the grids
at a fundable resolution are too coarse, and the policy solver keeps the whole time. Stopping is on the
relative gap for both objectives.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

from cbm_common import InputError
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.controller_bound import plan_upper
from cbm_pomdp.solvers.pbvi import _seed_int, check_limits

__all__ = ["GRID_MAX_ALIVE", "PLAN_SHARE", "POLICY_SHARE", "PROBE_MAX_ALIVE", "PROBE_SHARE", "AutoMaintenance"]

#: The grid lower bound joins for at most this many alive states (the simplex's dimension plus one).
GRID_MAX_ALIVE = 7
#: Share of ``time_limit`` the policy solver gets at least when the grid joins (the grid gets at most the rest).
POLICY_SHARE = 0.35
#: Average cost: share of the first run of the renewal solver (it certifies the easy problems, such as the
#: paper's case, by itself; its upper bound lets the grid stop early).
PROBE_SHARE = 0.1
#: Average cost: the probe runs for at most this many alive states (above, one of its rounds can outlast its
#: share several times, and the grid's controller gives the better plans: docs/pomdp-solver.md).
PROBE_MAX_ALIVE = 5
#: Average cost: at most this share of the time left after the grid goes to the plans built from the grid's
#: controller (:mod:`cbm_pomdp.solvers.controller_bound`; they settle in seconds); the renewal solver gets the rest.
PLAN_SHARE = 0.5


@dataclass(frozen=True)
class AutoMaintenance:
    """The maintenance POMDP's ``auto`` method (configuration only; module docstring).

    Parameters
    ----------
    rel_gap : stop when ``(upper - lower) / max(|upper|, |lower|) <= rel_gap``.
    time_limit : seconds for both solvers together.
    seed : seed of the policy solver.
    progress : progress bars on stderr (when stderr is a terminal).
    memory_bytes : cap on the grid's memory (:class:`~cbm_pomdp.solvers.grid_vi.GridVI`).
    """

    rel_gap: float = 1e-3
    time_limit: float = 60.0
    seed: Any = 0
    progress: bool = False
    memory_bytes: int | None = None

    def __post_init__(self) -> None:
        check_limits(rel_gap=self.rel_gap, time_limit=self.time_limit)
        if self.rel_gap is None:
            raise InputError("rel_gap", None, "auto stops at a relative gap: give rel_gap")

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        """``value``/``upper`` = the policy's cost (model units), ``lower`` = the larger certified lower bound,
        ``policy`` = the policy solver's; ``extra`` has the policy solver's entries plus ``methods`` (one row per
        solver run: method, role, status, lower, upper, seconds) and ``lower_source``."""
        from cbm_pomdp.solvers.grid_vi import GridVI

        t0 = time.perf_counter()
        discounted = pomdp.problem.discount is not None
        grid = pomdp.m <= GRID_MAX_ALIVE
        if discounted or not grid:                     # the policy solver, then (discounted) the grid
            first = self._policy_solver(discounted, (POLICY_SHARE if grid else 1.0) * self.time_limit).solve(pomdp)
            runs = [("policy", first)]
            lower, upper = float(first.lower), float(first.upper)
            left = self.time_limit - (time.perf_counter() - t0)
            if grid and not _met(lower, upper, self.rel_gap) and left > 0.05 * self.time_limit:
                g, controller = GridVI(rel_gap=self.rel_gap, time_limit=(1.0 - PLAN_SHARE / 2) * left, upper=upper,
                                       memory_bytes=self.memory_bytes,
                                       progress=self.progress).solve_with_controller(pomdp)
                runs.append(("lower", g))
                lower = max(lower, float(g.lower))
                left = self.time_limit - (time.perf_counter() - t0)
                if not _met(lower, upper, self.rel_gap) and left > 0.02 * self.time_limit:
                    plans = plan_upper(pomdp, controller, lower, time.perf_counter() + left, lower=lower,
                                       rel_gap=self.rel_gap, seed=_seed_int(self.seed))
                    runs.append(("policy", plans))
                    if plans.upper < upper:
                        first, upper = plans, float(plans.upper)
        else:                     # a probe, the grid, plans from the grid, then the renewal solver from its bound
            runs, first, lower, upper = [], None, -math.inf, math.inf
            if pomdp.m <= PROBE_MAX_ALIVE:
                first = self._policy_solver(False, PROBE_SHARE * self.time_limit).solve(pomdp)
                runs.append(("policy", first))
                lower, upper = float(first.lower), float(first.upper)
            if not _met(lower, upper, self.rel_gap):
                g, controller = GridVI(rel_gap=self.rel_gap, time_limit=(1.0 - POLICY_SHARE) * self.time_limit,
                                       upper=upper if math.isfinite(upper) else None, memory_bytes=self.memory_bytes,
                                       progress=self.progress).solve_with_controller(pomdp)
                runs.append(("lower", g))
                lower = max(lower, float(g.lower))
                left = self.time_limit - (time.perf_counter() - t0)
                if controller is not None and not _met(lower, upper, self.rel_gap) and left > 0.05 * self.time_limit:
                    frozen = None if first is None else (first.policy.cost, first.policy.length, first.policy.actions)
                    plans = plan_upper(pomdp, controller, lower, time.perf_counter() + PLAN_SHARE * left,
                                       lower=lower, rel_gap=self.rel_gap, seed=_seed_int(self.seed), frozen=frozen)
                    runs.append(("policy", plans))
                    if plans.upper < upper:
                        first, upper = plans, float(plans.upper)
                left = self.time_limit - (time.perf_counter() - t0)
                if first is None or (not _met(lower, upper, self.rel_gap) and left > 0.05 * self.time_limit):
                    again = self._policy_solver(False, max(left, 0.05 * self.time_limit), lower).solve(pomdp)
                    runs.append(("policy", again))
                    if first is None or again.upper < upper:
                        first, upper = again, float(again.upper)
                    lower = max(lower, float(again.lower))
        seconds = time.perf_counter() - t0
        rel = (upper - lower) / max(abs(upper), abs(lower))
        met = rel <= self.rel_gap
        # the method whose bound is reported (a renewal run started from the grid's bound credits the grid)
        grid_lower = max((r.lower for role, r in runs if role == "lower"), default=-math.inf)
        source = "grid-vi" if grid_lower >= lower else max(runs, key=lambda r: r[1].lower)[1].method
        if met:
            status, msg = Status.CONVERGED, f"relative gap {rel:.3g} <= {self.rel_gap:g} ({source} lower bound)"
        else:
            status = Status.TIME_LIMIT
            msg = f"time limit {self.time_limit:g} s reached with relative gap {rel:.3g} ({source} lower bound)"
        methods = [{"method": r.method, "role": role, "status": r.status.value, "lower": float(r.lower),
                    "upper": float(r.upper), "seconds": r.wall_time_s} for role, r in runs]
        extra = {**first.extra, "methods": methods, "lower_source": source, "policy_lower_bound": float(first.lower)}
        for role, r in runs:
            if role == "lower":
                extra.update(grid_resolution=r.extra.get("resolution"), grid_points=r.extra.get("grid_points"))
        return replace(first, status=status, message=msg, lower=lower, upper=upper, method="auto",
                       wall_time_s=seconds, extra=extra)

    def _policy_solver(self, discounted: bool, time_limit: float, lower_bound: float | None = None):
        time_limit = max(time_limit, 1e-3)
        if discounted:
            from cbm_pomdp.solvers.discounted import DiscountedSolver

            return DiscountedSolver(method="hsvi", rel_gap=self.rel_gap, time_limit=time_limit, seed=self.seed)
        from cbm_pomdp.solvers.pbvi import RenewalPBVI

        return RenewalPBVI(rel_gap=self.rel_gap, time_limit=time_limit, seed=self.seed, lower_bound=lower_bound)


def _met(lower: float, upper: float, rel_gap: float) -> bool:
    return math.isfinite(lower) and math.isfinite(upper) and upper - lower <= rel_gap * max(abs(upper), abs(lower))
