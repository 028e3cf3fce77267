"""Solvers of a generic finite POMDP (:class:`~cbm_pomdp.finite.model.FinitePOMDP`, e.g. a ``.POMDP`` file).

Configurations whose ``solve(model)`` returns a :class:`~cbm_pomdp.results.SolveResult` at the start
belief, in the file's own sense (reward or cost), like :class:`~cbm_pomdp.finite.pbvi.PBVI`:

* :class:`FiniteMDPBound` (``lp-mdp``): the fully observed MDP's optimum, ``b0 . V_MDP``.
* :class:`FiniteGridBound` (``grid-lp``): the grid LP bound on the reachable beliefs
  (:func:`~cbm_pomdp.finite.grid_bound.discounted_grid_bound`).
* :class:`FiniteCombined` (``all``): PBVI (its alpha vectors: the bound on the reward side) against
  the grid LP (the other side), two independent methods, with the certified gap at the start belief.
* :class:`FiniteAuto` (``auto``): :mod:`cbm_pomdp.finite.auto` (HSVI, then PBVI if HSVI has
  not certified, with the tightest bounds of both), or with ``horizon`` the finite-horizon value
  (:func:`~cbm_pomdp.finite.finite_horizon.finite_horizon_value`, the route for ``discount: 1`` files).

``hsvi`` and ``sarsop`` are :class:`~cbm_pomdp.finite.hsvi.HSVI` and :class:`~cbm_pomdp.finite.hsvi.SARSOP`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solvers.limits import check_limits

if TYPE_CHECKING:  # the solvers' modules are imported when they solve: the command line starts fast
    from cbm_pomdp.finite.model import FinitePOMDP

__all__ = ["FiniteAuto", "FiniteCombined", "FiniteGridBound", "FiniteMDPBound"]


@dataclass(frozen=True)
class FiniteMDPBound:
    """The fully observed MDP's value at the start belief (an optimistic bound on the POMDP's)."""

    def solve(self, model: FinitePOMDP) -> SolveResult:
        from cbm_pomdp.finite.grid_bound import mdp_bound

        return mdp_bound(model)


@dataclass(frozen=True)
class FiniteGridBound:
    """The grid LP bound (``resolution``: an optional Freudenthal grid added to the reachable beliefs)."""

    resolution: int | None = None
    time_limit: float = 60.0
    max_points: int | None = None          # None: grid_bound.DEFAULT_MAX_POINTS

    def __post_init__(self) -> None:
        check_limits(time_limit=self.time_limit)

    def solve(self, model: FinitePOMDP) -> SolveResult:
        from cbm_pomdp.finite.grid_bound import DEFAULT_MAX_POINTS, discounted_grid_bound

        return discounted_grid_bound(model, max_points=self.max_points or DEFAULT_MAX_POINTS,
                                     resolution=self.resolution, time_limit=self.time_limit)


@dataclass(frozen=True)
class FiniteCombined:
    """PBVI against the grid LP: a gap certified by two methods (module docstring)."""

    abs_gap: float = 1e-3
    time_limit: float = 60.0
    seed: int = 0
    resolution: int | None = None
    max_points: int | None = None          # None: grid_bound.DEFAULT_MAX_POINTS

    def __post_init__(self) -> None:
        check_limits(abs_gap=self.abs_gap, time_limit=self.time_limit)

    def solve(self, model: FinitePOMDP) -> SolveResult:
        from cbm_pomdp.finite.pbvi import PBVI
        from cbm_pomdp.solvers.combined import certified_status

        t0 = time.perf_counter()
        grid = FiniteGridBound(self.resolution, self.time_limit, self.max_points).solve(model)
        if not grid.success:
            return grid
        pb = PBVI(abs_gap=self.abs_gap, time_limit=self.time_limit, seed=self.seed).solve(model)
        rows = [{"method": r.method, "status": r.status.value, "lower_bound": r.lower, "upper_bound": r.upper,
                 "resolution": r.extra.get("resolution"), "n_points": r.extra.get("n_points"),
                 "seconds": r.wall_time_s} for r in (pb, grid)]
        if model.values == "reward":
            lower, upper = pb.lower, min(grid.upper, pb.upper)  # PBVI's alpha vectors vs the grid LP
        else:
            lower, upper = max(grid.lower, pb.lower), pb.upper
        extra = {"methods": rows, "pbvi_lower_bound": pb.lower, "pbvi_upper_bound": pb.upper,
                 "n_alpha": pb.extra.get("n_alpha"), "n_points": grid.extra.get("n_points"),
                 "resolution": self.resolution, "discount": model.discount, "values": model.values}
        if lower > upper + 1e-9 * max(1.0, abs(upper)):
            return SolveResult(Status.ERROR, f"inconsistent bounds: lower {lower:.9g} > upper {upper:.9g}", None,
                               math.nan, lower, upper, "all", wall_time_s=time.perf_counter() - t0, extra=extra)
        rel = (upper - lower) / max(abs(upper), abs(lower), 1e-300)
        msg = f"certified gap {upper - lower:.4g} ({100 * rel:.3g} %) at the start belief: pbvi vs grid LP"
        status, msg = certified_status(upper - lower <= self.abs_gap, pb, msg, f"{self.abs_gap:g}")
        return SolveResult(status, msg, pb.policy, pb.value, lower, upper, "all", pb.n_iter, time.perf_counter() - t0,
                           extra=extra)


@dataclass(frozen=True)
class FiniteAuto:
    """The fastest method that certifies (:mod:`cbm_pomdp.finite.auto`; its docstring has the rule).

    ``horizon`` (decisions) gives the finite-horizon value instead, for any discount (1 included).
    """

    abs_gap: float | None = None
    rel_gap: float | None = 1e-3
    time_limit: float = 60.0
    horizon: int | None = None
    seed: int = 0
    progress: bool = False

    def __post_init__(self) -> None:
        check_limits(abs_gap=self.abs_gap, rel_gap=self.rel_gap, time_limit=self.time_limit)

    def solve(self, model: FinitePOMDP) -> SolveResult:
        from cbm_pomdp.finite.auto import _solve_auto

        return _solve_auto(model, abs_gap=self.abs_gap, rel_gap=self.rel_gap, time_limit=self.time_limit,
                          horizon=self.horizon, seed=self.seed, progress=self.progress)
