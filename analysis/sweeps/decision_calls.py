"""The sweep's calls into the decision core, in one place (optimisers, POMDP solver, information bounds).

:func:`analysis.sweeps.grid.evaluate_point` only talks to these three functions, so the sweep's row
schema does not depend on the core's call signatures.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cbm_pomdp.evaluation import exact
from cbm_pomdp.evaluation.optimize import optimize
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.policies import heuristics as policies
from cbm_pomdp.solvers.info_bounds import full_information, inspection_only
from cbm_pomdp.solvers.pbvi import RenewalPBVI

__all__ = ["information_bounds", "optimised", "pomdp"]


def optimised(
    problem: CBMProblem, bank: PosteriorBank, kind: str, tau_max: int, persistent: bool
) -> tuple[float, float]:
    """``(parameter, objective)`` of policy ``kind`` at its optimum (NaN parameter for CBR0): the exact
    cost rate, or for a discounted problem the expected discounted cost (the evaluation's ``value``)."""

    if kind == "CBR0":
        return math.nan, _objective(problem, exact.evaluate_exact(problem, policies.CBR0(), bank, persistent))

    res = optimize(problem, kind.lower(), bank, persistent=persistent, tau_max=tau_max)
    return float(res.value), _objective(problem, res.evaluation)


def _objective(problem: CBMProblem, evaluation: Any) -> float:
    return float(evaluation.cost_rate if problem.discount is None else evaluation.value)


def information_bounds(problem: CBMProblem, bank: PosteriorBank, settings: Any, seed: np.random.SeedSequence):
    """``(g_oracle, g_no_diag)``: the full-information optimum, and inspections without diagnostics."""

    return float(full_information(problem).value), float(inspection_only(problem).value)


def pomdp(problem: CBMProblem, bank: PosteriorBank, settings: Any, seed: np.random.SeedSequence,
          observation: Any = None):
    """The POMDP optimum (a :class:`~cbm_pomdp.results.SolveResult` with lower and upper bounds);
    ``observation`` is the observation model (default: estimated from ``bank``)."""

    solver = RenewalPBVI(rel_gap=settings.rel_gap, time_limit=settings.time_limit,
                         seed=int(seed.generate_state(1, np.uint64)[0] >> np.uint64(1)))
    model = MaintenancePOMDP.from_bank(problem, bank) if observation is None else MaintenancePOMDP(problem, observation)
    return solver.solve(model)

