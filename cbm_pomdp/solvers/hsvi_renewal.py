"""HSVI2 and SARSOP exploration for the average-cost maintenance POMDP (``--solver hsvi`` / ``sarsop``).

:class:`RenewalHSVI` and :class:`RenewalSARSOP` solve the same problem as
:class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI` -- the long-run average cost ``g*`` of a
:class:`~cbm_pomdp.observe.belief.MaintenancePOMDP`, by Dinkelbach iterations
(:mod:`cbm_pomdp.solvers.dinkelbach`) over the renewal stochastic shortest path of
:mod:`cbm_pomdp.solvers.renewal_bounds` -- with the same bounds (plan vectors with separate cost and
length above, sawtooth + fast informed bound + hull bound below), the same sweeps, prune and hull
builds, and the same result. Only the exploration differs: which beliefs are backed up.

Math (units: cost per step for rates, cost for values; gamma = 1, each step costs ``-g``)
------------------------------------------------------------------------------------------
Every Dinkelbach round (plans at the trial rate ``g``, the lower bound at ``g_lb``,
:func:`~cbm_pomdp.solvers.dinkelbach.dinkelbach`) runs trials from ``e_new``, from the first round on
(RenewalPBVI starts its trials only once the rate has settled, and without the excess term).
A trial is :meth:`~cbm_pomdp.solvers.renewal_bounds.CBMBounds.trial` with ``excess=True``:

* both bounds at the lower bound's rate ``g_lb`` (the plans re-valued there exactly): that is the
  rate at which Dinkelbach certifies (``g* >= g_lb + lo / ECL_max`` needs ``LB_{g_lb}(h) >= 0``); a gap
  of ``UB`` at ``g`` against ``LB`` at ``g_lb`` vanishes while the certificate is still missing;
* precision ``eps = max(target, kappa * (UB - LB)(h))``, the current gap of the renewal value
  ``h = C(e_new)`` (``UB``: the renewal plan, ``LB``: one backup of the lower bound at ``e_new``),
  ``target = rel_gap / 10`` (as RenewalPBVI's sweeps);
* at a belief ``b`` the action greedy for the lower bound (optimistic for a cost); if it is PM, or IN
  under perfect inspection, the cycle ends there; IN under imperfect inspection goes on from the
  clean-report belief ``b (1 - det) / P(clean | b)``;
* after continuing, the symbol with the largest weighted excess gap
  ``P(o, not F | b) ((UB - LB)(b'_o) - eps)`` (no ``gamma^-t`` factor: gamma = 1) among the successors
  that are not (within ``belief_resolution``) a point of this trial already; the trial stops when none
  is positive (every new successor's gap is at most ``eps``), at a clean belief it has visited, or
  after three expected lifetimes. (A loop of clean inspections keeps the largest gap and would take
  every trial, while the gap it carries lies in its other branches: with trials alone and no loop rule
  the competing-modes test problem with imperfect inspection stalls on a few beliefs; docs/pomdp-solver.md
  has the measurements.)
* the visited beliefs join the point set and get one backup of both bounds each, deepest first.

A round runs up to :attr:`RenewalHSVI.trials` trials, within as much time as the previous round's sweeps,
prune and hull build took (at least 0.05 s), then CBMRenewal's sweeps, prune and hull build. It also
keeps RenewalPBVI's simulated cycles (:meth:`~cbm_pomdp.solvers.renewal_bounds.CBMRenewal.expand_cycles`):
with trials alone the wear chains of ``benchmarks/bench_general_pomdp.py`` stall far above RenewalPBVI's
gap (trials run through the same points again and again; docs/pomdp-solver.md). At
gamma = 1 a trial that ends at its depth cap leaves its deepest gap open, and no ``gamma^t`` lets
the gaps far from ``e_new`` matter less.

SARSOP (``sampling="sarsop"``; Kurniawati, Hsu and Lee 2008) cuts a trial where a belief is unlikely to
lift the bound at the root (:class:`SarsopCut`). A trial carries two targets down the path, the
cost-sense mirror of :mod:`cbm_pomdp.finite.hsvi`: at ``e_new`` ``U_t = UB(h)`` (the value the plans'
bound must beat) and ``L_t = U_t - eps``; at a continue step with ``q = min(UB(b), -g + b . step +
sum_o p_o UB(b'_o))`` they become ``U' = min(U_t, q)``, ``L' = min(L_t, q - eps)`` and, at successor
``o`` (probability ``p_o``), ``U_o = (U' + g - b . step - sum_{o' != o} p_o' UB(b'_o')) / p_o`` (``L_o``
the same with ``LB``); an inspection maps them to the clean belief by subtracting ``c_i + b . (det cp)``
and dividing by ``P(clean | b)``. The trial stops at ``b'`` when the predicted value ``V^(b') >= U_o``
and ``LB(b') >= min(L_o, UB(b') - eps)``. ``V^`` is SARSOP's binning predictor: the mean value of the
plans backed up at beliefs of the same bin (cells of the initial plan bound and of the belief entropy,
10 each), kept as mean cost and mean length so it is re-valued at any rate, clipped to ``[LB, UB]``;
no cut while the bin has fewer than 2 entries. (The finite version's "lower bound" is the pessimistic
one; for a cost that is the plan bound.) A trial that follows one run with the cut which left the root's
gap where it was runs without the cut (else the same cut may repeat for ever: with trials alone nearly
every trial of the competing-modes problem was cut, and its gap closed only slowly).

Stopping rules and bounds
-------------------------
Those of :func:`~cbm_pomdp.solvers.dinkelbach.dinkelbach`: ``CONVERGED`` when ``(upper - lower) / upper
<= rel_gap``, else ``TIME_LIMIT`` / ``MAX_ITER`` with the bounds reached. The exploration changes no
bound's validity: every backup of either bound stays a bound (the renewal problem's Bellman operator is
monotone at gamma = 1), and ``value = upper`` is the rate ``ECC / ECL`` of the returned policy's renewal
plan.

Which solver ``auto`` keeps for the maintenance kind (:data:`~cbm_pomdp.solvers.registry.METHODS`) is
chosen by measurement (``benchmarks/bench_general_pomdp.py``; the figures are in docs/pomdp-solver.md):
RenewalPBVI, since with the hull bound built from the second round
(:mod:`cbm_pomdp.solvers.renewal_bounds`) its lower bound closes from the points of the simulated cycles,
and the trials' time is better spent on the hull builds.

Why it is written here
----------------------
No library offers HSVI or SARSOP for an average-cost (renewal, gamma = 1) POMDP with an inspection
inside the step: the Python packages (pomdp-py, pomdp-toolkit) and the C++ references (zmdp, APPL
SARSOP) solve discounted flat models with rewards, and the finite versions here
(:mod:`cbm_pomdp.finite.hsvi`) work on a flat model with a discount. This module reuses the renewal
machinery of :mod:`cbm_pomdp.solvers.renewal_bounds` and adds only the exploration.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.renewal_bounds import CBMBounds, CBMRenewal

__all__ = ["CBMHSVI", "RenewalHSVI", "RenewalSARSOP", "SarsopCut"]

SAMPLINGS = ("hsvi", "sarsop")
#: cells per axis of SARSOP's binning predictor (initial plan bound x entropy)
N_BINS = 10


class SarsopCut:
    """SARSOP's early stop of a trial (module docstring): targets carried down the path and a binning
    predictor of the value at a belief; follows :class:`~cbm_pomdp.solvers.renewal_bounds.TrialCut`."""

    def __init__(self) -> None:
        self.bins: dict[tuple[int, int], list[float]] = {}
        self._c0: np.ndarray | None = None
        self.cuts = 0
        self.upper_t = self.lower_t = math.inf
        self.eps = 0.0

    def _bin(self, b: np.ndarray) -> tuple[int, int]:
        v = float((self._c0 @ b).min())
        nz = b[b > 0]
        h = float(-(nz * np.log(nz)).sum())
        return int((v - self._cmin) / self._cw), int(h / self._hw)

    def predict(self, b: np.ndarray, g: float) -> float | None:
        """The bin's mean plan value at rate ``g`` (``None`` with fewer than 2 entries)."""
        c, ln, n = self.bins.get(self._bin(b), (0.0, 0.0, 0))
        return (c - g * ln) / n if n > 1 else None

    def start(self, bounds: CBMBounds, g: float, eps: float) -> None:
        if self._c0 is None:  # the initial plan bound at the first rate fixes the bins' first axis
            self._c0 = bounds.cost - g * bounds.length
            corner = (self._c0 @ np.eye(bounds.m)).min(axis=0)
            self._cmin = float(corner.min())
            self._cw = max(float(corner.max()) - self._cmin, 1e-12) / N_BINS
            self._hw = max(math.log(bounds.m), 1e-12) / N_BINS
        c, ln = bounds.h_plan
        self.upper_t = c - g * ln
        self.lower_t = self.upper_t - eps
        self.eps = eps

    def descend(self, bounds: CBMBounds, b: np.ndarray, S: np.ndarray, p: np.ndarray, ub: np.ndarray,
                lb: np.ndarray, o: int, g: float) -> bool:
        r = float(b @ bounds.step)
        q = -g + r + float(p @ ub)
        if b is not bounds.e0:  # the plans' bound at b (at e_new the renewal value is the continue value)
            q = min(q, float(bounds.ub_values(b[None, :], g)[0][0]))
        up, lo = min(self.upper_t, q), min(self.lower_t, q - self.eps)
        self.upper_t = (up + g - r - (float(p @ ub) - p[o] * ub[o])) / p[o]
        self.lower_t = (lo + bounds.g_lb - r - (float(p @ lb) - p[o] * lb[o])) / p[o]
        pred = self.predict(S[o], g)
        if pred is None or lb[o] < min(self.lower_t, ub[o] - self.eps):
            return False
        if min(max(pred, lb[o]), ub[o]) >= self.upper_t:
            self.cuts += 1
            return True
        return False

    def inspect(self, bounds: CBMBounds, b: np.ndarray, p_clean: float) -> None:
        base = bounds.c_i + float(b @ (bounds.det * bounds.cp))
        self.upper_t = (self.upper_t - base) / p_clean
        self.lower_t = (self.lower_t - base) / p_clean

    def record(self, bounds: CBMBounds, b: np.ndarray, cost: np.ndarray, length: np.ndarray) -> None:
        cell = self.bins.setdefault(self._bin(b), [0.0, 0.0, 0])
        cell[0] += float(b @ cost)
        cell[1] += float(b @ length)
        cell[2] += 1


