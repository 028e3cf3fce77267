"""Probabilistic sensitivity analysis (PSA): the decision under uncertain inputs, dampack-style.

The uncertain inputs are declared in the ``[psa]`` section of a config (``docs/psa.md``); every
other section is the base case. Each *draw* samples them, builds the drawn problem and evaluates
two kinds of strategies in it:

* **re-optimised** policies (the decision taken knowing the draw): every heuristic at its optimum
  for the draw (TBR*, TBI*, CBR0, CBR1*, CBR2*; :func:`analysis.sweeps.grid.evaluate_point`, the sweep's
  evaluation of one point), run-to-failure, and the POMDP optimum with its certified bounds;
* **fixed** policies (the decision taken on the base case, before the uncertainty resolves): the
  base-case optimum of each family (``TBR(tau*)``, ``TBI(tau*)``, CBR0, ``CBR1(eta*)``,
  ``CBR2(eta*)``, RTF) evaluated *exactly* under the draw, and the base-case POMDP policy (its
  belief filter and plans unchanged) evaluated under the draw by *Monte Carlo*
  (:func:`cbm_pomdp.evaluate` with ``"mc"``; no exact evaluator exists for a policy with memory),
  with its 95 % half-width.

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
(:func:`analysis.sweeps.grid.point_seed`) and, inside it, one child per input (:data:`STREAMS`), so its
parameters depend only on ``(seed, i)`` and on the input's own distribution: never on the number of
draws, the workers or the scheduler. The Monte Carlo of the base POMDP policy uses the same streams
in every draw (:func:`mc_seed`, common random numbers). The rows are kept in a sweep store
(:func:`analysis.sweeps.runner.run_points`): a killed run resumes and a larger ``--draws`` computes
only the new draws.

The figures of the draws (P(optimal), EVPI, the acceptability curve) are :mod:`analysis.psa.summary`'s.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from analysis.sweeps.grid import SweepSettings, apply_params, bank_digest, evaluate_point, point_seed
from cbm_common import InputError, as_seed_sequence
from cbm_common.config import Section
from cbm_common.config.sections import hint
from cbm_pomdp import CBR0, CBR1, CBR2, TBI, TBR, CBMProblem, MaintenanceCase, ObservationSource, RunToFailure, evaluate
from cbm_pomdp.observe.fit import read_fit

__all__ = [
    "COST_KEYS", "DISTRIBUTIONS", "FAMILIES", "PSA", "PSA_KEYS", "STREAMS", "CostDistribution", "PSAResult",
    "PSASettings", "PSASpec", "BaseCase", "base_case", "description", "draw_case", "evaluate_draw", "mc_seed",
    "parse_psa", "run_psa",
]

PSA_KEYS = ("transition", "observation", "costs")
#: The costs a ``[psa.costs]`` table may draw (``[costs]`` names).
COST_KEYS = ("inspection", "preventive", "corrective", "operating")
#: The ``[psa]`` section of a config file, read by :func:`parse_psa` (a cost's keys depend on its ``dist``).
PSA = Section("psa", PSA_KEYS, {"transition": Section("psa.transition", ("concentration",)),
                                "observation": Section("psa.observation", ("concentration",)),
                                "costs": Section("psa.costs", COST_KEYS)})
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
    if not isinstance(dist, str) or dist not in DISTRIBUTIONS:
        raise InputError(f"{name}.dist", dist, f"must be one of {', '.join(DISTRIBUTIONS)}")
    pa, pb = DISTRIBUTIONS[dist]
    unknown = sorted(set(t) - {"dist", pa, pb})
    if unknown:
        raise InputError(f"{name}.{unknown[0]}", t[unknown[0]],
                         hint(unknown[0], ("dist", pa, pb), "key", context=f" for dist = {dist!r}"))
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
    if "concentration" not in value:
        raise InputError(f"{name}.concentration", None, "required")
    c = _number(f"{name}.concentration", value["concentration"])
    if not c > 0:
        raise InputError(f"{name}.concentration", c, "must be > 0 (inf: no uncertainty)")
    alpha = np.where(base > 0, c * base, 0.0) if math.isfinite(c) else np.where(base > 0, np.inf, 0.0)
    return alpha, f"concentration {c:g}"


def parse_psa(data: Mapping[str, Any], case: MaintenanceCase) -> PSASpec:
    """The :class:`PSASpec` of a config's tables ``data`` (the whole TOML) for its ``case``.

    Raises :class:`InputError` naming the key (``psa.costs.corrective.low``, ...) for every bad value,
    and when the section is missing or declares no uncertain input.
    """
    problem = case.problem
    if PSA.name not in data:
        raise InputError("psa", None, "the config has no [psa] section: declare the uncertain inputs (docs/psa.md)")
    t = PSA.check(data[PSA.name])
    fit = read_fit(data, case)  # [fit] counts (canonical order), written by cbm fit
    source: dict[str, str] = {}
    P_alpha = None
    if "transition" in t:
        n, m = problem.n_states, problem.n_alive
        counts = fit.get("transition_counts")
        if counts is not None:
            counts = counts[:m]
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
        counts = fit.get("confusion_counts")
        Z_alpha, source["observation"] = _dirichlet_table(
            "psa.observation", t["observation"], Z, problem.alive, src.labels, counts, "fit.confusion_counts")
    costs_t = t.get("costs", {})
    if not isinstance(costs_t, dict):
        raise InputError("psa.costs", costs_t, "must be a table of cost distributions")
    costs = tuple(_cost(k, costs_t[k]) for k in COST_KEYS if k in costs_t)
    for c in costs:
        if c.key == "operating" and not np.any(problem.operating > 0):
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
            v = prob.c_p if c.key == "preventive" else prob.operating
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
    """What each draw computes (see :class:`analysis.sweeps.grid.SweepSettings` for the shared fields).

    ``mc_cycles``: Monte Carlo cycles of the base POMDP policy under each draw.
    """

    pomdp: bool = True
    rel_gap: float = 0.01
    time_limit: float = 20.0
    tau_max: int = 30
    mc_cycles: int = 200_000
    seed: int = 0

    def __post_init__(self) -> None:
        self.sweep(0)  # validates the shared fields
        if int(self.mc_cycles) < 2:
            raise InputError("--mc-cycles", self.mc_cycles, "must be >= 2")

    def sweep(self, seed: int) -> SweepSettings:
        return SweepSettings(pomdp=self.pomdp, rel_gap=self.rel_gap, time_limit=self.time_limit,
                             tau_max=self.tau_max, seed=seed)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class BaseCase:
    """The decisions taken on the base case: each family's optimal policy and the POMDP policy.

    ``row`` is the base case's own evaluation (:func:`analysis.sweeps.grid.evaluate_point` columns plus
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
    from analysis.sweeps import decision_calls as core

    st = settings.sweep(0)
    prob = apply_params(problem, {})  # the problem exactly as evaluate_point sees it
    solver_ss = np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, STREAMS["solver"]))
    row = evaluate_point(prob, src.bank, {}, SweepSettings(**{**st.to_dict(), "pomdp": False}), solver_ss)
    res = None
    if settings.pomdp:
        res = core.pomdp(prob, src.bank, st, solver_ss, _observation(src))
        row.update(g_pomdp=float(res.upper), pomdp_lower=float(res.lower), pomdp_rel_gap=float(res.rel_gap),
                   pomdp_status=str(res.status.value), pomdp_iter=int(res.n_iter))
    row["g_RTF"] = _objective(prob, evaluate(MaintenanceCase(prob, src), "rtf").iloc[0])
    row["param_RTF"] = math.nan
    for k in ("winner", "best_heuristic", "g_best_heuristic", "seconds"):
        row.pop(k, None)
    return row, res, prob


