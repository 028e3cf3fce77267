"""The long-run average cost through renewals: Dinkelbach iterations over a stochastic shortest path.

Math
----
For a renewal process every stationary policy ``pi`` has cost rate ``g(pi) = ECC(pi) / ECL(pi)``
(expected cycle cost over expected cycle length; every step of a cycle counts, the replacement step
included). For a trial rate ``g`` let ``h_g = min_pi ECC(pi) - g ECL(pi)``: the optimal expected
cost to the next renewal when each step also costs ``-g`` (a stochastic shortest path: every policy
renews with probability 1, so gamma = 1). ``h_g`` is concave and decreasing in ``g``, with slope
``-ECL`` of the policy optimal at ``g``, and ``g*`` is its root.

* Dinkelbach: ``g_{k+1} = ECC(pi_k) / ECL(pi_k)`` of the policy (plan) optimal at ``g_k``. Each
  iterate is the rate of a realizable policy, hence an upper bound on ``g*``; the iteration converges
  superlinearly.
* Bounds from a bracket ``lo <= h_g <= hi`` at any ``g`` (:func:`rate_bounds`), with
  ``1 <= ECL <= ECL_max`` for every policy (``ECL_max``: run to failure, which no policy outlasts)::

      g* >= g + lo / ECL_max   if lo >= 0,     g* >= g + lo   otherwise
      g* <= g + hi / ECL_max   if hi <= 0,     g* <= g + hi   otherwise

Stopping rule of :func:`dinkelbach`: ``upper - lower <= gap * upper`` -> ``CONVERGED``; else
``TIME_LIMIT`` after ``time_limit`` seconds or ``MAX_ITER`` after ``max_iter`` rounds, returning the
bounds reached (never claiming convergence).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Protocol

from cbm_pomdp.results import Status

__all__ = ["DinkelbachResult", "RenewalSSP", "dinkelbach", "rate_bounds"]


def rate_bounds(g: float, lo: float, hi: float, ecl_max: float) -> tuple[float, float]:
    """Bounds ``(lower, upper)`` on ``g*`` from ``lo <= h_g <= hi`` (see the module docstring)."""
    lower = g + lo / ecl_max if lo >= 0 else g + lo
    upper = g + hi / ecl_max if hi <= 0 else g + hi
    return lower, upper


class RenewalSSP(Protocol):
    """The inner problem as :func:`dinkelbach` drives it."""

    def improve(self, g_upper: float, g_lower: float) -> None:
        """Do one round of work: tighten the plan side at ``g_upper``, the bound side at ``g_lower``."""

    def upper(self, g: float) -> tuple[float, float, float]:
        """``(hi, ECC, ECL)``: an upper bound on ``h_g`` and the cycle cost and length of the plan attaining it."""

    def lower(self, g: float) -> float:
        """A lower bound on ``h_g`` (``g`` as last passed to :meth:`improve` as ``g_lower``)."""

    def rate_floor(self) -> float:
        """A lower bound on ``g*`` that the inner problem certified on its own (``-inf`` if none)."""


@dataclass(frozen=True)
class DinkelbachResult:
    """Outcome of :func:`dinkelbach`: bounds on ``g*``, the best plan's ECC/ECL and the trace."""

    status: Status
    lower: float
    upper: float
    ecc: float
    ecl: float
    n_iter: int
    seconds: float
    history: tuple


def dinkelbach(inner: RenewalSSP, g0: float, ecl_max: float, gap: float = 1e-3, time_limit: float = 30.0,
               max_iter: int = 10_000, lower0: float = -math.inf, lb_offset: float = 0.5) -> DinkelbachResult:
    """Dinkelbach iterations with certified bounds.

    Parameters
    ----------
    inner:
        The renewal problem (:class:`RenewalSSP`).
    g0:
        Starting rate (e.g. the rate of a known policy: an upper bound).
    ecl_max:
        An upper bound on the expected cycle length of every policy.
    gap:
        Target relative gap ``(upper - lower) / upper``.
    lower0:
        A known lower bound on ``g*`` (e.g. the oracle's rate).
    lb_offset:
        The bound side works at ``max(lower, upper * (1 - lb_offset * gap))``, just below the
        current upper bound, where a positive lower bound on ``h`` certifies the gap, and at most at
        the estimated root ``g_lb + lo / ECL`` of the previous round's lower bound ``lo`` (minus
        ``lb_offset * gap * upper / 2``), so that long cycles, where ``g + lo`` is a weak bound for
        ``lo < 0``, still get ``g* >= g_lb + lo / ECL_max`` from a positive ``lo``.
    """
    t0 = time.perf_counter()
    U, L = math.inf, float(lower0)
    ecc = ecl = math.nan
    g = float(g0)
    hist = []
    status = Status.MAX_ITER
    it = 0
    root = math.inf  # estimated root of the lower-bound function (Newton step with the plan's ECL)
    for it in range(1, int(max_iter) + 1):
        g_lb = max(L, min(min(g, U) * (1.0 - lb_offset * gap), root - 0.5 * lb_offset * gap * abs(U)))
        inner.improve(g, g_lb)
        hi, c, ln = inner.upper(g)
        if ln > 0 and c / ln < U:
            U, ecc, ecl = c / ln, c, ln
        U = min(U, rate_bounds(g, -math.inf, hi, ecl_max)[1])
        lo = inner.lower(g_lb)
        L = max(L, rate_bounds(g_lb, lo, math.inf, ecl_max)[0], inner.rate_floor())
        # next time work just below where the lower bound would cross 0 (Newton step, slope ~ -ECL)
        root = g_lb + lo / ecl if (math.isfinite(lo) and math.isfinite(ecl) and ecl > 0) else math.inf
        hist.append({"iteration": it, "g": g, "g_lower_side": g_lb, "h_upper": hi, "h_lower": lo,
                     "lower": L, "upper": U, "seconds": time.perf_counter() - t0})
        g = U
        if U - L <= gap * abs(U):
            status = Status.CONVERGED
            break
        if time.perf_counter() - t0 > time_limit:
            status = Status.TIME_LIMIT
            break
    return DinkelbachResult(status, L, U, ecc, ecl, it, time.perf_counter() - t0, tuple(hist))
