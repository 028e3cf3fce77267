"""The ``auto`` method of a finite POMDP: it picks the method and certifies when it can.

:class:`~cbm_pomdp.solvers.finite_methods.FiniteAuto` (``cbm_pomdp.solve(model, "auto")``) runs it.

The rule (measured on the benchmark suite, ``benchmarks/bench_pomdp_suite.py``):

1. ``horizon`` given: the finite-horizon value (:func:`cbm_pomdp.finite.finite_horizon.finite_horizon_value`,
   exact belief tree when it fits, else point-based bounds), whatever the discount.
2. ``discount == 1`` without a horizon: :class:`cbm_common.InputError` on ``discount`` saying why the infinite
   horizon is ill-posed for this model (:func:`~cbm_pomdp.finite.finite_horizon.undiscounted_message`).
3. Otherwise the heuristic search (:class:`cbm_pomdp.finite.hsvi.HSVI`) first, with half of ``time_limit``:
   on the suite it certifies the five smallest problems 1.6-14 times faster than point-based value
   iteration, 4x5x2 about as fast, and RockSample[4,4] in seconds (PBVI: a 0.3-2 % gap after 60 s).
   If it has not certified, PBVI
   (:class:`cbm_pomdp.finite.pbvi.PBVI`, whose synchronous sweeps over a random-walk belief set do better
   where the reachable beliefs are many and alike: noisy sensors, maintenance chains) gets the rest. Both
   bounds are valid, so the result reports the tightest of each (the larger lower and the smaller upper
   bound at b0) and is ``CONVERGED`` when that combined gap meets the target; the policy is the one whose
   own value at b0 is best.
"""

from __future__ import annotations

import dataclasses
import math
import time

from cbm_common import InputError
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.results import SolveResult, Status

__all__: list[str] = []  # run through the registry: cbm_pomdp.solve(model, "auto")


def _solve_auto(model: FinitePOMDP, abs_gap: float | None = None, rel_gap: float | None = 1e-3,
               time_limit: float = 60.0, horizon: int | None = None, seed: int = 0,
               progress: bool = False) -> SolveResult:
    """Solve ``model`` by the rule of the module docstring.

    Parameters
    ----------
    model : FinitePOMDP
    abs_gap, rel_gap : stopping targets at b0 (as in :class:`~cbm_pomdp.finite.hsvi.HSVI`); ignored with
        ``horizon``.
    time_limit : seconds for the whole call.
    horizon : number of decisions for a finite-horizon value (needed when ``model.discount == 1``).
    seed, progress : passed to the solvers.

    Returns
    -------
    SolveResult
        In the file's sense. ``method`` is ``"hsvi"``, ``"hsvi+pbvi"`` or ``"finite-horizon-tree"``/``-point``;
        ``extra["methods"]`` lists ``{"method", "status", "lower", "upper", "seconds"}`` per solver run.
    """
    from cbm_pomdp.finite.finite_horizon import finite_horizon_value, undiscounted_message
    from cbm_pomdp.finite.hsvi import HSVI
    from cbm_pomdp.finite.pbvi import PBVI

    if not (time_limit > 0):
        raise InputError("time_limit", time_limit, "must be > 0 seconds")
    if horizon is not None:
        return finite_horizon_value(model, horizon, time_limit=time_limit, seed=seed)
    if model.discount >= 1.0:
        raise InputError("discount", model.discount, undiscounted_message(model))
    t0 = time.perf_counter()
    first = HSVI(abs_gap=abs_gap, rel_gap=rel_gap, time_limit=0.5 * time_limit, seed=seed,
                 progress=progress).solve(model)
    runs = [first]
    if first.status != Status.CONVERGED:
        left = time_limit - (time.perf_counter() - t0)
        if left > 0.05 * time_limit:
            target = _target(abs_gap, rel_gap, first.lower, first.upper)
            runs.append(PBVI(abs_gap=target, time_limit=left, seed=seed, progress=progress).solve(model))
    return _combine(model, runs, abs_gap, rel_gap, time.perf_counter() - t0)


def _target(abs_gap, rel_gap, lo: float, up: float) -> float:
    """The absolute gap both criteria allow at bounds (lo, up); the relative one on the smaller magnitude."""
    t = -math.inf
    if abs_gap is not None:
        t = max(t, abs_gap)
    if rel_gap is not None:
        t = max(t, rel_gap * min(abs(lo), abs(up)))
    return max(t, 0.0)


def _combine(model: FinitePOMDP, runs: list[SolveResult], abs_gap, rel_gap, seconds: float) -> SolveResult:
    lo = max(r.lower for r in runs)
    up = min(r.upper for r in runs)
    t = -math.inf
    if abs_gap is not None:
        t = max(t, abs_gap)
    if rel_gap is not None:
        t = max(t, rel_gap * max(abs(lo), abs(up)))
    # the best policy: the largest own value at b0 (in the maximisation sense)
    best = max(runs, key=lambda r: model.sign * r.value)
    status = Status.CONVERGED if up - lo <= t else (
        Status.TIME_LIMIT if any(r.status == Status.TIME_LIMIT for r in runs) else runs[-1].status)
    msg = (f"gap {up - lo:.3g} <= {t:.3g} at the start belief" if status == Status.CONVERGED
           else f"not certified: gap {up - lo:.3g} > {t:.3g} after {seconds:.3g} s")
    methods = [{"method": r.method, "status": r.status.value, "lower": r.lower, "upper": r.upper,
                "seconds": r.wall_time_s} for r in runs]
    return dataclasses.replace(best, status=status, message=msg, lower=lo, upper=up,
                               method="+".join(r.method for r in runs), wall_time_s=seconds,
                               extra={**best.extra, "methods": methods, "abs_gap_target": float(t)})
