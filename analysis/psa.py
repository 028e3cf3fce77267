"""Probabilistic sensitivity analysis (PSA): the decision under uncertain inputs, dampack-style.

The uncertain inputs are declared in the ``[psa]`` section of a config (``docs/psa.md``); every
other section is the base case. Each *draw* samples them, builds the drawn problem and evaluates
two kinds of strategies in it:

* **re-optimised** policies (the decision taken knowing the draw): every heuristic at its optimum
  for the draw (TBR*, TBI*, CBR0, CBR1*, CBR2*; :func:`analysis.sweeps.evaluate_point`, the sweep's
  evaluation of one point), run-to-failure, and the POMDP optimum with its certified bounds;
* **fixed** policies (the decision taken on the base case, before the uncertainty resolves): the
  base-case optimum of each family (``TBR(tau*)``, ``TBI(tau*)``, CBR0, ``CBR1(eta*)``,
  ``CBR2(eta*)``, RTF) evaluated *exactly* under the draw, and the base-case POMDP policy (its
  belief filter and plans unchanged) evaluated under the draw by *Monte Carlo*
  (:func:`~cbm_pomdp.evaluation.montecarlo.evaluate_mc`; no exact evaluator exists for a policy with
  memory), with its 95 % half-width.

Sampling
--------
``transition``: each non-failed row ``i`` of ``P`` is ``Dirichlet(alpha_i)`` with ``alpha_ij = c p_ij``
(``{ concentration = c }``; mean ``p_ij``, variance ``p_ij (1 - p_ij) / (c + 1)``) or ``alpha_ij`` =
``[fit] transition_counts`` (``"fit"``); zero entries stay zero, failed rows stay absorbing.
``observation``: each row of a ``kind = "confusion"`` matrix likewise (``[fit] confusion_counts``
for ``"fit"``). Costs: ``lognormal`` (median, sdlog), ``uniform`` (low, high) or ``gamma`` (mean, sd).
``preventive`` draws the largest state's C_P and scales every state's C_P by the same ratio (as
``C_P`` in ``cbm sweep``); ``operating`` likewise for the operating costs. No uncertainty is an
infinite concentration (TOML ``inf``), ``sdlog = 0``, ``sd = 0`` or ``low = high``: the base value.

Reproducibility: draw ``i`` uses ``SeedSequence(seed, spawn_key=(i,))``
(:func:`analysis.sweeps.point_seed`) and, inside it, one child per input (:data:`STREAMS`), so its
parameters depend only on ``(seed, i)`` and on the input's own distribution: never on the number of
draws, the workers or the scheduler. The Monte Carlo of the base POMDP policy uses the same streams
in every draw (:func:`mc_seed`, common random numbers). The rows are kept in a sweep store
(:func:`analysis.sweep_runner.run_points`): a killed run resumes and a larger ``--draws`` computes
only the new draws.

The figures of the draws (P(optimal), EVPI, the acceptability curve) are :func:`summarize`'s.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from analysis.sweeps import SweepSettings, _bank_digest, apply_params, evaluate_point, point_seed
from cbm_common import InputError, as_seed_sequence
from cbm_pomdp.case import MaintenanceCase
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.evaluation.montecarlo import evaluate_mc
from cbm_pomdp.model import CBMProblem, _number_matrix
from cbm_pomdp.observe.source import ObservationSource
from cbm_pomdp.policies import heuristics as H

__all__ = [
    "COST_KEYS", "DISTRIBUTIONS", "FAMILIES", "PSA_KEYS", "STREAMS", "CostDistribution", "PSAResult",
    "PSASettings", "PSASpec", "BaseCase", "base_case", "ceac", "convergence", "draw_case", "evaluate_draw", "evpi",
    "p_optimal", "p_optimal_fixed", "parse_psa", "parse_wtp", "run_psa", "steps_per_year", "summarize",
]

PSA_KEYS = ("transition", "observation", "costs")
#: The costs a ``[psa.costs]`` table may draw (``[costs]`` names).
COST_KEYS = ("inspection", "preventive", "corrective", "operating")
#: Distribution -> its parameters.
DISTRIBUTIONS: Mapping[str, tuple[str, ...]] = {
    "lognormal": ("median", "sdlog"), "uniform": ("low", "high"), "gamma": ("mean", "sd"),
}
#: The policy families of every draw, in tie-break order (the first of equal costs wins).
FAMILIES = ("TBR", "TBI", "CBR0", "CBR1", "CBR2", "RTF")
#: Time-based families (no condition monitoring) and condition-based ones (they read the observations).
TIME_BASED, CONDITION_BASED = ("TBR", "TBI", "RTF"), ("CBR0", "CBR1", "CBR2")
#: Child index of each input's random stream inside a draw's SeedSequence.
STREAMS: Mapping[str, int] = {"transition": 0, "observation": 1, "inspection": 2, "preventive": 3,
                              "corrective": 4, "operating": 5, "solver": 6}
#: Second entropy word of the Monte Carlo streams of the base POMDP policy: ``SeedSequence((seed, MC_ENTROPY))``,
#: the same in every draw (common random numbers), and never the SeedSequence of a draw.
MC_ENTROPY = 0x6D63
#: Relative tolerance of cost comparisons (ties).
TOL = 1e-9


# ---------------------------------------------------------------------- the [psa] section
@dataclass(frozen=True)
class CostDistribution:
    """One uncertain cost: ``key`` (a :data:`COST_KEYS` name), ``dist`` and its two parameters."""

    key: str
    dist: str
    a: float
    b: float

    def sample(self, rng: np.random.Generator) -> float:
        """One draw (one variate of ``rng`` whatever the parameters: a degenerate law gives its value)."""
        if self.dist == "lognormal":
            return float(self.a * math.exp(self.b * rng.standard_normal()))
        if self.dist == "uniform":
            return float(self.a + (self.b - self.a) * rng.random())
        if self.b == 0:  # gamma with sd 0: the mean
            rng.standard_gamma(1.0)
            return float(self.a)
        shape = (self.a / self.b) ** 2
        return float(rng.standard_gamma(shape) * self.b ** 2 / self.a)

    @property
    def mean(self) -> float:
        if self.dist == "lognormal":
            return self.a * math.exp(self.b ** 2 / 2)
        return (self.a + self.b) / 2 if self.dist == "uniform" else self.a

    def to_dict(self) -> dict[str, Any]:
        a, b = DISTRIBUTIONS[self.dist]
        return {"dist": self.dist, a: self.a, b: self.b}


@dataclass(frozen=True, eq=False)
class PSASpec:
    """The uncertain inputs of a config's ``[psa]`` section.

    Attributes
    ----------
    transition_alpha:
        ``(n, n)`` Dirichlet parameters of the rows of ``P`` (canonical state order; ``inf`` where a
        row has no uncertainty, 0 on the zero pattern and in failed rows), or ``None``.
    observation_alpha:
        ``(m, n_labels)`` Dirichlet parameters of the confusion matrix rows, or ``None``.
    costs:
        The uncertain costs.
    source:
        How each Dirichlet was given (``{"transition": "concentration 200"}``, ``"fit"``).
    """

    transition_alpha: np.ndarray | None = None
    observation_alpha: np.ndarray | None = None
    costs: tuple[CostDistribution, ...] = ()
    source: Mapping[str, str] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return self.transition_alpha is None and self.observation_alpha is None and not self.costs

    def to_dict(self) -> dict[str, Any]:
        def arr(a):
            return None if a is None else [[("inf" if math.isinf(x) else x) for x in r] for r in a.tolist()]
        return {"transition": arr(self.transition_alpha), "observation": arr(self.observation_alpha),
                "costs": {c.key: c.to_dict() for c in self.costs}, "source": dict(self.source)}


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, value, "must be a number")
    x = float(value)
    if math.isnan(x):
        raise InputError(name, value, "must be a number, not NaN")
    return x


def _cost(key: str, t: Any) -> CostDistribution:
    name = f"psa.costs.{key}"
    if not isinstance(t, dict):
        raise InputError(name, t, 'must be a table such as { dist = "lognormal", median = 2.0, sdlog = 0.3 }')
    dist = t.get("dist")
    if dist not in DISTRIBUTIONS:
        raise InputError(f"{name}.dist", dist, f"must be one of {', '.join(DISTRIBUTIONS)}")
    pa, pb = DISTRIBUTIONS[dist]
    unknown = sorted(set(t) - {"dist", pa, pb})
    if unknown:
        raise InputError(f"{name}.{unknown[0]}", t[unknown[0]], f"unknown key for {dist} (keys: dist, {pa}, {pb})")
    for p in (pa, pb):
        if p not in t:
            raise InputError(f"{name}.{p}", None, f"required for dist = {dist!r}")
    a, b = _number(f"{name}.{pa}", t[pa]), _number(f"{name}.{pb}", t[pb])
    for p, v in ((pa, a), (pb, b)):
        if not math.isfinite(v):
            raise InputError(f"{name}.{p}", v, "must be finite")
    positive = key == "corrective"  # C_C > 0; the other costs may be 0
    if dist == "lognormal":
        if not a > 0:
            raise InputError(f"{name}.median", a, "must be > 0")
        if b < 0:
            raise InputError(f"{name}.sdlog", b, "must be >= 0 (0: no uncertainty)")
    elif dist == "uniform":
        if a < 0 or (positive and a == 0):
            raise InputError(f"{name}.low", a, "must be > 0" if positive else "must be >= 0")
        if b < a:
            raise InputError(f"{name}.high", b, f"must be >= low ({a:g}; equal: no uncertainty)")
    else:
        if not a > 0:
            raise InputError(f"{name}.mean", a, "must be > 0")
        if b < 0:
            raise InputError(f"{name}.sd", b, "must be >= 0 (0: no uncertainty)")
    return CostDistribution(key, dist, a, b)


def _given_rows(problem: CBMProblem, rows: list[str]) -> list[int]:
    """Canonical index of each name of ``rows`` (the user's order)."""
    return [problem.states.index(s) for s in rows]


def _dirichlet_table(name: str, value: Any, base: np.ndarray, row_names: Sequence[str], col_names: Sequence[str],
                     counts: Any, counts_field: str) -> tuple[np.ndarray, str]:
    """Dirichlet parameters of the rows of ``base`` (``(r, c)``, canonical order): ``{ concentration = c }``
    or ``"fit"`` (``counts``: the same shape, positive exactly where ``base`` is)."""
    if value == "fit":
        if counts is None:
            raise InputError(name, value, f'"fit" needs [{counts_field.partition(".")[0]}] '
                             f'{counts_field.partition(".")[2]} in the config (written by cbm fit)')
        alpha = counts
        for k, rname in enumerate(row_names):
            pos, cnt = base[k] > 0, alpha[k]
            if not np.all(np.isfinite(cnt)) or np.any(cnt < 0):
                raise InputError(f"{counts_field}[{rname}]", cnt.tolist(), "counts must be finite and >= 0")
            bad = np.flatnonzero(pos != (cnt > 0))
            if bad.size:
                j = int(bad[0])
                raise InputError(f"{counts_field}[{rname}][{col_names[j]}]", float(cnt[j]),
                                 f"must be > 0 exactly where the base matrix is > 0 (it is {base[k, j]:g} there)")
        return alpha.astype(float), "fit"
    if not isinstance(value, dict):
        raise InputError(name, value, 'must be { concentration = c } (c > 0; inf: no uncertainty) or "fit"')
    unknown = sorted(set(value) - {"concentration"})
    if unknown:
        raise InputError(f"{name}.{unknown[0]}", value[unknown[0]], "unknown key (allowed: concentration)")
    if "concentration" not in value:
        raise InputError(f"{name}.concentration", None, "required")
    c = _number(f"{name}.concentration", value["concentration"])
    if not c > 0:
        raise InputError(f"{name}.concentration", c, "must be > 0 (inf: no uncertainty)")
    alpha = np.where(base > 0, c * base, 0.0) if math.isfinite(c) else np.where(base > 0, np.inf, 0.0)
    return alpha, f"concentration {c:g}"


def _counts(data: dict[str, Any], key: str, shape: tuple[int, int]) -> np.ndarray | None:
    fit = data.get("fit")
    if fit is None:
        return None
    if not isinstance(fit, dict):
        raise InputError("fit", fit, "must be a table")
    if key not in fit:
        return None
    arr = _number_matrix(f"fit.{key}", fit[key])
    if arr.shape != shape:
        raise InputError(f"fit.{key}", list(arr.shape), f"must be {shape[0]}x{shape[1]}")
    return arr


def parse_psa(data: Mapping[str, Any], case: MaintenanceCase) -> PSASpec:
    """The :class:`PSASpec` of a config's tables ``data`` (the whole TOML) for its ``case``.

    Raises :class:`InputError` naming the key (``psa.costs.corrective.low``, ...) for every bad value,
    and when the section is missing or declares no uncertain input.
    """
    problem = case.problem
    t = data.get("psa")
    if t is None:
        raise InputError("psa", None, "the config has no [psa] section: declare the uncertain inputs (docs/psa.md)")
    if not isinstance(t, dict):
        raise InputError("psa", t, "must be a table")
    unknown = sorted(set(t) - set(PSA_KEYS))
    if unknown:
        raise InputError(f"psa.{unknown[0]}", t[unknown[0]], f"unknown key (allowed: {', '.join(PSA_KEYS)})")
    source: dict[str, str] = {}
    P_alpha = None
    if "transition" in t:
        given = list(problem.given_states)  # [fit] counts follow the user's order of [model] states
        n, m = problem.n_states, problem.n_alive
        counts = _counts(data, "transition_counts", (n, n))
        if counts is not None:
            perm = _given_rows(problem, given)
            canon = np.zeros_like(counts)
            canon[np.ix_(perm, perm)] = counts
            counts = canon[:m]
        alpha, source["transition"] = _dirichlet_table(
            "psa.transition", t["transition"], problem.transition[:m], problem.alive, problem.states, counts,
            "fit.transition_counts")
        P_alpha = np.zeros((n, n))
        P_alpha[:m] = alpha
    Z_alpha = None
    if "observation" in t:
        src = case.source
        if src.kind != "confusion":
            raise InputError("psa.observation", t["observation"], 'only for [observation] kind = "confusion" '
                             f"(this config's observations: {src.kind})")
        Z = np.asarray(src.matrix)
        counts = _counts(data, "confusion_counts", Z.shape)
        if counts is not None:  # rows in the user's order of the non-failed states, as [observation] matrix
            given_alive = [s for s in problem.given_states if s not in problem.failed]
            counts = counts[[given_alive.index(s) for s in problem.alive]]
        Z_alpha, source["observation"] = _dirichlet_table(
            "psa.observation", t["observation"], Z, problem.alive, src.labels, counts, "fit.confusion_counts")
    costs_t = t.get("costs", {})
    if not isinstance(costs_t, dict):
        raise InputError("psa.costs", costs_t, "must be a table of cost distributions")
    unknown = sorted(set(costs_t) - set(COST_KEYS))
    if unknown:
        raise InputError(f"psa.costs.{unknown[0]}", costs_t[unknown[0]],
                         f"unknown cost (allowed: {', '.join(COST_KEYS)})")
    costs = tuple(_cost(k, costs_t[k]) for k in COST_KEYS if k in costs_t)
    for c in costs:
        if c.key == "operating" and not np.any(problem.op > 0):
            raise InputError("psa.costs.operating", c.to_dict(), "the problem has no operating cost to scale "
                             "([costs] operating)")
    spec = PSASpec(P_alpha, Z_alpha, costs, source)
    if spec.empty:
        raise InputError("psa", dict(t), "declares no uncertain input (transition, observation or costs)")
    return spec


# ---------------------------------------------------------------------- one draw
def _stream(ss: np.random.SeedSequence, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, STREAMS[name])))


