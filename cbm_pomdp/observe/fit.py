"""Fitting a case's transition matrix (and confusion matrix, inspection quality) from a maintenance log, with
bootstrap CIs.

:func:`fit_logs` runs the multi-start EM of :mod:`cbm_pomdp.observe.estimation` on a validated log
(:mod:`cbm_pomdp.observe.logs`), starting from the structure config's transition matrix (its zeros
are the transitions that cannot happen, its positive entries the first start). The uncertainty of
every estimated entry comes from the **nonparametric bootstrap over assets**: resample ``B`` times
the log's assets with replacement (all cycles of a drawn asset together, since an asset's cycles
share its conditions), refit from near the estimate (one EM run from ``0.9 * estimate + 0.1 *
even rows``: warm, but off the boundary, since EM keeps a zero where it starts), and take the
percentile interval ``[q_(1-level)/2, q_(1+level)/2]`` of each entry over the resamples. The inspection
quality (``fit_detect``: the false-alarm and detection probabilities) is fitted the same way; EM keeps a
probability of 0 or 1 where it starts, so its start is the structure's value pulled towards 1/2 by
:data:`WARM_MIX` (a perfect inspection starts at 0.05 and 0.95). Resample ``b`` draws
from the ``b``-th :func:`cbm_common.spawn` child of the bootstrap seed, so the result is the same for
any number of worker processes.

:func:`fitted_config` writes the result back as a complete config (``docs/fitting.md``): the structure
with the fitted matrices and a ``[fit]`` section (:data:`FIT`), the record of the fit, which
:func:`cbm_pomdp.case.load_case` ignores and :func:`read_fit` checks: counts are expected numbers of
transitions (or of observations, inspections) over the log, intervals are probabilities, every
matrix follows the user's order of ``[model] states`` (``[fit] states``).
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cbm_common import InputError, as_generator, spawn
from cbm_common.config import Section
from cbm_common.memory import require_memory
from cbm_common.progress import progress_bar
from cbm_pomdp.model import CBMProblem, number_matrix
from cbm_pomdp.observe.estimation import EMResult, ImpossibleHistory, estimate_transition
from cbm_pomdp.observe.logs import MaintenanceLog
from cbm_pomdp.observe.source import ObservationSource

__all__ = ["FIT", "FitResult", "Structure", "check_fit_confusion", "check_fit_detect", "fit_logs", "fitted_config",
           "read_fit"]

#: Weight of the even start in a bootstrap resample's start ``(1 - w) * estimate + w * even``.
WARM_MIX = 0.1
#: Most EM starts: each is a full EM run, and a few tens already find the same optimum on real logs.
MAX_STARTS = 1000
#: Most bootstrap resamples: each is a warm EM run; a 95 % percentile interval is stable to a few
#: per mille of its width from about 2,000 on, so 100,000 is far beyond any use and bounds the run.
MAX_BOOTSTRAP = 100_000

#: The counts of a ``[fit]`` section (integers >= 0), and its other keys (:func:`fitted_config`).
_FIT_COUNTS = ("n_assets", "n_cycles", "n_steps", "n_corrective", "n_preventive", "n_defect", "n_running",
               "bootstrap", "em_iterations", "best_start", "seed")
#: The ``[fit]`` section of a config file, written by :func:`fitted_config`, checked by :func:`read_fit`.
FIT = Section("fit", ("logs", "states", "log_likelihood", *_FIT_COUNTS[:7], "starts", "best_start",
                      "em_iterations", "converged", "bootstrap", "seed", "level", "transition_counts",
                      "transition_lo", "transition_hi", "confusion_counts", "confusion_lo", "confusion_hi",
                      "inspection_counts", "detection_lo", "detection_hi"))


@dataclass(frozen=True, eq=False)
class FitResult:
    """An EM fit of a log with its bootstrap (arrays in canonical state order).

    Attributes
    ----------
    problem:
        The structure's problem with the fitted transition matrix.
    em:
        The multi-start EM result on the whole log.
    emission:
        ``(m, K)`` the observation matrix used (fitted when ``fit_confusion``).
    fit_confusion:
        Whether Z was fitted.
    boot_transition, boot_emission:
        ``(B, n, n)`` and ``(B, m, K)`` (or ``None``) the estimates of each bootstrap resample.
    level:
        Level of the percentile intervals.
    lo, hi, emission_lo, emission_hi:
        The intervals of each entry of P and Z (``emission_*`` ``None`` unless fitted); with ``B = 0``
        they are the estimate itself.
    n_assets, n_cycles, n_steps, censoring:
        Size of the log and how its cycles end (:meth:`MaintenanceLog.censoring`).
    starts, bootstrap, seed, logs:
        The settings and the log's file name.
    labels:
        The observation labels (the columns of Z).
    given_states:
        The structure's ``[model] states`` in the user's order (the order of the written matrices).
    fit_detect:
        Whether the inspection quality was fitted.
    boot_detect:
        ``(B, m)`` the inspection quality of each bootstrap resample (``None`` unless fitted).
    detect_lo, detect_hi:
        The intervals of the false-alarm and detection probabilities (``None`` unless fitted).
    """

    problem: CBMProblem
    em: EMResult
    emission: np.ndarray
    fit_confusion: bool
    boot_transition: np.ndarray
    boot_emission: np.ndarray | None
    level: float
    lo: np.ndarray
    hi: np.ndarray
    emission_lo: np.ndarray | None
    emission_hi: np.ndarray | None
    n_assets: int
    n_cycles: int
    n_steps: int
    censoring: dict[str, int] = field(default_factory=dict)
    starts: int = 1
    bootstrap: int = 0
    seed: int = 0
    logs: str = "logs"
    labels: tuple[str, ...] = ()
    given_states: tuple[str, ...] = ()
    fit_detect: bool = False
    boot_detect: np.ndarray | None = None
    detect_lo: np.ndarray | None = None
    detect_hi: np.ndarray | None = None

    @property
    def log_likelihood(self) -> float:
        return self.em.final_log_likelihood

    @property
    def transition(self) -> np.ndarray:
        """``(n, n)`` the estimate (canonical order), as written to the fitted config."""
        return self.problem.transition

    @property
    def detect(self) -> np.ndarray:
        """``(m,)`` the inspection quality (false alarm, then detection per degraded state): the fitted
        one with ``fit_detect``, else the structure's."""
        return self.problem.detection


