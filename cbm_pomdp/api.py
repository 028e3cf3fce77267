"""The way in: :func:`solve`, :func:`evaluate` and :func:`optimize`, on one problem object.

A :class:`~cbm_pomdp.case.MaintenanceCase` (:func:`~cbm_pomdp.case.load_case` from a config,
:func:`~cbm_pomdp.case.example`, or :meth:`~cbm_pomdp.case.MaintenanceCase.from_problem`) binds the
problem, its observations and its belief model once; the three functions take it:

* :func:`solve` (a case, a :class:`~cbm_pomdp.observe.belief.MaintenancePOMDP`, or a
  :class:`~cbm_pomdp.finite.model.FinitePOMDP` such as a ``.pomdp`` file; a method and its settings)
  -> :class:`~cbm_pomdp.results.SolveResult`, through the solver registry
  (:mod:`cbm_pomdp.solvers.registry`);
* :func:`evaluate` (a case and policies: objects or specs such as ``"tbr:tau=4"``; ``"exact"`` or
  ``"mc"``) -> a :class:`pandas.DataFrame`, one row per policy;
* :func:`optimize` (a case and a one-parameter family: ``tbr``, ``tbi``, ``cbr1``, ``cbr2``) ->
  :class:`~cbm_pomdp.evaluation.optimize.OptimizeResult`.

Settings are keyword arguments, checked before any work starts: a name the method does not have is
refused with one :class:`~cbm_common.InputError` line that names every such setting and the method's
own; a bad value is refused when the solver is built (its ``__post_init__``), naming the setting.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from cbm_common import InputError
from cbm_pomdp.evaluation import DEFAULT_CYCLES
from cbm_pomdp.solvers.registry import make_solver, model_kind, solver_class

if TYPE_CHECKING:  # loaded by evaluate / optimize when they run: solve(.pomdp file) starts without them
    import pandas as pd

    from cbm_pomdp.case import MaintenanceCase
    from cbm_pomdp.evaluation.optimize import OptimizeResult
    from cbm_pomdp.results import SolveResult

__all__ = ["EVALUATE_METHODS", "EVALUATE_SETTINGS", "OPTIMIZE_SETTINGS", "evaluate", "optimize", "solve",
           "solver_settings"]

#: The evaluation methods and the settings each takes (with their defaults).
EVALUATE_SETTINGS: dict[str, dict[str, Any]] = {
    "exact": {"persistent": False, "progress": False},
    "mc": {"persistent": False, "cycles": DEFAULT_CYCLES, "seed": 0, "progress": False},
}
EVALUATE_METHODS = tuple(EVALUATE_SETTINGS)
#: The settings of :func:`optimize` (with their defaults).
OPTIMIZE_SETTINGS: dict[str, Any] = {"persistent": False, "tau_max": 1000, "progress": False}


def _refuse_unknown(settings: dict[str, Any], allowed: Iterable[str], what: str) -> None:
    """One line naming every setting that ``what`` does not take, and those it does."""
    allowed = tuple(allowed)
    unknown = [k for k in settings if k not in allowed]
    if unknown:
        value = settings[unknown[0]] if len(unknown) == 1 else {k: settings[k] for k in unknown}
        raise InputError(", ".join(unknown), value, f"{'is not a setting' if len(unknown) == 1 else 'are not settings'}"
                         f" of {what} (its settings: {', '.join(sorted(allowed)) or 'none'})")


def _model(problem_or_model: Any) -> Any:
    """The model a solver works on: a case's belief model, or the model itself."""
    case_module = sys.modules.get("cbm_pomdp.case")  # a case exists only once its module is loaded
    if case_module is not None and isinstance(problem_or_model, case_module.MaintenanceCase):
        return problem_or_model.pomdp
    model_kind(problem_or_model)  # refuses anything else, naming its type
    return problem_or_model


def solver_settings(method: str, problem_or_model: Any) -> dict[str, Any]:
    """The settings of ``method`` for this model (or model kind ``"maintenance"``, ``"discounted"``,
    ``"finite"``), with their defaults: what :func:`solve` accepts as keyword arguments."""
    kind = problem_or_model if isinstance(problem_or_model, str) else model_kind(_model(problem_or_model))
    cls = solver_class(method, kind)
    return {f.name: (f.default if f.default is not dataclasses.MISSING else None) for f in dataclasses.fields(cls)}