def _dirichlet_rows(alpha: np.ndarray, base: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Dirichlet rows (``alpha`` 0 gives 0, an infinite row gives ``base``), drawn in log space.

    ``G = G' U^(1/a)`` with ``G' ~ Gamma(a + 1)`` and ``U`` uniform is ``Gamma(a)``; its logarithm
    keeps a tiny entry of a small-concentration row positive where a direct Gamma draw underflows.
    """
    out = np.array(base, dtype=float, copy=True)
    g1 = rng.standard_gamma(np.where(np.isfinite(alpha), alpha, 0.0) + 1.0)  # same variates for any alpha
    u = rng.random(alpha.shape)
    for i in range(alpha.shape[0]):
        a = alpha[i]
        pos = a > 0
        if not pos.any() or np.all(np.isinf(a[pos])):
            continue
        with np.errstate(divide="ignore"):
            lg = np.log(g1[i, pos]) + np.log(u[i, pos]) / a[pos]
        lg -= lg.max()
        w = np.exp(lg)
        row = np.zeros_like(a)
        row[pos] = w / w.sum()
        out[i] = row
    return out


def draw_case(case: MaintenanceCase, spec: PSASpec, seed: int, i: int) -> tuple[CBMProblem, ObservationSource,
                                                                                     dict[str, float]]:
    """Draw ``i``: the drawn problem, its observation source and the drawn cost values.

    Raises :class:`InputError` (field ``psa``) when the draw is not a valid problem (a concentration
    so low that a row loses its path to failure in floating point).
    """
    ss = point_seed(seed, i)
    prob = case.problem
    changes: dict[str, Any] = {}
    values: dict[str, float] = {}
    if spec.transition_alpha is not None:
        changes["transition"] = _dirichlet_rows(spec.transition_alpha, prob.transition, _stream(ss, "transition"))
    for c in spec.costs:
        x = c.sample(_stream(ss, c.key))
        values[c.key] = x
        if c.key == "inspection":
            changes["c_i"] = x
        elif c.key == "corrective":
            changes["c_c"] = x
        else:
            v = prob.cp if c.key == "preventive" else prob.op
            top = float(np.max(v))
            new = np.full_like(v, x) if top == 0 else v * (x / top)
            changes["c_p" if c.key == "preventive" else "operating"] = new
    try:
        drawn = prob.replace(**changes) if changes else prob
        src = case.source
        if spec.observation_alpha is not None:
            Z = _dirichlet_rows(spec.observation_alpha, src.matrix, _stream(ss, "observation"))
            label_map = {lab: prob.alive[int(k)] for lab, k in zip(src.labels, src.bank.label_states, strict=True)}
            src = ObservationSource.confusion(drawn, Z, src.labels, label_map)
    except InputError as exc:
        raise InputError("psa", f"draw {i}", f"gives an invalid problem ({exc}); raise the concentration") from None
    return drawn, src, values


@dataclass(frozen=True)
class PSASettings:
    """What each draw computes (see :class:`analysis.sweeps.SweepSettings` for the shared fields).

    ``mc_cycles``: Monte Carlo cycles of the base POMDP policy under each draw.
    """

    pomdp: bool = True
    pomdp_gap: float = 0.01
    pomdp_time_limit_s: float = 20.0
    tau_max: int = 30
    mc_cycles: int = 200_000
    seed: int = 0

    def __post_init__(self) -> None:
        self.sweep(0)  # validates the shared fields
        if int(self.mc_cycles) < 2:
            raise InputError("--mc-cycles", self.mc_cycles, "must be >= 2")

    def sweep(self, seed: int) -> SweepSettings:
        return SweepSettings(pomdp=self.pomdp, pomdp_gap=self.pomdp_gap, pomdp_time_limit_s=self.pomdp_time_limit_s,
                             tau_max=self.tau_max, seed=seed)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class BaseCase:
    """The decisions taken on the base case: each family's optimal policy and the POMDP policy.

    ``row`` is the base case's own evaluation (:func:`analysis.sweeps.evaluate_point` columns plus
    ``g_RTF``); ``policies`` maps a family to its base-optimal policy; ``pomdp`` is the base POMDP
    policy (``None`` without the POMDP).
    """

    row: Mapping[str, Any]
    policies: Mapping[str, Any]
    pomdp: Any = None

    @property
    def names(self) -> dict[str, str]:
        """Family -> the fixed policy's name (``TBR(tau=7)``, ...)."""
        out = {k: p.name for k, p in self.policies.items()}
        if self.pomdp is not None:
            out["POMDP"] = "POMDP (base-case policy)"
        return out


