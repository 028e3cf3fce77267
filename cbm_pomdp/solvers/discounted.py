"""The discounted maintenance POMDP as a flat finite POMDP, solved by the finite toolkit with certified bounds.

A problem with ``discount = gamma`` (:mod:`cbm_pomdp.model`: the costs of step ``t`` weighted by
``gamma^(t-1)``; ``V`` = the expected discounted cost from a new component) is converted by
:func:`to_finite` into a :class:`~cbm_pomdp.finite.model.FinitePOMDP` (``values="cost"``) whose value
at its start belief is exactly ``V``; :class:`DiscountedSolver` solves it with HSVI, SARSOP, PBVI or
the finite ``auto`` rule (:mod:`cbm_pomdp.finite`), whose bounds certify ``V*``.

The flat model
--------------
Epoch ``j`` of the flat POMDP is the decision point of step ``j`` (epoch 0: a new component before
its first step). States (``m`` alive states, ``n = 2 m + 1``):

* ``s`` (``0..m-1``): alive state ``s`` at the decision point;
* ``s*`` (``m..2m-1``): the same, right after an inspection reported a defect and the component was
  replaced (the report is known to the decision maker: these states emit their own copy of the
  symbols);
* ``renewed`` (``2m``): the cycle ended by a failure in this step (or epoch 0): a new component, no
  choice to make (every action acts as NONE at no cost). It emits the symbol ``failed``.

Actions NONE, PM, IN (IN+PM costs ``c_i + cp >= PM`` and is left out). From an alive state ``s`` the
action's own cost ``k(a, s)`` (PM ``cp[s]``, IN ``c_i + det[s] cp[s]``) belongs to step ``j``, the next
move to step ``j + 1``: the next step starts from ``s`` (NONE; IN with a clean report, probability
``1 - det[s]``) or from the new state (PM; IN with a reported defect, to the ``*`` copies). Its
expected cost ``step[x] = fail[x] c_c + Q[x] . op`` (failure and operating cost on arrival) is charged
in the same epoch, so that with ``R[a, s] = k(a, s) / gamma + E[step]`` the flat discounted sum
``sum_j gamma^j R_j`` weights the costs of step ``t`` by ``gamma^(t-1)``, exactly as the model does.
Observations: ``n_obs`` symbols of the alive states, their ``n_obs`` copies for the ``*`` states,
and ``failed``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.results import SolveResult
from cbm_pomdp.solvers.pbvi import check_limits

__all__ = ["FLAT_ACTIONS", "DiscountedHSVI", "DiscountedPBVI", "DiscountedSARSOP", "DiscountedSolver", "to_finite"]

#: The actions of the flat model, in order (the values of :class:`~cbm_pomdp.model.Action` NONE, PM, IN).
FLAT_ACTIONS = ("none", "pm", "in")
#: The finite methods a discounted maintenance POMDP can be solved with.
FINITE_METHODS = ("auto", "hsvi", "sarsop", "pbvi")


def to_finite(pomdp: MaintenancePOMDP) -> FinitePOMDP:
    """The flat discounted POMDP of a maintenance POMDP with ``problem.discount`` set (module docstring)."""
    pr = pomdp.problem
    if pr.discount is None:
        raise InputError("objective.discount", None, "the flat discounted model needs kind = \"discounted\" "
                         "(the long-run average is solved by the renewal solvers)")
    gamma = float(pr.discount)
    m, n_obs = pomdp.m, pomdp.n_obs
    Pa, Z, det, cp = pomdp.Pa, pomdp.Z, pomdp.detection, pr.c_p
    n = 2 * m + 1
    ren = 2 * m
    step = pomdp.p_fail * pr.c_c + Pa[:, :m] @ pr.operating

    def move(frm: np.ndarray, fresh: bool) -> np.ndarray:
        """``(n,)`` next-state distribution of a step from the distribution ``frm`` over alive states."""
        out = np.zeros(n)
        q = frm @ Pa
        out[m * fresh: m * fresh + m] = q[:m]
        out[ren] = q[m]
        return out

    T = np.zeros((3, n, n))
    R = np.zeros((3, n))
    e0 = np.zeros(m)
    e0[0] = 1.0
    for x in range(2 * m):
        s = x % m
        es = np.zeros(m)
        es[s] = 1.0
        T[0, x] = move(es, False)
        R[0, x] = step[s]
        T[1, x] = move(e0, False)
        R[1, x] = cp[s] / gamma + step[0]
        T[2, x] = (1.0 - det[s]) * move(es, False) + det[s] * move(e0, True)
        R[2, x] = (pr.c_i + det[s] * cp[s]) / gamma + (1.0 - det[s]) * step[s] + det[s] * step[0]
    for a in range(3):
        T[a, ren] = move(e0, False)
        R[a, ren] = step[0]
    Zf = np.zeros((n, 2 * n_obs + 1))
    Zf[:m, :n_obs] = Z
    Zf[m:2 * m, n_obs:2 * n_obs] = Z
    Zf[ren, 2 * n_obs] = 1.0
    start = np.zeros(n)
    start[ren] = 1.0
    labels = [str(o) for o in range(n_obs)]
    states = list(pr.alive) + [f"{s}*" for s in pr.alive] + ["renewed"]
    observations = [f"o{o}" for o in labels] + [f"o{o}*" for o in labels] + ["failed"]
    return FinitePOMDP(T, np.broadcast_to(Zf, (3,) + Zf.shape), R, gamma, start, states=states,
                       actions=FLAT_ACTIONS, observations=observations, values="cost")


@dataclass(frozen=True)
class DiscountedSolver:
    """A finite method on the flat model of a discounted maintenance POMDP (configuration only).

    ``solve(pomdp)`` returns the finite solver's :class:`~cbm_pomdp.results.SolveResult` with ``value``,
    ``lower`` and ``upper`` = the expected discounted cost from a new component and its certified
    bounds (model units); ``policy`` acts on flat beliefs (``extra['flat_states']`` names them);
    ``extra`` adds ``objective``, ``discount``, ``maintenance_method`` and ``flat_model`` (sizes).

    Parameters
    ----------
    method : one of :data:`FINITE_METHODS`.
    abs_gap, rel_gap, time_limit, seed : as for :class:`~cbm_pomdp.finite.hsvi.HSVI`.
    """

    method: str = "auto"
    abs_gap: float | None = None
    rel_gap: float | None = 1e-3
    time_limit: float = 60.0
    seed: Any = 0

    def __post_init__(self) -> None:
        if self.method not in FINITE_METHODS:
            raise InputError("method", self.method, f"must be one of {', '.join(FINITE_METHODS)} for a discounted "
                             "maintenance POMDP")
        check_limits(rel_gap=self.rel_gap, time_limit=self.time_limit, abs_gap=self.abs_gap)
        if self.abs_gap is None and self.rel_gap is None:
            raise InputError("rel_gap", None, "give rel_gap or abs_gap (or both)")

    def solve(self, pomdp: MaintenancePOMDP) -> SolveResult:
        from cbm_pomdp.solvers.registry import make_solver  # the registry routes here

        t0 = time.perf_counter()
        flat = to_finite(pomdp)
        settings: dict[str, Any] = {"abs_gap": self.abs_gap, "rel_gap": self.rel_gap, "time_limit": self.time_limit,
                                    "seed": self.seed}
        res = make_solver(self.method, "finite", strict=False, **settings).solve(flat)
        extra = {**res.extra, "objective": "discounted", "discount": pomdp.problem.discount,
                 "maintenance_method": self.method, "flat_states": list(flat.states),
                 "flat_model": {"states": len(flat.states), "actions": len(flat.actions),
                                "observations": len(flat.observations)}}
        return replace(res, extra=extra, wall_time_s=time.perf_counter() - t0)


@dataclass(frozen=True)
class DiscountedHSVI(DiscountedSolver):
    """:class:`DiscountedSolver` with HSVI (method ``hsvi``)."""

    method: str = "hsvi"


@dataclass(frozen=True)
class DiscountedSARSOP(DiscountedSolver):
    """:class:`DiscountedSolver` with SARSOP (method ``sarsop``)."""

    method: str = "sarsop"


@dataclass(frozen=True)
class DiscountedPBVI(DiscountedSolver):
    """:class:`DiscountedSolver` with the finite PBVI (method ``pbvi``)."""

    method: str = "pbvi"
