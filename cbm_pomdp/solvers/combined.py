"""Two independent methods, one certified gap: the point-based upper bound against the grid LP's lower bound.

:class:`CombinedBounds` (method ``all``) solves the CBM POMDP with :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI`
(its policy's exact renewal cost rate is a realizable upper bound) and
:class:`~cbm_pomdp.solvers.grid_lp.GridLP` (a certificate from a different method), and reports the
tightest bounds it has on both sides: the lower bound is ``max(grid LP, PBVI's own lower bound)``.
``status`` is ``OPTIMAL`` only when the relative gap asked for is met; otherwise the PBVI status when
it stopped at a limit, or ``MAX_ITER`` (bounds still valid, never claiming optimality).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.grid_lp import DEFAULT_RESOLUTION, GridLP, method_row
from cbm_pomdp.solvers.pbvi import RenewalPBVI, check_limits

__all__ = ["CombinedBounds", "certified_status"]


def certified_status(met: bool, pb: SolveResult, msg: str, asked: str) -> tuple[Status, str]:
    """Status and message of a two-method certificate: ``OPTIMAL`` only when the gap ``asked`` is ``met``;
    otherwise the point-based solver's limit status (or ``MAX_ITER`` if it converged on its own bounds)."""
    if met:
        return Status.OPTIMAL, msg
    msg += f"; the gap asked for ({asked}) is not met"
    if not pb.success:
        return pb.status, msg + f": pbvi stopped: {pb.message}"
    return Status.MAX_ITER, msg


@dataclass(frozen=True)
class CombinedBounds:
    """Point-based upper bound vs grid lower bound (configuration only; module docstring).

    Parameters
    ----------
    rel_gap, time_limit, seed : as for :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI`.
    resolution, memory_bytes : as for :class:`~cbm_pomdp.solvers.grid_lp.GridLP`.
    """

    rel_gap: float = 1e-3
    time_limit: float = 60.0
    seed: Any = 0
    resolution: int = DEFAULT_RESOLUTION
    memory_bytes: int | None = None

    def __post_init__(self) -> None:
        check_limits(rel_gap=self.rel_gap, time_limit=self.time_limit)
        GridLP(self.resolution, self.memory_bytes)  # validates the resolution

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        t0 = time.perf_counter()
        grid = GridLP(self.resolution, self.memory_bytes).solve(pomdp)
        if not grid.success:
            return grid
        pb = RenewalPBVI(self.rel_gap, self.time_limit, self.seed).solve(pomdp)
        rows = [method_row(pb, "upper"), method_row(grid, "lower")]
        lower, upper = max(float(grid.lower), float(pb.lower)), float(pb.upper)
        extra = {"methods": rows, "resolution": grid.extra.get("resolution"), "pbvi_lower_bound": pb.lower,
                 "grid_lp_lower_bound": grid.lower, "grid_lp_value": grid.value, "cost_rate": upper,
                 "n_alpha": pb.extra.get("n_alpha"), "n_beliefs": pb.extra.get("n_beliefs"),
                 "grid_points": grid.extra.get("grid_points"), "n_obs": pomdp.n_obs}
        if not grid.lower <= upper + 1e-9 * max(1.0, abs(upper)):
            return SolveResult(Status.ERROR, f"inconsistent bounds: grid lower {grid.lower:.9g} > point-based upper "
                               f"{upper:.9g}", None, math.nan, lower, upper, "all",
                               wall_time_s=time.perf_counter() - t0, extra=extra)
        rel = (upper - lower) / max(abs(upper), abs(lower))
        source = "grid LP" if grid.lower >= pb.lower else "point-based"
        msg = (f"certified gap {100 * rel:.3g} % (point-based upper bound vs the {source} lower bound; grid "
               f"resolution {grid.extra.get('resolution')})")
        status, msg = certified_status(rel <= self.rel_gap, pb, msg, f"{100 * self.rel_gap:.3g} %")
        return SolveResult(status, msg, pb.policy, upper, lower, upper, "all", pb.n_iter, time.perf_counter() - t0,
                           extra=extra)
