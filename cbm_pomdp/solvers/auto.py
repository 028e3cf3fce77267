"""``auto`` for the maintenance POMDP: a policy's upper bound against the tightest lower bound in the time.

:class:`AutoMaintenance` (method ``auto`` for both objectives) runs up to four solvers one after the other
and reports the tightest certified bounds:

* the **policy solver**, whose returned policy's exact cost is the upper bound and which has a lower
  bound of its own: :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI` for the long-run average,
  :class:`~cbm_pomdp.solvers.discounted.DiscountedSolver` with the heuristic search (HSVI on the flat
  discounted model) when ``problem.discount`` is set;
* when the belief simplex is small (at most :data:`GRID_MAX_ALIVE` alive states), the **grid lower bound**
  :class:`~cbm_pomdp.solvers.grid_vi.GridVI`, and then the **plans** of
  :mod:`cbm_pomdp.solvers.controller_bound`: exact plans as long as the cycles (Gauss-Seidel backups at the
  grid controller's simulated beliefs, continue plans that loop back to themselves), at the grid's bound;
  their renewal plan's value is the upper bound when it is the better one, and their policy is returned.

For the average: up to :data:`PROBE_MAX_ALIVE` alive states RenewalPBVI first for ``PROBE_SHARE`` of the
time (the easy problems, such as the paper's case, certify there; its plans join the sweeps); if not, the
grid (stopping once the gap against the probe's policy is met) with all but ``PLAN_RESERVE`` of the rest
(above ``PROBE_MAX_ALIVE``: ``1 - POLICY_SHARE`` of the time, no probe), the plans (at most ``PLAN_SHARE``
of what is left), then RenewalPBVI again with the time left, starting from the grid's bound (its own
informed lower bound can overtake the grid's in 6-7 states). When discounted: the policy solver first
(``DISCOUNTED_SHARE`` of the time when the grid joins), then the grid, which stops as soon as the gap
against the policy's cost meets ``rel_gap``, then the plans with the time left. The policy of the best
upper bound is returned.

The rule follows the measurements of ``benchmarks/bench_pomdp_suite.py --sections maintenance``
(docs/pomdp-solver.md): on the realistic problems (up to 7 alive states, long cycles) the renewal solver's
and HSVI's point-based lower bounds lag far behind the grid's, and their upper bounds settle within seconds
where cycles are short (the gearbox) but stay 3-60 % above the optimum where they are long (the conveyor's
150-day cycles), which the plans from the grid close. Stopping is on the relative gap for both objectives.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

from cbm_common import InputError
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.pbvi import _seed_int, check_limits

__all__ = ["DISCOUNTED_SHARE", "GRID_MAX_ALIVE", "PLAN_RESERVE", "PLAN_SHARE", "POLICY_SHARE", "PROBE_MAX_ALIVE",
           "PROBE_SHARE", "AutoMaintenance"]

#: The grid lower bound joins for at most this many alive states (the simplex's dimension plus one).
GRID_MAX_ALIVE = 7
#: Share of ``time_limit`` the policy solver gets at least when the grid joins (the grid gets at most the rest).
POLICY_SHARE = 0.35
#: Discounted, with the grid: the flat model's heuristic search gets this share first (its policy is the
#: fallback and its bound lets the grid stop early; the plans built after the grid give the better upper bound).
DISCOUNTED_SHARE = 0.2
#: Average cost: share of the first run of the renewal solver (it certifies the easy problems, such as the
#: paper's case, by itself; its upper bound lets the grid stop early).
PROBE_SHARE = 0.1
#: Average cost: the probe runs for at most this many alive states (above, one of its rounds can outlast its
#: share several times, and the grid's controller gives the better plans: docs/pomdp-solver.md).
PROBE_MAX_ALIVE = 5
#: Average cost, up to ``PROBE_MAX_ALIVE`` alive states: the share of the time after the probe kept from the
#: grid for the plans (seconds on the problems of ``benchmarks/problems``) and the renewal solver.
PLAN_RESERVE = 0.15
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
        ``policy`` = the policy of the best upper bound (the policy solver's or the plans'); ``extra`` has that
        run's entries plus ``methods`` (one row per solver run: method, role, status, lower, upper, seconds),
        ``lower_source`` and ``upper_source``."""
        from cbm_pomdp.solvers.controller_bound import plan_upper
        from cbm_pomdp.solvers.grid_vi import GridVI

        t0 = time.perf_counter()
        discounted = pomdp.problem.discount is not None
        grid = pomdp.m <= GRID_MAX_ALIVE
        if discounted or not grid:                     # the policy solver, then (discounted) the grid
            first = self._policy_solver(discounted, (DISCOUNTED_SHARE if grid else 1.0) * self.time_limit).solve(pomdp)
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
                # up to 5 alive states the grid's bound is the tighter one and gets all but the plans' reserve;
                # above, the renewal solver's own (informed) lower bound can overtake it and keeps its share
                share = ((1.0 - PLAN_RESERVE) * (1.0 - PROBE_SHARE) if pomdp.m <= PROBE_MAX_ALIVE
                         else 1.0 - POLICY_SHARE)
                g, controller = GridVI(rel_gap=self.rel_gap, time_limit=share * self.time_limit,
                                       upper=upper if math.isfinite(upper) else None, memory_bytes=self.memory_bytes,
                                       progress=self.progress).solve_with_controller(pomdp)
                runs.append(("lower", g))
                lower = max(lower, float(g.lower))
                left = self.time_limit - (time.perf_counter() - t0)
                if controller is not None and not _met(lower, upper, self.rel_gap) and left > 0.05 * self.time_limit:
                    frozen = None if first is None else (first.policy.cost, first.policy.length, first.policy.actions)
                    # up to PROBE_MAX_ALIVE states the renewal solver cannot lift the grid's bound: all the time left
                    share = 1.0 if pomdp.m <= PROBE_MAX_ALIVE else PLAN_SHARE
                    plans = plan_upper(pomdp, controller, lower, time.perf_counter() + share * left,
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
        extra = {**first.extra, "methods": methods, "lower_source": source, "upper_source": first.method,
                 "policy_lower_bound": float(first.lower)}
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
