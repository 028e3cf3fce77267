"""The sweep's calls into the decision core, in one place (optimisers, POMDP solver, information bounds).

:func:`analysis.sweeps.grid.evaluate_point` only talks to these three functions, so the sweep's row
schema does not depend on the core's call signatures. Each goes through the decision layer's way in
(:func:`cbm_pomdp.evaluate`, :func:`cbm_pomdp.optimize`, :func:`cbm_pomdp.solve`) on the point's
:class:`~cbm_pomdp.case.MaintenanceCase`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cbm_pomdp import CBMProblem, MaintenanceCase, PosteriorBank, evaluate, optimize, solve

__all__ = ["information_bounds", "optimised", "pomdp"]


def _case(problem: CBMProblem, bank: PosteriorBank, observation: Any = None) -> MaintenanceCase:
    """The point's case: ``bank`` bound to ``problem`` (a no-op when it already is, as for every point of
    one sweep), and ``observation`` as the belief model's observation model when given."""
    return MaintenanceCase.from_problem(problem, bank, observation)


def optimised(
    problem: CBMProblem, bank: PosteriorBank, kind: str, tau_max: int, persistent: bool
) -> tuple[float, float]:
    """``(parameter, objective)`` of policy ``kind`` at its optimum (NaN parameter for CBR0): the exact
    cost rate, or for a discounted problem the expected discounted cost (the evaluation's ``value``)."""
    case = _case(problem, bank)
    if kind == "CBR0":
        row = evaluate(case, "cbr0", persistent=persistent).iloc[0]
        return math.nan, float(row["cost_rate"] if problem.discount is None else row["value"])
    res = optimize(case, kind.lower(), persistent=persistent, tau_max=tau_max)
    return float(res.value), float(res.evaluation.cost_rate if problem.discount is None else res.evaluation.value)


def information_bounds(problem: CBMProblem, bank: PosteriorBank, settings: Any, seed: np.random.SeedSequence):
    """``(g_oracle, g_no_diag)``: the full-information optimum, and inspections without diagnostics
    (the ``lp-mdp`` method's bracket; average cost only, so NaN for a discounted problem)."""
    if problem.discount is not None:
        return math.nan, math.nan
    res = solve(_case(problem, bank), "lp-mdp")
    return float(res.extra.get("full_information", res.value)), float(res.extra.get("inspection_only", math.nan))


def pomdp(problem: CBMProblem, bank: PosteriorBank, settings: Any, seed: np.random.SeedSequence,
          observation: Any = None):
    """The POMDP optimum (a :class:`~cbm_pomdp.results.SolveResult` with lower and upper bounds);
    ``observation`` is the observation model (default: estimated from ``bank``)."""
    return solve(_case(problem, bank, observation), "pbvi", rel_gap=settings.rel_gap,
                 time_limit=settings.time_limit,
                 seed=int(seed.generate_state(1, np.uint64)[0] >> np.uint64(1)))