class CBMHSVI(CBMRenewal):
    """:class:`~cbm_pomdp.solvers.renewal_bounds.CBMRenewal` whose rounds explore by gap-driven trials from
    ``e_new`` (from the first round, with or without the hull bound; module docstring), after CBMRenewal's
    simulated cycles unless ``cycles=False``; the sweeps, the prune and the hull builds are CBMRenewal's."""

    def __init__(self, bounds: CBMBounds, seed: int = 0, target: float = 1e-3, kappa: float = 0.5,
                 trials: int = 50, cut: SarsopCut | None = None, cycles: bool = True, **kw: Any) -> None:
        super().__init__(bounds, seed=seed, target=target, trials=trials, **kw)
        self.kappa = float(kappa)
        self.cut = cut
        #: also add the beliefs of simulated cycles (RenewalPBVI's expansion) every round
        self.cycles = bool(cycles)
        #: trials of a round stop after the time the last round's sweeps and hull build took (at least
        #: ``min_trial_s`` seconds): trials add beliefs, the sweeps and the hull carry their values over
        self.min_trial_s = 0.05
        self._rest_s = 0.0
        self._trial_end = 0.0
        #: trials run and beliefs they backed up
        self.n_trials = 0
        self.n_trial_backups = 0

    def explore(self, g_upper: float, settled: bool, hull_on: bool) -> None:
        """Up to :attr:`trials` trials at the lower bound's rate ``g_lb`` (module docstring)."""
        b = self.b
        if self.cycles:
            self.expand_cycles(g_upper)
        g = b.g_lb
        last, cut = np.inf, self.cut
        t0 = time.perf_counter()
        stop = min(self.deadline, t0 + max(self.min_trial_s, self._rest_s))
        for _ in range(self.trials):
            c, ln = b.h_plan
            gap = c - g * ln - float(b.lb_backup(b.e0[None, :])[1][0])
            if gap <= self.target:
                break
            # SARSOP's cut, unless the last trial it cut left the root's gap as it was (a stall)
            cut = None if cut is not None and gap >= last else self.cut
            last = gap
            n = b.trial(g, max(self.target, self.kappa * gap), max_depth=self.trial_depth, excess=True, cut=cut,
                        revisit=True)
            self.n_trials += 1
            self.n_trial_backups += n
            if n == 0:
                break
            b.prune(g_upper)
            if time.perf_counter() > stop:
                break
        self._trial_end = time.perf_counter()

    def improve(self, g_upper: float, g_lower: float) -> None:
        super().improve(g_upper, g_lower)
        # the next round's trials get as much time as this round's sweeps, prune and hull build took
        self._rest_s = time.perf_counter() - self._trial_end