def _observation(src: ObservationSource) -> Any:
    return None if src.kind == "bank" else src.observation_model()


def _evaluate(problem: CBMProblem, src: ObservationSource, settings: PSASettings, ss: np.random.SeedSequence):
    """``(row, pomdp_result, problem)``: the sweep's evaluation of one problem, plus RTF."""
    from analysis import _sweep_core as core

    st = settings.sweep(0)
    prob = apply_params(problem, {})  # the problem exactly as evaluate_point sees it
    solver_ss = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, STREAMS["solver"]))
    row = evaluate_point(prob, src.bank, {}, SweepSettings(**{**st.to_dict(), "pomdp": False}), solver_ss)
    res = None
    if settings.pomdp:
        res = core.pomdp(prob, src.bank, st, solver_ss, _observation(src))
        row.update(g_pomdp=float(res.upper), pomdp_lower=float(res.lower), pomdp_rel_gap=float(res.rel_gap),
                   pomdp_status=str(res.status.value), pomdp_iter=int(res.n_iter))
    row["g_RTF"] = _objective(prob, evaluate_exact(prob, H.RunToFailure(), src.bank))
    row["param_RTF"] = math.nan
    for k in ("winner", "best_heuristic", "g_best_heuristic", "seconds"):
        row.pop(k, None)
    return row, res, prob