def _objective(problem: CBMProblem, row: Any) -> float:
    """The objective of an evaluation row: the cost rate, or the expected discounted cost."""
    return float(row["cost_rate"] if problem.discount is None else row["value"])


def base_case(case: MaintenanceCase, settings: PSASettings) -> BaseCase:
    """Optimise every family (and solve the POMDP) on the base case: the fixed decisions."""
    if settings.pomdp and case.problem.discount is not None:
        raise InputError("--pomdp", True, "the per-draw POMDP solver (as in cbm sweep) is average-cost; for a "
                         "discounted problem use --no-pomdp")
    row, res, _ = _evaluate(case.problem, case.source, settings, as_seed_sequence(settings.seed))
    pol = {"TBR": TBR(int(row["param_TBR"])), "TBI": TBI(int(row["param_TBI"])), "CBR0": CBR0(),
           "CBR1": CBR1(float(row["param_CBR1"])), "CBR2": CBR2(float(row["param_CBR2"])),
           "RTF": RunToFailure()}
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
    drawn = MaintenanceCase(prob, src)
    fixed = evaluate(drawn, list(base.policies.values()))
    for fam, (_, ev) in zip(base.policies, fixed.iterrows(), strict=True):
        row[f"f_{fam}"] = _objective(prob, ev)
    row["f_POMDP"] = row["f_POMDP_hw"] = math.nan
    if base.pomdp is not None:
        ev = evaluate(drawn, base.pomdp, "mc", cycles=int(settings.mc_cycles), seed=mc_seed(settings.seed)).iloc[0]
        head = "cost_rate" if prob.discount is None else "value"
        row["f_POMDP"], row["f_POMDP_hw"] = float(ev[head]), float(ev[f"{head}_half_width"])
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
        obs.update(source=b.source, n=b.n, digest=bank_digest(b), encoder=src.encoder, smoothing=src.smoothing)
    obs["labels"] = list(src.labels)
    return {"kind": "psa", "problem": case.problem.to_dict(), "observation": obs, "psa": spec.to_dict(),
            "settings": settings.to_dict()}


def run_psa(case: MaintenanceCase, spec: PSASpec, n_draws: int, store: str | os.PathLike | None = None,
            settings: PSASettings | None = None, *, workers: int | None = 1, scheduler: str | None = None,
            progress: bool = True, base: BaseCase | None = None, executor: Any = None) -> PSAResult:
    """Evaluate draws ``0..n_draws-1`` (:func:`evaluate_draw`) on the sweep runner; rows kept in ``store``.

    The base case is optimised first (in this process); draws already in ``store`` are not recomputed.
    ``workers``/``scheduler``/``executor`` as :func:`analysis.sweeps.runner.run_points`.
    """
    from analysis.sweeps.runner import check_size, run_points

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
