"""Result types shared by every solver and evaluator.

* :class:`Status`: how a computation ended, in three groups (as cvxpy groups its statuses):
  ``SOLUTION_PRESENT`` (``OPTIMAL``, ``CONVERGED``: certified values), ``LIMIT_REACHED``
  (``MAX_ITER``, ``TIME_LIMIT``: valid bounds so far, never claiming convergence) and ``FAILED``
  (``INACCURATE``, ``INFEASIBLE``, ``ERROR``: no usable result). ``INACCURATE`` warns with
  :class:`CBMWarning`; a backend failure raises :class:`SolverError`.
* :class:`SolveResult`: the frozen result of any ``solve`` call (same fields for every method).
* :class:`Estimate`: a Monte Carlo mean with its confidence half-width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

__all__ = [
    "FAILED",
    "LIMIT_REACHED",
    "SOLUTION_PRESENT",
    "CBMWarning",
    "Estimate",
    "SolveResult",
    "SolverError",
    "Status",
]


class Status(str, Enum):
    """How a solve ended."""

    OPTIMAL = "optimal"
    CONVERGED = "converged"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    ERROR = "error"


#: Statuses whose values are certified.
SOLUTION_PRESENT = frozenset({Status.OPTIMAL, Status.CONVERGED})
#: Statuses of a computation stopped at a limit: its bounds hold, its gap is not closed.
LIMIT_REACHED = frozenset({Status.MAX_ITER, Status.TIME_LIMIT})
#: Statuses without a usable result.
FAILED = frozenset({Status.INACCURATE, Status.INFEASIBLE, Status.ERROR})


class CBMWarning(UserWarning):
    """Warnings of cbm-pomdp (inaccurate solves, small samples, ...)."""


class SolverError(RuntimeError):
    """A numerical backend failed (not a status: there is no usable result at all)."""


@dataclass(frozen=True)
class Estimate:
    """A Monte Carlo estimate ``mean +- half_width`` at confidence ``level`` from ``n`` samples."""

    mean: float
    half_width: float
    level: float = 0.95
    n: int = 0

    @property
    def lo(self) -> float:
        return self.mean - self.half_width

    @property
    def hi(self) -> float:
        return self.mean + self.half_width

    def contains(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "half_width": self.half_width, "level": self.level, "n": self.n}


@dataclass(frozen=True)
class SolveResult:
    """The result of a solver.

    ``value`` is the solver's best estimate of the objective (for the CBM problem: the long-run
    cost rate per step); ``lower``/``upper`` bracket the optimum when the method provides bounds
    (``nan`` otherwise). ``policy`` is the policy object the solver produced (or ``None``).
    """

    status: Status
    message: str
    policy: Any
    value: float
    lower: float = math.nan
    upper: float = math.nan
    method: str = ""
    n_iter: int = 0
    wall_time_s: float = 0.0
    history: tuple = ()
    extra: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status in SOLUTION_PRESENT

    @property
    def failed(self) -> bool:
        """No usable result (:data:`FAILED`)."""
        return self.status in FAILED

    @property
    def abs_gap(self) -> float:
        """``upper - lower`` (``nan`` unless both bounds are finite)."""
        if not (math.isfinite(self.upper) and math.isfinite(self.lower)):
            return math.nan
        return self.upper - self.lower

    @property
    def rel_gap(self) -> float:
        """``(upper - lower) / max(|upper|, |lower|)``; ``nan`` without two finite bounds, 0 when both are 0."""
        gap = self.abs_gap
        if math.isnan(gap):
            return math.nan
        scale = max(abs(self.upper), abs(self.lower))
        return gap / scale if scale > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status.value,
            "success": self.success,
            "message": self.message,
            "method": self.method,
            "value": self.value,
            "lower_bound": self.lower,
            "upper_bound": self.upper,
            "abs_gap": self.abs_gap,
            "rel_gap": self.rel_gap,
            "iterations": self.n_iter,
            "seconds": self.wall_time_s,
            **{k: v for k, v in self.extra.items() if _plain(v)},
        }


def _plain(v: Any) -> bool:
    return isinstance(v, (int, float, str, bool, list, tuple, dict)) or v is None