def _objective(problem: CBMProblem, ev: Any) -> float:
    return float(ev.cost_rate if problem.discount is None else ev.value)


def base_case(case: MaintenanceCase, settings: PSASettings) -> BaseCase:
    """Optimise every family (and solve the POMDP) on the base case: the fixed decisions."""
    if settings.pomdp and case.problem.discount is not None:
        raise InputError("--pomdp", True, "the per-draw POMDP solver (as in cbm sweep) is average-cost; for a "
                         "discounted problem use --no-pomdp")
    row, res, _ = _evaluate(case.problem, case.source, settings, as_seed_sequence(settings.seed))
    pol = {"TBR": H.TBR(int(row["param_TBR"])), "TBI": H.TBI(int(row["param_TBI"])), "CBR0": H.CBR0(),
           "CBR1": H.CBR1(float(row["param_CBR1"])), "CBR2": H.CBR2(float(row["param_CBR2"])),
           "RTF": H.RunToFailure()}
    return BaseCase(row, pol, None if res is None else res.policy)


def evaluate_draw(case: MaintenanceCase, spec: PSASpec, base: BaseCase, settings: PSASettings, i: int) -> dict:
    """One row of the PSA store: draw ``i``'s parameters, re-optimised costs (``g_*``, as a sweep row,
    plus ``g_RTF``), and the fixed base-case policies' costs under the draw (``f_<family>`` exact,
    ``f_POMDP`` Monte Carlo with ``f_POMDP_hw``, its 95 % half-width)."""
    import time

    t0 = time.perf_counter()
    problem, src, values = draw_case(case, spec, settings.seed, i)
    ss = point_seed(settings.seed, i)
    row, _, prob = _evaluate(problem, src, settings, ss)
    row.update({f"draw.{k}": v for k, v in values.items()})
    if spec.observation_alpha is not None:
        for k, s in enumerate(prob.alive):
            for j, lab in enumerate(src.labels):
                row[f"Z[{s}][{lab}]"] = float(src.matrix[k, j])
    for fam, pol in base.policies.items():
        row[f"f_{fam}"] = _objective(prob, evaluate_exact(prob, pol, src.bank))
    row["f_POMDP"] = row["f_POMDP_hw"] = math.nan
    if base.pomdp is not None:
        mc_ss = mc_seed(settings.seed)
        ev = evaluate_mc(prob, base.pomdp, src.bank, cycles=int(settings.mc_cycles), seed=mc_ss)
        est = ev.value_est
        row["f_POMDP"], row["f_POMDP_hw"] = float(est.mean), float(est.half_width)
    row["seconds"] = time.perf_counter() - t0
    return row


