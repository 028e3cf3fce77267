"""One way to solve: a method name picks a solver configuration, and ``solver.solve(model)`` does the work.

:data:`METHODS` is the literal table of the methods, for each kind of model:

=========== ================================================ ==============================================
method      maintenance POMDP (:class:`MaintenancePOMDP`)    finite POMDP (:class:`FinitePOMDP`, .POMDP)
=========== ================================================ ==============================================
``pbvi``    :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI`     :class:`~cbm_pomdp.finite.pbvi.PBVI`
``lp-mdp``  :class:`~cbm_pomdp.solvers.info_bounds.          :class:`~cbm_pomdp.solvers.finite_methods.
            InformationBounds`                               FiniteMDPBound`
``grid-lp`` :class:`~cbm_pomdp.solvers.grid_lp.GridLP`       :class:`~cbm_pomdp.solvers.finite_methods.
                                                             FiniteGridBound`
``all``     :class:`~cbm_pomdp.solvers.combined.             :class:`~cbm_pomdp.solvers.finite_methods.
            CombinedBounds`                                  FiniteCombined`
``hsvi``    :class:`~cbm_pomdp.solvers.hsvi_renewal.         :class:`~cbm_pomdp.finite.hsvi.HSVI`
            RenewalHSVI`
``sarsop``  :class:`~cbm_pomdp.solvers.hsvi_renewal.         :class:`~cbm_pomdp.finite.hsvi.SARSOP`
            RenewalSARSOP`
``auto``    :class:`~cbm_pomdp.solvers.auto.                 :class:`~cbm_pomdp.solvers.finite_methods.
            AutoMaintenance` (the policy solver, then the    FiniteAuto` (HSVI, then PBVI; or a horizon)
            grid lower bound; see below)
``grid-vi`` :class:`~cbm_pomdp.solvers.grid_vi.GridVI`       --
=========== ================================================ ==============================================

``auto`` is the default method of the command line and of :func:`cbm_pomdp.solve`.

A maintenance POMDP whose problem has a discount (``problem.discount``, objective ``"discounted"``) is
of kind ``"discounted"``: ``hsvi``, ``sarsop`` and ``pbvi`` solve its flat finite POMDP
(:mod:`cbm_pomdp.solvers.discounted`: the expected discounted cost from a new component, certified
bounds), ``grid-vi`` gives the grid's lower bound, and ``auto`` pairs the first with the second; the
average-cost methods (``lp-mdp``, ``grid-lp``, ``all``) are refused for it.

``auto`` for both maintenance kinds (:mod:`cbm_pomdp.solvers.auto`): the policy solver (RenewalPBVI for the
average, HSVI on the flat model when discounted: the upper bound, the returned policy's cost), then, for at
most five alive states and until the relative gap is met, the grid lower bound by value iteration
(:mod:`cbm_pomdp.solvers.grid_vi`); the rule and its measurements are in docs/pomdp-solver.md.

Every solver is a frozen dataclass of its settings (checked when it is built, naming the parameter)
and follows :class:`~cbm_pomdp.protocols.Solver`: ``solve(model) -> SolveResult``. :func:`make_solver`
builds one from a method name and keyword settings (an unknown setting is an error, not ignored);
:func:`cbm_pomdp.solve` (the way in) is ``make_solver(method, model, **settings).solve(model)``.

Gaps: the maintenance solvers stop at a relative gap ``rel_gap`` (of the cost rate), the finite ones
at an absolute gap ``abs_gap`` at the start belief; every :class:`SolveResult` reports both.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from typing import TYPE_CHECKING, Any

from cbm_common import InputError

if TYPE_CHECKING:  # the models' modules load numpy and pandas: not at the command line's start-up
    from cbm_pomdp.protocols import Solver

__all__ = ["METHODS", "make_solver", "method_names", "model_kind", "solver_class"]

#: method -> {model kind -> "module:Class"}; model kinds are ``"maintenance"`` (average cost),
#: ``"discounted"`` (a maintenance POMDP with a discount) and ``"finite"``.
#: (Classes are named, not imported: their modules load numba and cvxpy, and the command line reads
#: this table at start-up for its ``--solver`` choices.)
METHODS: dict[str, dict[str, str]] = {
    "pbvi": {"maintenance": "cbm_pomdp.solvers.pbvi:RenewalPBVI", "finite": "cbm_pomdp.finite.pbvi:PBVI",
             "discounted": "cbm_pomdp.solvers.discounted:DiscountedPBVI"},
    "lp-mdp": {"maintenance": "cbm_pomdp.solvers.info_bounds:InformationBounds",
               "finite": "cbm_pomdp.solvers.finite_methods:FiniteMDPBound"},
    "grid-lp": {"maintenance": "cbm_pomdp.solvers.grid_lp:GridLP",
                "finite": "cbm_pomdp.solvers.finite_methods:FiniteGridBound"},
    "all": {"maintenance": "cbm_pomdp.solvers.combined:CombinedBounds",
            "finite": "cbm_pomdp.solvers.finite_methods:FiniteCombined"},
    "hsvi": {"maintenance": "cbm_pomdp.solvers.hsvi_renewal:RenewalHSVI", "finite": "cbm_pomdp.finite.hsvi:HSVI",
             "discounted": "cbm_pomdp.solvers.discounted:DiscountedHSVI"},
    "sarsop": {"maintenance": "cbm_pomdp.solvers.hsvi_renewal:RenewalSARSOP", "finite": "cbm_pomdp.finite.hsvi:SARSOP",
               "discounted": "cbm_pomdp.solvers.discounted:DiscountedSARSOP"},
    # the policy solver's upper bound, then the grid's lower bound (docstring)
    "auto": {"maintenance": "cbm_pomdp.solvers.auto:AutoMaintenance",
             "finite": "cbm_pomdp.solvers.finite_methods:FiniteAuto",
             "discounted": "cbm_pomdp.solvers.auto:AutoMaintenance"},
    "grid-vi": {"maintenance": "cbm_pomdp.solvers.grid_vi:GridVI", "discounted": "cbm_pomdp.solvers.grid_vi:GridVI"},
}


def method_names(kind: str | None = None) -> tuple[str, ...]:
    """The methods (that serve models of ``kind``, ``"maintenance"`` or ``"finite"``; all when ``None``)."""
    return tuple(m for m, by_kind in METHODS.items() if kind is None or kind in by_kind)


def model_kind(model: Any) -> str:
    """``"maintenance"`` for a :class:`MaintenancePOMDP` (``"discounted"`` when its problem has a discount),
    ``"finite"`` for a :class:`FinitePOMDP`."""
    # here, not at the top: the command line imports this module at start-up. A maintenance POMDP exists
    # only once its module is loaded (it pulls in pandas and scipy): a .pomdp file's solve never loads it
    from cbm_pomdp.finite.model import FinitePOMDP

    if isinstance(model, FinitePOMDP):
        return "finite"
    belief = sys.modules.get("cbm_pomdp.observe.belief")
    if belief is not None and isinstance(model, belief.MaintenancePOMDP):
        return "maintenance" if model.problem.discount is None else "discounted"
    raise InputError("model", type(model).__name__, "must be a MaintenancePOMDP or a FinitePOMDP")


def solver_class(method: str, kind: str) -> type:
    """The solver class of ``method`` for models of ``kind``."""
    name = str(method).strip().lower()
    if kind == "discounted" and name in METHODS and kind not in METHODS[name]:
        raise InputError("method", method, "an average-cost method; a discounted maintenance problem is solved by "
                         f"{', '.join(method_names(kind))}")
    if name not in METHODS or kind not in METHODS[name]:
        raise InputError("method", method, f"unknown method (known: {', '.join(method_names(kind))})")
    module, cls = METHODS[name][kind].split(":")
    return getattr(importlib.import_module(module), cls)


def make_solver(method: str, model: Any | str, *, strict: bool = True, **settings: Any) -> Solver:
    """The solver of ``method`` for ``model`` (a model, or its kind ``"maintenance"``/``"finite"``).

    ``settings`` are the solver's fields (e.g. ``rel_gap``, ``time_limit``, ``resolution``, ``seed``);
    ``None`` values keep the solver's default. An unknown method raises :class:`InputError`; so does a
    setting the solver does not have, unless ``strict=False`` (then such settings are dropped: for a
    caller that offers the same options to every method).
    """
    kind = model if isinstance(model, str) else model_kind(model)
    cls = solver_class(method, kind)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = [k for k in settings if k not in fields and settings[k] is not None]
    if unknown and strict:
        allowed = ", ".join(sorted(fields)) or "none"
        raise InputError(unknown[0], settings[unknown[0]],
                         f"is not a setting of method {method!r} (its settings: {allowed})")
    return cls(**{k: v for k, v in settings.items() if v is not None and k in fields})