class Structure(Protocol):
    """What a fit reads of a case: its problem and its observations (a
    :class:`~cbm_pomdp.case.MaintenanceCase` is one; this module sits below ``case``, so it names only these)."""

    problem: CBMProblem
    source: ObservationSource


def check_fit_confusion(case: Structure) -> None:
    """Refuse to fit Z unless the observations are a confusion matrix (the matrix the fit replaces)."""
    if case.source.kind != "confusion":
        raise InputError("fit_confusion", True, f'needs [observation] kind = "confusion" (this config\'s '
                         f'observations: {case.source.kind})')


def check_fit_detect(log: MaintenanceLog) -> None:
    """Refuse to fit the inspection quality from a log without inspection outcomes."""
    if not np.any(log.histories.inspection >= 0):
        raise InputError("fit_detect", True, f"{log.source} records no inspection outcome (clean or defect), so it "
                         "says nothing about the inspection quality")


def _refit(args: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One bootstrap resample (a worker's task): asset multiplicities -> cycle weights -> warm EM."""
    hist, Z, start, asset, n_assets, ss, fit_z, fit_d, max_iter, tol = args
    draw = as_generator(ss).integers(0, n_assets, n_assets)
    weights = np.bincount(draw, minlength=n_assets)[asset].astype(float)
    # a resample of a possible log stays possible: its cycles are the log's
    em = estimate_transition(hist, Z, start=start, max_iter=max_iter, tol=tol, fit_emission=fit_z,
                             fit_detect=fit_d, weights=weights)
    return np.asarray(em.transition), np.asarray(em.emission), np.asarray(em.detect)


def fit_logs(
    log: MaintenanceLog,
    case: Structure,
    *,
    n_starts: int = 5,
    bootstrap: int = 200,
    level: float = 0.90,
    fit_confusion: bool = False,
    fit_detect: bool = False,
    seed: int = 0,
    workers: int = 1,
    max_iter: int = 1000,
    tol: float = 1e-9,
    progress: bool = True,
) -> FitResult:
    """Fit P (and Z with ``fit_confusion``, the inspection quality with ``fit_detect``) of ``case`` to
    ``log`` (module docstring).

    Parameters
    ----------
    log:
        The validated log, over ``case.problem``'s states.
    case:
        The structure: its transition's zeros are kept, its positive entries are EM's first start;
        its observation model gives Z (the start of Z with ``fit_confusion``, which needs a confusion
        matrix: ``[observation] kind = "confusion"``).
    n_starts:
        EM starts (the structure's matrix and ``n_starts - 1`` random ones).
    fit_detect:
        Also fit the false-alarm and detection probabilities (needs inspection outcomes in the log);
        the structure's ``[inspection]`` values, pulled towards 1/2, are EM's first start.
    bootstrap:
        Bootstrap resamples ``B`` (0: no intervals).
    level:
        Level of the percentile intervals, in (0, 1).
    seed:
        Seed: its first child seeds the random starts, its second the resamples.
    workers:
        Processes for the bootstrap (the result does not depend on it).
    """
    if isinstance(n_starts, bool) or not 1 <= int(n_starts) <= MAX_STARTS:
        raise InputError("starts", n_starts, f"must be an integer in [1, {MAX_STARTS:,}] (each start is a whole "
                         "EM run)")
    if isinstance(bootstrap, bool) or not 0 <= int(bootstrap) <= MAX_BOOTSTRAP:
        raise InputError("bootstrap", bootstrap, f"must be an integer in [0, {MAX_BOOTSTRAP:,}] (each resample is "
                         "an EM run; a percentile interval is stable from about 2,000)")
    if not 0.0 < float(level) < 1.0:
        raise InputError("level", level, "must lie in (0, 1)")
    if int(workers) < 1:
        raise InputError("workers", workers, "must be an integer >= 1")
    if fit_confusion:
        check_fit_confusion(case)
    if fit_detect:
        check_fit_detect(log)
    problem = case.problem
    d_start = _off_boundary(problem.detection) if fit_detect else None
    Z = np.asarray(case.source.observation_model().Z, dtype=float)
    n = problem.n_states  # the resamples' estimates are kept (P, Z, detection), three copies at most
    require_memory(3.0 * int(bootstrap) * (n * n + Z.size + n) * 8.0, None, "bootstrap", bootstrap,
                   f"{int(bootstrap):,} bootstrap estimates of {n} states")
    seed_starts, seed_boot = spawn(seed, 2)
    try:
        em = estimate_transition(log.histories, Z, start=problem, max_iter=max_iter, tol=tol, detect=d_start,
                                 fit_emission=fit_confusion, fit_detect=bool(fit_detect), n_starts=int(n_starts),
                                 seed=seed_starts)
    except ImpossibleHistory as exc:
        row = int(log.rows[exc.cycle, exc.step - 1])
        a = log.assets[int(log.asset[exc.cycle])]
        raise InputError(f"{log.source} row {row} (header = row 1)", f"asset {a}, cycle {int(log.cycle[exc.cycle])}, "
                         f"step {exc.step}", "impossible under the structure config: a transition its zero pattern "
                         "forbids, or an observation or inspection outcome of probability 0") from None
    try:
        fitted = problem.replace(transition=_clean_rows(em.transition, problem.n_alive),
                                 **({"detection": np.clip(em.detect, 0.0, 1.0)} if fit_detect else {}))
    except InputError as exc:
        raise InputError("logs", log.source, f"the fitted chain is not a valid model ({exc}); the log holds too "
                         "little about some state (no failure from it?)") from None
    B = int(bootstrap)
    # the resamples start near the estimate, pulled off the boundary: an entry the estimate drove to 0 (an
    # allowed transition never seen) would otherwise stay 0 in every resample (EM keeps zeros)
    m = problem.n_alive
    P0 = np.array(fitted.transition)
    P0[:m] = (1 - WARM_MIX) * P0[:m] + WARM_MIX * _flat(problem.transition[:m] > 0)
    Z0 = np.asarray(em.emission)
    if fit_confusion:
        Z0 = (1 - WARM_MIX) * Z0 + WARM_MIX * _flat(Z > 0)
    d0 = _off_boundary(em.detect) if fit_detect else problem.detection
    warm = problem.replace(transition=P0, detection=d0)
    tasks = [(log.histories, Z0, warm, log.asset, log.n_assets, ss, fit_confusion, bool(fit_detect), max_iter, tol)
             for ss in spawn(seed_boot, B)]
    results: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    bar = progress_bar(total=B, enabled=progress, desc="bootstrap", unit="resample")
    try:
        if int(workers) == 1 or B < 2:
            for t in tasks:
                results.append(_refit(t))
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=min(int(workers), os.cpu_count() or 1)) as pool:
                for r in pool.map(_refit, tasks, chunksize=max(1, B // (4 * int(workers)))):
                    results.append(r)
                    bar.update(1)
    finally:
        bar.close()
    boot_p = np.array([r[0] for r in results]) if results else np.zeros((0, n, n))
    boot_z = (np.array([r[1] for r in results]) if results else np.zeros((0, *Z.shape))) if fit_confusion else None
    boot_d = (np.array([r[2] for r in results]) if results else np.zeros((0, m))) if fit_detect else None
    q = [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
    if B:
        lo, hi = np.quantile(boot_p, q, axis=0)
        zlo, zhi = np.quantile(boot_z, q, axis=0) if fit_confusion else (None, None)
        dlo, dhi = np.quantile(boot_d, q, axis=0) if fit_detect else (None, None)
    else:
        lo = hi = np.asarray(em.transition)
        zlo = zhi = np.asarray(em.emission) if fit_confusion else None
        dlo = dhi = np.asarray(fitted.detect) if fit_detect else None
    return FitResult(fitted, em, np.asarray(em.emission), bool(fit_confusion), boot_p, boot_z, float(level),
                     lo, hi, zlo, zhi, log.n_assets, log.n_cycles, log.n_steps, log.censoring(), int(n_starts), B,
                     int(seed), log.source, tuple(case.source.labels),
                     tuple(problem.given_states), bool(fit_detect), boot_d, dlo, dhi)


def _off_boundary(detect: np.ndarray) -> np.ndarray:
    """Probabilities pulled towards 1/2 by :data:`WARM_MIX` (EM keeps a 0 or a 1 where it starts)."""
    return (1 - WARM_MIX) * np.asarray(detect, dtype=float) + WARM_MIX * 0.5


def _flat(support: np.ndarray) -> np.ndarray:
    """Rows spread evenly over their allowed entries."""
    S = np.asarray(support, dtype=float)
    return S / S.sum(axis=1, keepdims=True)


def _clean_rows(P: np.ndarray, m: int) -> np.ndarray:
    """Rows renormalised against round-off (the config reader checks sums to 1e-9)."""
    out = np.array(P, dtype=float)
    out[:m] /= out[:m].sum(axis=1, keepdims=True)
    return out


def _given(fit: FitResult, M: np.ndarray, rows_alive: bool = False, cols: bool = True) -> list:
    """A canonical-order matrix in the user's order of ``[model] states`` (rows: all or the alive ones)."""
    problem = fit.problem
    order = fit.given_states or problem.states
    given = [s for s in order if not rows_alive or s not in problem.failed]
    ri = [problem.states.index(s) for s in given]
    ci = [problem.states.index(s) for s in order] if cols else list(range(M.shape[1]))
    return np.asarray(M)[np.ix_(ri, ci)].tolist()


def fitted_config(fit: FitResult, structure: Mapping[str, Any], structure_path: str | Path | None = None,
                  out_path: str | Path | None = None) -> dict[str, Any]:
    """The structure config (its TOML tables, or the :class:`~cbm_common.config.ConfigDocument` read from
    it) with the fitted matrices and a ``[fit]`` section (write it with :func:`cbm_common.config.dumps`).

    Matrices are in the order of the structure's ``[model] states`` (rows and columns of P; rows of
    the confusion matrix). ``transition_counts`` are the expected transitions of the last E-step (zero
    rows for the failed states, which are absorbing and not estimated); ``transition_lo/hi`` the
    percentile interval (a failed row's is its fixed row). A relative ``[observation] bank`` path is
    rewritten relative to ``out_path``'s folder so that the written file still finds it.
    """
    out = {name: copy.deepcopy(table) for name, table in structure.items()}
    p = fit.problem
    model = out.setdefault("model", {})
    model["transition"] = _given(fit, fit.problem.transition)
    obs = out.get("observation")
    if isinstance(obs, dict) and isinstance(obs.get("bank"), str) and structure_path and out_path:
        bank = Path(obs["bank"])
        if not bank.is_absolute():
            target = (Path(structure_path).parent / bank).resolve()
            obs["bank"] = os.path.relpath(target, Path(out_path).resolve().parent)
    sec: dict[str, Any] = {
        "logs": fit.logs,
        "states": list(fit.given_states or p.states),
        "log_likelihood": fit.log_likelihood,
        "n_assets": fit.n_assets,
        "n_cycles": fit.n_cycles,
        "n_steps": fit.n_steps,
        "n_corrective": fit.censoring.get("corrective", 0),
        "n_preventive": fit.censoring.get("preventive", 0),
        "n_defect": fit.censoring.get("defect", 0),
        "n_running": fit.censoring.get("running", 0),
        "starts": fit.starts,
        "best_start": fit.em.best_start,
        "em_iterations": fit.em.n_iter,
        "converged": bool(fit.em.converged),
        "bootstrap": fit.bootstrap,
        "seed": fit.seed,
        "level": fit.level,
        "transition_counts": _given(fit, fit.em.counts),
        "transition_lo": _given(fit, fit.lo),
        "transition_hi": _given(fit, fit.hi),
    }
    if fit.fit_confusion:
        o = out.setdefault("observation", {})
        matrix = _given(fit, fit.emission, rows_alive=True, cols=False)
        if isinstance(o.get("matrix"), dict):
            alive = [s for s in (fit.given_states or p.states) if s not in p.failed]
            o["matrix"] = dict(zip(alive, matrix, strict=True))
        else:
            o["matrix"] = matrix
        sec["confusion_counts"] = _given(fit, fit.em.emission_counts, rows_alive=True, cols=False)
        sec["confusion_lo"] = _given(fit, fit.emission_lo, rows_alive=True, cols=False)
        sec["confusion_hi"] = _given(fit, fit.emission_hi, rows_alive=True, cols=False)
    if fit.fit_detect:
        alive = [s for s in (fit.given_states or p.states) if s not in p.failed]
        canon = [p.states.index(s) for s in alive]  # the alive states' canonical indices = detect's
        det = {s: float(fit.detect[i]) for s, i in zip(alive, canon, strict=True)}
        out["inspection"] = {"detection": {s: v for s, v in det.items() if s != p.new}, "false_alarm": det[p.new]}
        sec["inspection_counts"] = {s: [float(x) for x in fit.em.detect_counts[i]] for s, i in
                                    zip(alive, canon, strict=True)}
        sec["detection_lo"] = {s: float(fit.detect_lo[i]) for s, i in zip(alive, canon, strict=True)}
        sec["detection_hi"] = {s: float(fit.detect_hi[i]) for s, i in zip(alive, canon, strict=True)}
    out["fit"] = sec
    return out


def read_fit(data: Mapping[str, Any], case: Structure) -> dict[str, Any]:
    """The checked ``[fit]`` section of a config (``data``: the whole parsed file) for its ``case``;
    ``{}`` when the file has none.

    Scalars keep their TOML values; the matrices become arrays in the **canonical** state order (as
    :class:`FitResult`'s): ``transition_*`` ``(n, n)``, ``confusion_*`` ``(m, K)`` over the case's labels;
    ``inspection_counts`` ``(m, 2)`` (clean, defect), ``detection_lo/hi`` ``(m,)`` in the alive states'
    order. Every error names its key (``fit.transition_counts[new][worn]``, ``fit.level``).
    """
    if FIT.name not in data:
        return {}
    t = FIT.check(data[FIT.name])
    p = case.problem
    given = list(p.given_states)
    if "states" in t and not (isinstance(t["states"], list) and all(isinstance(x, str) for x in t["states"])):
        raise InputError("fit.states", t["states"], "must be a list of state names")
    if "states" in t and t["states"] != given:
        raise InputError("fit.states", t["states"], f"the [fit] matrices follow these states, but [model] lists "
                         f"{', '.join(given)} (fit again, or list them in the same order)")
    out: dict[str, Any] = {}
    for key, value in t.items():
        name = f"fit.{key}"
        if key in ("logs",) and not isinstance(value, str):
            raise InputError(name, value, "must be a file name")
        elif key == "converged" and not isinstance(value, bool):
            raise InputError(name, value, "must be true or false")
        elif key in _FIT_COUNTS or key == "starts":
            low = 1 if key == "starts" else 0
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise InputError(name, value, f"must be an integer >= {low}")
        elif key == "log_likelihood":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(name, value, "must be a finite number")
        elif key == "level":
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
                raise InputError(name, value, "must lie in (0, 1)")
        out[key] = value
    alive_given = [s for s in given if s not in p.failed]
    rows = {"transition": (given, list(p.states), given, list(p.states)),
            "confusion": (alive_given, list(p.alive), list(case.source.labels), list(case.source.labels))}
    for kind, (rnames, rcanon, cnames, ccanon) in rows.items():
        for part in ("counts", "lo", "hi"):
            key = f"{kind}_{part}"
            if key not in t:
                continue
            M = number_matrix(f"fit.{key}", t[key])
            if M.shape != (len(rnames), len(cnames)):
                raise InputError(f"fit.{key}", list(M.shape), f"must be {len(rnames)}x{len(cnames)}: rows "
                                 f"{', '.join(rnames)}; columns {', '.join(cnames)}")
            hi = math.inf if part == "counts" else 1.0
            bad = np.argwhere(~(np.isfinite(M) & (M >= 0) & (M <= hi)))
            if bad.size:
                i, j = bad[0]
                raise InputError(f"fit.{key}[{rnames[i]}][{cnames[j]}]", float(M[i, j]),
                                 "counts must be finite and >= 0" if part == "counts" else "must lie in [0, 1]")
            out[key] = M[np.ix_([rnames.index(s) for s in rcanon], [cnames.index(c) for c in ccanon])]
        lo, hi = out.get(f"{kind}_lo"), out.get(f"{kind}_hi")
        if lo is not None and hi is not None and np.any(lo > hi + 1e-12):
            i, j = np.argwhere(lo > hi + 1e-12)[0]
            raise InputError(f"fit.{kind}_lo[{rcanon[i]}][{ccanon[j]}]", float(lo[i, j]),
                             f"must be <= {kind}_hi there ({hi[i, j]:g})")
    for key, width, hi in (("inspection_counts", 2, math.inf), ("detection_lo", 0, 1.0), ("detection_hi", 0, 1.0)):
        if key not in t:
            continue
        table = t[key]
        if not isinstance(table, dict):
            raise InputError(f"fit.{key}", table, "must be a table {state = ...} over the non-failed states")
        for s in table:
            if s not in p.alive:
                raise InputError(f"fit.{key}.{s}", table[s], f"not a non-failed state (states: {', '.join(p.alive)})")
        vals = []
        for s in p.alive:
            if s not in table:
                raise InputError(f"fit.{key}.{s}", None, "missing state")
            v = table[s]
            if width:
                if not (isinstance(v, list) and len(v) == width and all(_count(x, hi) for x in v)):
                    raise InputError(f"fit.{key}.{s}", v, "must be [clean, defect]: expected counts >= 0")
            elif not _count(v, hi):
                raise InputError(f"fit.{key}.{s}", v, "must be a probability in [0, 1]")
            vals.append(v)
        out[key] = np.array(vals, dtype=float)
    return out


def _count(x: Any, hi: float) -> bool:
    """A finite number in ``[0, hi]`` (booleans are not numbers)."""
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x) and 0 <= x <= hi