def mc_seed(seed: int) -> np.random.SeedSequence:
    """The Monte Carlo streams of the base POMDP policy, common to every draw: with the same random
    numbers in each, the draws' estimates differ only through their inputs (a draw with the base
    inputs gives the same estimate every time)."""
    return np.random.SeedSequence((int(seed), MC_ENTROPY))


# ---------------------------------------------------------------------- running
@dataclass(frozen=True)
class PSAResult:
    """The draws (one row each, ``draw`` 0..N-1) and what the run computed."""

    frame: pd.DataFrame
    base: BaseCase
    spec: PSASpec
    settings: PSASettings
    n_computed: int
    n_reused: int
    wall_time_s: float
    store: Any = None
    step: str = ""
    discount: float | None = None


def description(case: MaintenanceCase, spec: PSASpec, settings: PSASettings) -> dict[str, Any]:
    """What makes two PSA runs the same (their store's fingerprint): problem, observations, [psa], settings."""
    src = case.source
    obs: dict[str, Any] = {"kind": src.kind}
    if src.kind == "confusion":
        obs["matrix"] = np.asarray(src.matrix).tolist()
    elif src.kind == "bank":
        b = src.bank
        obs.update(source=b.source, n=b.n, digest=_bank_digest(b), encoder=src.encoder, smoothing=src.smoothing)
    obs["labels"] = list(src.labels)
    return {"kind": "psa", "problem": case.problem.to_dict(), "observation": obs, "psa": spec.to_dict(),
            "settings": settings.to_dict()}