def solve(problem_or_model: Any, method: str = "auto", **settings: Any) -> SolveResult:
    """Solve a maintenance case (its belief model), a :class:`MaintenancePOMDP` or a :class:`FinitePOMDP`.

    Parameters
    ----------
    problem_or_model:
        A :class:`~cbm_pomdp.case.MaintenanceCase`, a :class:`~cbm_pomdp.observe.belief.MaintenancePOMDP`
        or a :class:`~cbm_pomdp.finite.model.FinitePOMDP` (e.g. :func:`~cbm_pomdp.finite.pomdp_io.read_pomdp`).
    method:
        A method of the registry (:data:`cbm_pomdp.solvers.registry.METHODS`: ``auto``, ``pbvi``,
        ``hsvi``, ``sarsop``, ``lp-mdp``, ``grid-lp``, ``all``); the model's kind picks its class. A
        discounted maintenance problem takes ``auto``, ``pbvi``, ``hsvi``, ``sarsop``.
    settings:
        The solver's fields (:func:`solver_settings`), e.g. ``rel_gap``, ``abs_gap``, ``time_limit``,
        ``resolution``, ``seed``, ``progress``; ``None`` keeps a field's default. The maintenance
        solvers stop at ``rel_gap`` (of the cost rate), the finite ones at ``abs_gap`` at the start belief.

    Returns
    -------
    SolveResult
        The same fields for every method: ``value``, ``lower``, ``upper``, ``abs_gap``, ``rel_gap``,
        ``status``, ``policy``, ``extra``.
    """
    model = _model(problem_or_model)
    kind = model_kind(model)
    _refuse_unknown(settings, solver_settings(method, kind), f"method {str(method).strip().lower()!r} "
                    f"({kind} model)")
    return make_solver(method, model, **settings).solve(model)


def _policies(policies: Any) -> list[Any]:
    """Policy objects from objects and spec strings (one policy or a list of them; ``None``: the default set)."""
    from cbm_pomdp.specs import default_policies, parse_policy_spec

    if policies is None:
        return default_policies()
    if isinstance(policies, str) or not isinstance(policies, Iterable):
        policies = [policies]
    return [parse_policy_spec(p) if isinstance(p, str) else p for p in policies]


def _case(case: Any, field: str = "case") -> MaintenanceCase:
    from cbm_pomdp.case import MaintenanceCase

    if not isinstance(case, MaintenanceCase):
        raise InputError(field, type(case).__name__, "must be a MaintenanceCase (load_case(config), example(name) "
                         "or MaintenanceCase.from_problem(problem, bank))")
    return case


def _row(ev: Any) -> dict[str, Any]:
    """One row of :func:`evaluate`'s table: the evaluation's ``to_dict()`` with its intervals as columns."""
    from cbm_pomdp.evaluation.montecarlo import MCEvaluation

    d = ev.to_dict()
    if isinstance(ev, MCEvaluation):
        d.pop("cost_rate_ci95")
        d["cost_rate_lo"], d["cost_rate_hi"] = ev.cost_rate_ci95
        d["cost_rate_half_width"] = ev.cost_rate_half_width
        if d.pop("value_ci95", None) is not None:
            d["value_lo"], d["value_hi"] = ev.value_est.lo, ev.value_est.hi
            d["value_half_width"] = ev.value_half_width
    return d