@dataclass(frozen=True)
class RenewalHSVI(RenewalPBVI):
    """Dinkelbach over the renewal bounds, explored by HSVI2 trials (configuration; module docstring).

    Parameters
    ----------
    rel_gap, time_limit, seed, belief_resolution, max_iter : as for
        :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI`.
    sampling : ``"hsvi"`` (gap-driven trials) or ``"sarsop"`` (trials cut by SARSOP's targets).
    kappa : trial precision ``eps = max(rel_gap / 10, kappa * current gap of h)``, in (0, 1].
    trials : trials per Dinkelbach round (at most).
    """

    sampling: str = "hsvi"
    kappa: float = 0.5
    trials: int = 50

    @property
    def method(self) -> str:  # type: ignore[override]
        """The result's ``method``: the sampling (``"hsvi"`` or ``"sarsop"``)."""
        return self.sampling

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sampling not in SAMPLINGS:
            raise InputError("sampling", self.sampling, f"must be one of {', '.join(SAMPLINGS)}")
        if not (isinstance(self.kappa, (int, float)) and 0 < self.kappa <= 1):
            raise InputError("kappa", self.kappa, "must be a number in (0, 1]")
        if not (isinstance(self.trials, int) and self.trials >= 1):
            raise InputError("trials", self.trials, "must be an integer >= 1")

    def _inner(self, bounds: CBMBounds, seed: int, target: float) -> CBMHSVI:
        cut = SarsopCut() if self.sampling == "sarsop" else None
        return CBMHSVI(bounds, seed=seed, target=target, kappa=self.kappa, trials=self.trials, cut=cut)

    def _extra(self, inner: CBMRenewal) -> dict[str, Any]:
        assert isinstance(inner, CBMHSVI)
        return {"sampling": self.sampling, "n_trials": inner.n_trials, "n_trial_backups": inner.n_trial_backups,
                "sarsop_cuts": inner.cut.cuts if inner.cut is not None else 0}


@dataclass(frozen=True)
class RenewalSARSOP(RenewalHSVI):
    """:class:`RenewalHSVI` with SARSOP's sampling (``sampling="sarsop"``); same parameters and result."""

    sampling: str = "sarsop"