def run_psa(case: MaintenanceCase, spec: PSASpec, n_draws: int, store: str | os.PathLike | None = None,
            settings: PSASettings | None = None, *, workers: int | None = 1, scheduler: str | None = None,
            progress: bool = True, base: BaseCase | None = None, executor: Any = None) -> PSAResult:
    """Evaluate draws ``0..n_draws-1`` (:func:`evaluate_draw`) on the sweep runner; rows kept in ``store``.

    The base case is optimised first (in this process); draws already in ``store`` are not recomputed.
    ``workers``/``scheduler``/``executor`` as :func:`analysis.sweep_runner.run_points`.
    """
    from analysis.sweep_runner import check_size, run_points

    st = settings or PSASettings()
    if isinstance(n_draws, bool) or not isinstance(n_draws, (int, np.integer)) or n_draws < 1:
        raise InputError("--draws", n_draws, "must be an integer >= 1")
    check_size(int(n_draws), field="--draws", value=n_draws)
    b = base or base_case(case, st)
    tasks = [(k, (case, spec, b, st, k)) for k in range(int(n_draws))]
    res = run_points(evaluate_draw, tasks, store=store, description=description(case, spec, st), workers=workers,
                     scheduler=scheduler, executor=executor, progress=progress, desc="psa")
    frame = res.frame[res.frame["point_id"] < n_draws].rename(columns={"point_id": "draw"}).reset_index(drop=True)
    return PSAResult(frame, b, spec, st, res.n_computed, res.n_reused, res.wall_time_s, res.store,
                     case.problem.step, case.problem.discount)


# ---------------------------------------------------------------------- the figures of the draws
def p_optimal(frame: pd.DataFrame, pomdp: bool = True) -> pd.DataFrame:
    """P(policy is cost-optimal) over the draws, re-optimised policies (``TBR*``, ..., ``POMDP``).

    The winner of a draw is the cheapest family (exact costs ``g_<family>``; ties to the first of
    :data:`FAMILIES`), except that the POMDP wins whenever its certified lower bound is not above the
    cheapest heuristic (``pomdp_lower <= min g + tol``): no heuristic is then certifiably better than
    the POMDP optimum, which is optimal within its gap. ``tie`` counts the draws the POMDP wins only by
    its gap (the heuristic costs less than the POMDP's policy, ``pomdp_lower <= min g < g_pomdp``).
    Columns: ``policy``, ``n_optimal``, ``p_optimal``, ``se`` (binomial), ``n_tie``; rows sum to 1.
    """
    win = winners(frame, pomdp)
    n = len(win)
    names = [*FAMILIES, *(["POMDP"] if pomdp else [])]
    counts = win["winner"].value_counts()
    ties = win.loc[win["tie"], "winner"].value_counts()
    rows = []
    for k in names:
        c = int(counts.get(k, 0))
        p = c / n if n else math.nan
        rows.append({"policy": k, "n_optimal": c, "p_optimal": p,
                     "se": math.sqrt(p * (1 - p) / n) if n else math.nan, "n_tie": int(ties.get(k, 0))})
    return pd.DataFrame(rows)


def winners(frame: pd.DataFrame, pomdp: bool = True) -> pd.DataFrame:
    """Per draw: ``winner`` (:func:`p_optimal`'s rule) and ``tie``."""
    g = frame[[f"g_{k}" for k in FAMILIES]].to_numpy(dtype=float)
    best = np.argmin(g, axis=1)
    gmin = g[np.arange(len(g)), best]
    win = np.array(FAMILIES, dtype=object)[best]
    tie = np.zeros(len(g), dtype=bool)
    if pomdp and "pomdp_lower" in frame:
        lo, up = frame["pomdp_lower"].to_numpy(float), frame["g_pomdp"].to_numpy(float)
        ok = np.isfinite(lo) & (lo <= gmin + TOL * np.abs(gmin))
        win = np.where(ok, "POMDP", win)
        tie = ok & (gmin < up - TOL * np.abs(up))
    return pd.DataFrame({"draw": frame["draw"].to_numpy(), "winner": win, "tie": tie})


def p_optimal_fixed(costs: pd.DataFrame) -> pd.DataFrame:
    """P(strategy is the cheapest) among the fixed strategies (columns of ``costs``; ties to the first)."""
    C = costs.to_numpy(dtype=float)
    win = np.argmin(C, axis=1)
    n = len(C)
    p = np.bincount(win, minlength=C.shape[1]) / n
    return pd.DataFrame({"strategy": list(costs.columns), "p_optimal": p,
                         "se": np.sqrt(p * (1 - p) / n), "mean_cost": C.mean(axis=0)})