def evaluate(case: MaintenanceCase, policies: Any = None, method: str = "exact", **settings: Any) -> pd.DataFrame:
    """What each policy costs on the case: one row per policy, in the order given.

    Parameters
    ----------
    case:
        The :class:`~cbm_pomdp.case.MaintenanceCase` (its bank, bound once, is what the policies see).
    policies:
        Policy objects and/or spec strings (``"tbr:tau=4"``, ``"cbr1:eta=0.4"``, ``"pomdp:file=p.json"``,
        :func:`~cbm_pomdp.specs.parse_policy_spec`); one policy or a list; ``None``: the paper's set
        (:func:`~cbm_pomdp.specs.default_policies`). The spec ``pomdp`` without ``file=`` is solved on the
        case's belief model first.
    method:
        ``"exact"`` (absorbing Markov chain, :func:`~cbm_pomdp.evaluation.exact.evaluate_exact`; the
        age/posterior-driven policies) or ``"mc"`` (Monte Carlo with common random numbers, any policy,
        :func:`~cbm_pomdp.evaluation.montecarlo.evaluate_mc`).
    settings:
        ``persistent`` (defect-persistent draws: the bank needs defect ids); with ``"mc"`` also
        ``cycles`` (default 1,000,000), ``seed`` (the same seed gives every policy the same cycles)
        and ``progress`` (a bar on stderr; with ``"exact"`` one step per policy). :data:`EVALUATE_SETTINGS`
        lists them.

    Returns
    -------
    pandas.DataFrame
        Columns (:data:`~cbm_pomdp.evaluation.exact.EVALUATION_KEYS`): ``policy`` (its name),
        ``method``, ``cost_rate`` (long-run cost per step, ``ecc / ecl``), ``ecc`` and ``ecl`` (expected
        cost and length in steps of a renewal cycle), ``inspections``, ``preventive``, ``corrective``
        (expected events per cycle); ``operating`` (expected operating cost per cycle, part of ``ecc``)
        when the problem has operating costs; for a discounted problem ``objective``, ``discount``,
        ``value`` (expected discounted cost from a new component), ``ecc_discounted``, ``end_discount``.
        ``"mc"`` adds ``cycles``, ``cost_rate_lo``, ``cost_rate_hi`` and ``cost_rate_half_width`` (the
        95 % interval) and, discounted, ``value_lo``, ``value_hi``, ``value_half_width``.
    """
    case = _case(case)
    m = str(method).strip().lower()
    if m not in EVALUATE_SETTINGS:
        raise InputError("method", method, f"must be one of {', '.join(EVALUATE_METHODS)}")
    _refuse_unknown(settings, EVALUATE_SETTINGS[m], f"method {m!r} of evaluate")
    opts = {**EVALUATE_SETTINGS[m], **settings}
    persistent = bool(opts.pop("persistent"))
    if persistent:
        case.bank.require_defects()
    import pandas as pd

    from cbm_pomdp.evaluation.exact import evaluate_exact
    from cbm_pomdp.evaluation.montecarlo import evaluate_mc

    pols = [p.resolve(case) if hasattr(p, "resolve") else p for p in _policies(policies)]
    if m == "exact":
        from cbm_common.progress import progress_bar

        progress = bool(opts.pop("progress"))
        evs = [evaluate_exact(case.problem, p, case.bank, persistent)
               for p in progress_bar(pols, enabled=progress and len(pols) > 1, desc="evaluating", unit="policy")]
    else:
        evs = [evaluate_mc(case.problem, p, case.bank, persistent=persistent, **opts) for p in pols]
    return pd.DataFrame([_row(ev) for ev in evs])


def optimize(case: MaintenanceCase, family: str, **settings: Any) -> OptimizeResult:
    """The optimal parameter of a one-parameter policy family on the case (exact, globally optimal).

    Parameters
    ----------
    case:
        The :class:`~cbm_pomdp.case.MaintenanceCase`.
    family:
        ``"tbr"``, ``"tbi"`` (the integer interval tau) or ``"cbr1"``, ``"cbr2"`` (the threshold eta on
        the case's bank); :mod:`cbm_pomdp.evaluation.optimize` has the searches and why they are exact.
    settings:
        ``persistent`` (defect-persistent draws, CBR1/CBR2), ``tau_max`` (the largest tau tried
        when the stopping bound has not ended the search before) and ``progress`` (TBR/TBI: a bar on
        stderr counting the taus tried): :data:`OPTIMIZE_SETTINGS`.
    """
    from cbm_pomdp.evaluation.optimize import OPTIMIZE_KINDS
    from cbm_pomdp.evaluation.optimize import optimize as _optimize_problem

    case = _case(case)
    k = str(family).strip().lower()
    if k not in OPTIMIZE_KINDS:
        raise InputError("family", family, f"cannot optimise this policy (choose from {', '.join(OPTIMIZE_KINDS)})")
    _refuse_unknown(settings, OPTIMIZE_SETTINGS, "optimize")
    opts = {**OPTIMIZE_SETTINGS, **settings}
    return _optimize_problem(case.problem, k, case.bank, persistent=bool(opts["persistent"]), tau_max=opts["tau_max"],
                             progress=bool(opts["progress"]))
