"""``auto`` for the maintenance POMDP: a policy's upper bound against the tightest lower bound in the time.

:class:`AutoMaintenance` (method ``auto`` for both objectives) runs two solvers one after the other and
reports the tightest certified bounds of the two:

1. the **policy solver**, whose returned policy's exact cost is the upper bound and which has a lower
   bound of its own: :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI` for the long-run average,
   :class:`~cbm_pomdp.solvers.discounted.DiscountedSolver` with the heuristic search (HSVI on the flat
   discounted model) when ``problem.discount`` is set;
2. when it has not certified and the belief simplex is small (at most :data:`GRID_MAX_ALIVE` alive
   states), the **grid lower bound** :class:`~cbm_pomdp.solvers.grid_vi.GridVI` with the rest of the time,
   stopping as soon as the gap against the policy's cost meets ``rel_gap``.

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
from cbm_pomdp.solvers.pbvi import check_limits

__all__ = ["GRID_MAX_ALIVE", "POLICY_SHARE", "AutoMaintenance"]

#: The grid lower bound joins for at most this many alive states (the simplex's dimension plus one).
GRID_MAX_ALIVE = 5
#: Share of ``time_limit`` the policy solver gets when the grid joins (the rest goes to the grid).
POLICY_SHARE = 0.35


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
        share = POLICY_SHARE if grid else 1.0
        first = self._policy_solver(discounted, share * self.time_limit).solve(pomdp)
        runs = [("policy", first)]
        lower, upper = float(first.lower), float(first.upper)
        left = self.time_limit - (time.perf_counter() - t0)
        if grid and not _met(lower, upper, self.rel_gap) and left > 0.05 * self.time_limit:
            g = GridVI(rel_gap=self.rel_gap, time_limit=left, upper=upper, memory_bytes=self.memory_bytes,
                       progress=self.progress).solve(pomdp)
            runs.append(("lower", g))
            lower = max(lower, float(g.lower))
        seconds = time.perf_counter() - t0
        rel = (upper - lower) / max(abs(upper), abs(lower))
        met = rel <= self.rel_gap
        source = max(runs, key=lambda r: r[1].lower)[1].method
        if met:
            status, msg = Status.CONVERGED, f"relative gap {rel:.3g} <= {self.rel_gap:g} ({source} lower bound)"
        else:
            status = Status.TIME_LIMIT
            msg = f"time limit {self.time_limit:g} s reached with relative gap {rel:.3g} ({source} lower bound)"
        methods = [{"method": r.method, "role": role, "status": r.status.value, "lower": float(r.lower),
                    "upper": float(r.upper), "seconds": r.wall_time_s} for role, r in runs]
        extra = {**first.extra, "methods": methods, "lower_source": source, "policy_lower_bound": float(first.lower)}
        if len(runs) > 1:
            extra.update(grid_resolution=runs[1][1].extra.get("resolution"),
                         grid_points=runs[1][1].extra.get("grid_points"))
        return replace(first, status=status, message=msg, lower=lower, upper=upper, method="auto",
                       wall_time_s=seconds, extra=extra)

    def _policy_solver(self, discounted: bool, time_limit: float):
        if discounted:
            from cbm_pomdp.solvers.discounted import DiscountedSolver

            return DiscountedSolver(method="hsvi", rel_gap=self.rel_gap, time_limit=time_limit, seed=self.seed)
        from cbm_pomdp.solvers.pbvi import RenewalPBVI

        return RenewalPBVI(rel_gap=self.rel_gap, time_limit=time_limit, seed=self.seed)


def _met(lower: float, upper: float, rel_gap: float) -> bool:
    return math.isfinite(lower) and math.isfinite(upper) and upper - lower <= rel_gap * max(abs(upper), abs(lower))