def evpi(costs: pd.DataFrame, perfect: Sequence[float] | np.ndarray | None = None) -> dict[str, Any]:
    """Expected value of perfect information of a cost table (one row per draw, one column per strategy).

    The decision without information is the strategy with the least mean cost, ``d* = argmin_d
    mean_i C[i, d]`` (ties to the first column); with perfect information the draw's best,
    ``min_d C[i, d]``, or ``perfect[i]`` when given (the cost of the draw's own optimum; it must not
    exceed the row's minimum, which it replaces when lower). ``EVPI = mean_i (C[i, d*] - best_i) >= 0``
    with the standard error ``sd(loss) / sqrt(N)`` (given ``d*``).
    """
    C = costs.to_numpy(dtype=float)
    if C.ndim != 2 or C.shape[0] < 1 or C.shape[1] < 1:
        raise InputError("costs", list(C.shape), "needs at least one draw and one strategy")
    if not np.all(np.isfinite(C)):
        raise InputError("costs", "non-finite", "every strategy needs a finite cost in every draw")
    mean = C.mean(axis=0)
    d = int(np.argmin(mean))
    best = C.min(axis=1)
    if perfect is not None:
        best = np.minimum(best, np.asarray(perfect, dtype=float))
    loss = C[:, d] - best
    n = len(loss)
    return {"evpi": float(loss.mean()), "se": float(loss.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
            "decision": str(costs.columns[d]), "expected_cost": float(mean[d]),
            "expected_cost_perfect": float(best.mean()), "n": n}


def parse_wtp(spec: str) -> np.ndarray:
    """``start:stop:count`` (inclusive linspace, ``start >= 0``) as the WTP grid; InputError on ``--wtp``."""
    m = re.fullmatch(r"\s*([^:]+):([^:]+):(\d{1,7})\s*", str(spec))
    try:
        a, b, n = float(m.group(1)), float(m.group(2)), int(m.group(3))
    except (AttributeError, ValueError):
        raise InputError("--wtp", spec, "expected start:stop:count, for example 0:50:26") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b < a:
        raise InputError("--wtp", spec, "needs 0 <= start <= stop, both finite")
    if n < 2 or (a == b):
        raise InputError("--wtp", spec, "needs count >= 2 and start < stop")
    return np.linspace(a, b, n)


def ceac(no_monitoring: np.ndarray, monitoring: np.ndarray, wtp: np.ndarray, per_step: float = 1.0) -> pd.DataFrame:
    """The cost-effectiveness acceptability curve and the expected-loss curves of buying monitoring.

    Net benefit view with the willingness to pay ``w`` as the price per step of the monitoring
    service: strategy *monitoring* costs ``monitoring[i] + w`` in draw ``i``, *no monitoring* costs
    ``no_monitoring[i]``. With ``delta = no_monitoring - monitoring`` (the saving of monitoring before
    its price), ``p_monitoring(w) = P(delta > w)`` (ties go to no monitoring), the expected losses are
    ``loss_monitoring = E[max(0, w - delta)]`` and ``loss_no_monitoring = E[max(0, delta - w)]``, the
    *frontier* strategy is the one of least expected cost (monitoring while ``w < E[delta]``) and its
    loss is the EVPI at ``w``. ``per_step``: what a price of 1 per step adds to a cost (1 for a cost
    per step; ``1 / (1 - discount)`` for an expected discounted cost, the price paid every step); the
    losses are in the costs' unit, ``wtp`` stays a price per step.
    """
    delta = np.asarray(no_monitoring, float) - np.asarray(monitoring, float)
    w = float(per_step) * np.asarray(wtp, float)[:, None]
    d = delta[None, :]
    lm = np.maximum(0.0, w - d).mean(axis=1)
    ln = np.maximum(0.0, d - w).mean(axis=1)
    frontier = np.where(w[:, 0] < delta.mean(), "monitoring", "no monitoring")
    return pd.DataFrame({"wtp": np.asarray(wtp, float), "p_monitoring": (d > w).mean(axis=1), "loss_monitoring": lm,
                         "loss_no_monitoring": ln, "frontier": frontier, "evpi": np.minimum(lm, ln)})


_UNIT_DAYS = {"hour": 1 / 24, "day": 1.0, "week": 7.0, "month": 365.25 / 12, "year": 365.25}


def steps_per_year(step: str) -> float | None:
    """Steps per year of ``[model] step`` (``"1 week"`` -> 365.25 / 7 = 52.18); None when not parsable."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)?\s*([a-z]+?)s?\s*", str(step or "").lower())
    if m is None or m.group(2) not in _UNIT_DAYS:
        return None
    k = float(m.group(1) or 1.0)
    return 365.25 / (k * _UNIT_DAYS[m.group(2)]) if k > 0 else None


def strategy_costs(frame: pd.DataFrame, base: BaseCase) -> pd.DataFrame:
    """The fixed strategies' costs per draw (columns the fixed policies' names), the EVPI decision set."""
    cols = {base.names[k]: frame[f"f_{k}"].to_numpy(float) for k in base.policies}
    if base.pomdp is not None:
        cols[base.names["POMDP"]] = frame["f_POMDP"].to_numpy(float)
    return pd.DataFrame(cols)


def draw_optimum(frame: pd.DataFrame) -> np.ndarray:
    """Per draw, the cost of its own optimum: the least of every re-optimised family and the POMDP's
    achievable cost (its upper bound)."""
    g = frame[[f"g_{k}" for k in FAMILIES]].to_numpy(float).min(axis=1)
    if "g_pomdp" in frame:
        up = frame["g_pomdp"].to_numpy(float)
        g = np.where(np.isfinite(up), np.minimum(g, up), g)
    return g


def monitoring_split(frame: pd.DataFrame, base: BaseCase) -> tuple[np.ndarray, np.ndarray, str, str]:
    """``(no_monitoring, monitoring, name_no, name_mon)``: per draw, the costs of the base-case best
    time-based policy and of the base-case best condition-based policy (the POMDP's among them)."""
    cost = {k: float(base.row[f"g_{k}"]) for k in FAMILIES}
    if base.pomdp is not None:
        cost["POMDP"] = float(base.row["g_pomdp"])
    tb = min(TIME_BASED, key=lambda k: cost[k])  # ties: the first (min keeps the first of equal keys)
    cb = min([k for k in (*CONDITION_BASED, "POMDP") if k in cost], key=lambda k: cost[k])
    names = base.names
    return (frame[f"f_{tb}"].to_numpy(float), frame[f"f_{cb}"].to_numpy(float), names[tb], names[cb])


def convergence(frame: pd.DataFrame, base: BaseCase, points: int = 50) -> pd.DataFrame:
    """The running estimates over the first ``n`` draws, at up to ``points`` values of ``n``: the EVPI
    (:func:`summarize`'s headline, with its standard error) and P(optimal) of every re-optimised policy.

    A curve still moving at ``n = N`` says that more draws are needed.
    """
    pomdp = base.pomdp is not None
    fixed, best = strategy_costs(frame, base), draw_optimum(frame)
    win = winners(frame, pomdp)["winner"].to_numpy()
    names = [*FAMILIES, *(["POMDP"] if pomdp else [])]
    rows = []
    for n in sorted({int(round(x)) for x in np.linspace(1, len(frame), min(points, len(frame)))}):
        e = evpi(fixed.iloc[:n], best[:n])
        rows.append({"n": n, "evpi": e["evpi"], "se": e["se"],
                     **{f"p_{k}": float(np.mean(win[:n] == k)) for k in names}})
    return pd.DataFrame(rows)


def summarize(result: PSAResult, wtp: np.ndarray | None = None) -> tuple[dict[str, Any], dict[str, pd.DataFrame]]:
    """``(summary, tables)`` of a PSA: P(optimal), EVPI (per step, per year when ``[model] step`` is
    stated), the CEAC over ``wtp`` (default ``0 .. 1.2 max saving``, 51 points) and the draws."""
    f, base = result.frame, result.base
    pomdp = base.pomdp is not None
    popt = p_optimal(f, pomdp)
    fixed = strategy_costs(f, base)
    e_fixed = evpi(fixed)
    e_full = evpi(fixed, draw_optimum(f))
    no_mon, mon, name_no, name_mon = monitoring_split(f, base)
    delta = no_mon - mon
    disc = result.discount
    per_step = 1.0 if disc is None else 1.0 / (1.0 - disc)
    if wtp is None:
        top = float(np.max(delta)) / per_step
        wtp = np.linspace(0.0, 1.2 * top if top > 0 else 1.0, 51)
    curve = ceac(no_mon, mon, wtp, per_step)
    spy = steps_per_year(result.step)

    def per_year(x: float) -> float | None:
        return None if spy is None else x * spy

    tuned = [k for k in FAMILIES if k not in ("CBR0", "RTF")]  # CBR0 and RTF have no parameter: as fixed
    reopt = {**{f"{k}* (re-optimised)": f[f"g_{k}"] for k in tuned},
             **({"POMDP* (re-optimised)": f["g_pomdp"]} if pomdp else {})}
    mean_cost = pd.DataFrame({
        "strategy": [*fixed.columns, *reopt],
        "kind": ["fixed"] * fixed.shape[1] + ["re-optimised"] * len(reopt),
        "mean_cost": [*fixed.mean().tolist(), *(v.mean() for v in reopt.values())],
        "sd_cost": [*fixed.std(ddof=1).tolist(), *(v.std(ddof=1) for v in reopt.values())],
    })
    mean_cost["se"] = mean_cost["sd_cost"] / math.sqrt(len(f))
    ev_rows = []
    for name, e in (("fixed strategies", e_fixed), ("re-optimised (draw's optimum)", e_full)):
        ev_rows.append({"perfect_information": name, "decision": e["decision"], "evpi_per_step": e["evpi"],
                        "se_per_step": e["se"], "evpi_per_year": per_year(e["evpi"]),
                        "se_per_year": per_year(e["se"]), "expected_cost": e["expected_cost"],
                        "expected_cost_perfect": e["expected_cost_perfect"]})
    evpi_table = pd.DataFrame(ev_rows)
    crossing = float(np.mean(delta))
    summary = {
        "n_draws": int(len(f)), "n_computed": result.n_computed, "n_reused": result.n_reused,
        "seconds": round(result.wall_time_s, 3), "seed": result.settings.seed, "pomdp": pomdp,
        "steps_per_year": spy,
        "p_optimal": {r.policy: r.p_optimal for r in popt.itertuples()},
        "p_tie": float(popt["n_tie"].sum() / len(f)),
        "evpi": {"per_step": e_full["evpi"], "se": e_full["se"], "per_year": per_year(e_full["evpi"]),
                 "decision": e_full["decision"]},
        "evpi_fixed": {"per_step": e_fixed["evpi"], "se": e_fixed["se"], "per_year": per_year(e_fixed["evpi"])},
        "base_policies": base.names,
        "objective": "average" if disc is None else f"discounted {disc:g}",
        "monitoring": {"no_monitoring": name_no, "monitoring": name_mon, "mean_saving_per_step": crossing / per_step,
                       "p_cheaper_at_zero_price": float(np.mean(delta > 0)),
                       "max_saving_per_step": float(np.max(delta)) / per_step},
        "fixed_pomdp_evaluation": "monte carlo" if pomdp else None,
    }
    pfix = p_optimal_fixed(fixed)
    summary["p_optimal_fixed"] = dict(zip(pfix["strategy"], pfix["p_optimal"].astype(float), strict=True))
    tables = {"psa_draws": f, "psa_p_optimal": popt, "psa_p_optimal_fixed": pfix, "psa_evpi": evpi_table,
              "psa_ceac": curve, "psa_mean_cost": mean_cost, "psa_convergence": convergence(f, base)}
    return summary, tables
