"""``solve_cbm``: the CBM problem's optimal average cost, dispatched by method name.

:data:`METHODS` maps a method name to ``fn(problem, bank, *, gap, time_limit, resolution, persistent,
seed, **options) -> SolveResult``; modules add theirs with :func:`register_method` (the LP bounds
register ``"lp-mdp"``, ``"grid-lp"`` and ``"all"``). This module registers ``"pbvi"``: Dinkelbach over
the renewal SSP with point-based bounds (:func:`solve_pbvi`).

The ``pbvi`` result: ``value`` = the upper bound (the cost rate of the returned policy's renewal plan,
a realizable policy), ``lower``/``upper`` certified bounds on the POMDP optimum ``g*``, ``status``
``CONVERGED`` when ``(upper - lower) / upper <= gap`` (a **relative** gap), else ``TIME_LIMIT`` /
``MAX_ITER`` with the bounds reached. ``policy`` is a :class:`~cbm_pomdp.policies.belief_policy.POMDPPolicy`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.observe.belief import BeliefDynamics
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.results import SolveResult, Status
from cbm_pomdp.solve.dinkelbach import dinkelbach
from cbm_pomdp.solve.renewal_bounds import CBMBounds, CBMRenewal

__all__ = ["METHODS", "register_method", "solve_cbm", "solve_pbvi"]

SolveFn = Callable[..., SolveResult]
METHODS: dict[str, SolveFn] = {}


def register_method(name: str, fn: SolveFn) -> None:
    """Make ``solve_cbm(..., solver=name)`` call ``fn``."""
    METHODS[str(name).lower()] = fn


def solve_cbm(problem: CBMProblem, bank: PosteriorBank | None = None, solver: str = "pbvi", gap: float = 1e-3,
              time_limit: float = 60.0, resolution: int | None = None, persistent: bool = False,
              seed: Any = 0, **options: Any) -> SolveResult:
    """Solve the CBM problem with method ``solver`` (see :data:`METHODS`).

    Parameters
    ----------
    problem, bank:
        The maintenance problem and the posterior bank (default: the embedded bank).
    gap:
        Relative gap ``(upper - lower) / upper`` to stop at.
    time_limit:
        Wall-time limit in seconds (the result then says ``TIME_LIMIT`` and keeps its bounds).
    resolution:
        Grid resolution of the grid methods (ignored by ``pbvi``).
    persistent:
        Defect-persistent observations (the POMDP methods assume i.i.d. observations and refuse it).
    seed:
        Seed of the solver's random choices (int or numpy Generator).
    options:
        Method-specific options (``pbvi``: ``observation`` (an :class:`ObservationModel`),
        ``obs_kind``, ``smoothing``, ``belief_resolution``, ``max_iter``).
    """
    _load_optional_methods()
    name = str(solver).strip().lower()
    if name not in METHODS:
        raise InputError("--solver", solver, f"unknown method (known: {', '.join(sorted(METHODS))})")
    g = float(gap)
    if not math.isfinite(g) or g < 0:
        raise InputError("--gap", gap, "must be a number >= 0")
    tl = float(time_limit)
    if not math.isfinite(tl) or tl <= 0:
        raise InputError("--time-limit", time_limit, "must be > 0")
    return METHODS[name](problem, bank if bank is not None else default_bank(), gap=g, time_limit=tl,
                         resolution=resolution, persistent=bool(persistent), seed=seed, **options)


def _load_optional_methods() -> None:
    """Import the modules that register further methods (if they exist in this build)."""
    import importlib

    for mod in ("cbm_pomdp.finite.lp_mdp", "cbm_pomdp.solve.grid_lp"):
        try:
            importlib.import_module(mod)
        except ImportError:
            pass


def _seed_int(seed: Any) -> int:
    if isinstance(seed, np.random.Generator):
        return int(seed.integers(2**63))
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.generate_state(1, dtype=np.uint64)[0])
    return 0 if seed is None else int(seed)


def solve_pbvi(problem: CBMProblem, bank: PosteriorBank, *, gap: float = 1e-3, time_limit: float = 60.0,
               resolution: int | None = None, persistent: bool = False, seed: Any = 0,
               observation: ObservationModel | None = None, obs_kind: str = "bins", smoothing: float | None = None,
               belief_resolution: float = 1e-3, max_iter: int = 100_000) -> SolveResult:
    """The POMDP optimum by Dinkelbach iterations over point-based renewal bounds (module docstring)."""
    if persistent:
        raise InputError("--persistent", True, "the POMDP assumes i.i.d. observations given the state; solve "
                         "without --persistent and evaluate its policy with `cbm evaluate --persistent`")
    t0 = time.perf_counter()
    if observation is None:
        kw = {} if smoothing is None else {"smoothing": smoothing}
        observation = ObservationModel.from_bank(bank, kind=obs_kind, **kw)
    dyn = BeliefDynamics(problem, observation)
    bounds = CBMBounds(dyn, resolution=belief_resolution)
    inner = CBMRenewal(bounds, seed=_seed_int(seed), target=max(gap, 1e-9) * 0.1)
    # start from the best "inspect every step" / "replace every step" rate (both realizable)
    g0 = min(problem.c_p, problem.c_i + (1.0 - problem.p_hh) * problem.c_p)
    inner.deadline = t0 + time_limit
    res = dinkelbach(inner, g0=g0, ecl_max=float(bounds.rtf[0]), gap=gap, time_limit=time_limit,
                     max_iter=max_iter, lower0=_oracle_rate(problem))
    policy = POMDPPolicy(problem, observation, bounds.cost, bounds.length, bounds.action, res.upper,
                         res.lower, res.upper)
    msg = {Status.CONVERGED: f"relative gap <= {gap:g}", Status.TIME_LIMIT: f"time limit {time_limit:g} s reached",
           Status.MAX_ITER: f"{max_iter} iterations reached"}[res.status]
    extra = {"cost_rate": res.upper, "ecc": res.ecc, "ecl": res.ecl, "n_alpha": int(len(bounds.action)),
             "n_beliefs": int(len(bounds.points)), "observation": observation.kind, "n_obs": observation.n_obs,
             "smoothing": observation.smoothing}
    return SolveResult(res.status, msg, policy, res.upper, res.lower, res.upper, method="pbvi", n_iter=res.n_iter,
                       wall_time_s=time.perf_counter() - t0, history=res.history, extra=extra)


def _oracle_rate(problem: CBMProblem) -> float:
    """A floor for ``g*``: the rate ``c_p (1 - p_HH)`` of "replace at the first fault" under perfect
    information, when replacing a known fault at once is optimal at that rate (then it is the fully
    observed optimum, below the POMDP's); ``-inf`` otherwise (the solver's own MDP bound still applies).
    """
    g = problem.c_p * (1.0 - problem.p_hh)
    ok = np.all(problem.c_p <= problem.c_c - g / problem.fail_prob)
    return float(g) if ok else -math.inf


register_method("pbvi", solve_pbvi)
