"""Named studies. :func:`reproduce` is the product's main job: the paper's whole case study, end to end.

Pipeline of :func:`reproduce` (every stage through the stages' Python APIs)::

    simulate    paper-train (section 4.1), paper-test, and a held-out 'random' set with several
                signals per defect (the decision bank; defect ids make defect-persistent draws possible)
    train       the Table-2 CNN (diagnostics.train.fit)
    diagnose    MC-dropout posteriors of the test set (confusion matrix, posterior bars) and of the
                held-out set: the posterior bank the decision layer draws its observations from
    optimise    tau of TBR and TBI (integer search), eta of CBR1 and CBR2 (exact search over the
                bank's breakpoints), each with its whole cost curve
    evaluate    every policy exactly (absorbing chain) and by Monte Carlo (95 % CI), i.i.d. draws
    solve       the POMDP optimum (point-based, with lower/upper bounds), the belief-grid LP lower
                bound, and the oracle (perfect information, a lower bound on every policy)
    report      Table 3 rebuilt, bounds, "where each heuristic loses money", figures, report.html,
                report.md, tables as CSV and Parquet, summary.json

Output directory and failure policy
-----------------------------------
Everything is built in a temporary sibling directory ``.<out>.tmp-*/`` (the report in ``new/``,
working files in ``scratch/``) and swapped onto ``out_dir`` with one rename only when the whole run
succeeded (:func:`analysis.output.staging.staged_dir`). A failed or interrupted run leaves ``out_dir`` as
it was (a previous report stays intact) and removes the temporary directory; what a killed run left
(``.<out>.tmp-*``, or a previous report in ``.<out>.old-*`` where the file system cannot swap two
directories) is recovered or removed by the next run on the same ``out_dir``. A run holds the lock
``.<out>.lock`` beside ``out_dir``: a second run on the same ``out_dir`` is refused, naming the
first one's pid. ``out_dir`` may be missing, an empty directory, or a previous ``cbm reproduce``
output (recognised by its ``summary.json``); any other existing path is refused up front with
:class:`~cbm_common.InputError`, before any work.

Extension point: extra studies
------------------------------
``reproduce(..., extra_studies=(study, ...))`` adds sections to the report. Each entry is either a
ready :class:`~analysis.output.render.ReportSection` or a callable ``study(ctx: StudyContext)`` that
returns a ``ReportSection`` or a sequence of them. The context holds the problem, the posterior bank
and test-set posteriors of this run, the trained model, the run's seed and configuration, the
computed tables and a scratch directory ``ctx.work_dir`` for figures (copied into
``figures/`` by the report writer). Its tables are saved under ``tables/`` like the built-in ones.
Extra studies run after the built-in stages, each as one progress stage named by the study's
``__name__`` (or the section title). The studies beyond the paper are registered by name in
:data:`NAMED_STUDIES` (``cbm reproduce --study sensor --study correlation ...``).

Monte Carlo
-----------
All policies are simulated with the same seed (common random numbers); every Monte Carlo figure
carries its 95 % half-width (ratio estimator, delta method; :mod:`cbm_pomdp.evaluation.montecarlo`).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.progress import StageProgress
from analysis.output.render import ReportSection
from analysis.output.staging import OutputKind, check_output_dir, staged_dir
from analysis.studies import reproduce_report as rp
from analysis.studies import reproduce_stages as st
from analysis.studies.paper import PAPER_TABLE3, SUMMARY_KIND
from cbm_common import InputError
from cbm_pomdp import CBMProblem, PosteriorBank

__all__ = [
    "NAMED_STUDIES",
    "PAPER_TABLE3",
    "ReproduceConfig",
    "ReproduceResult",
    "StudyContext",
    "REPRODUCE_OUTPUT",
    "named_study",
    "reproduce",
]

#: The report directory of ``cbm reproduce``.
REPRODUCE_OUTPUT = OutputKind("cbm reproduce output", SUMMARY_KIND)

#: An entry of ``extra_studies``: a ReportSection or a callable(StudyContext) returning section(s).
ReportSectionLike = Any

#: Named extra studies for ``cbm reproduce --study NAME``: ``name -> "module:function"`` of a callable
#: ``study(StudyContext) -> ReportSection`` (imported only when asked for).
NAMED_STUDIES: Mapping[str, str] = {
    "sensor": "analysis.studies.sensor:sensor_study",
    "correlation": "analysis.studies.correlation:correlation_study",
    "uq": "analysis.studies.uq:uq_study",
    "unknown-p": "analysis.studies.unknown_p:unknown_p_study",
}


def named_study(name: str) -> Callable[[StudyContext], Any]:
    """The extra study registered as ``name`` in :data:`NAMED_STUDIES`."""
    import importlib

    key = str(name).strip().lower()
    if key not in NAMED_STUDIES:
        raise InputError("--study", name, f"unknown study (known: {', '.join(NAMED_STUDIES)})")
    module, func = NAMED_STUDIES[key].split(":")
    try:
        return getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError):
        raise InputError("--study", name, f"study {NAMED_STUDIES[key]} is not available in this build") from None


@dataclass(frozen=True)
class ReproduceConfig:
    """Sizes of one :func:`reproduce` run. Presets: :meth:`default`, :meth:`quick`, :meth:`tiny`.

    Attributes
    ----------
    name:
        Preset name, shown in the report.
    n_train, n_test:
        ``None``: the paper's protocols ``paper-train`` (270 signals) and ``paper-test`` (60);
        an integer: a ``random`` set of that size instead (smaller runs).
    n_bank, signals_per_defect:
        Size of the held-out ``random`` set that becomes the decision bank, and signals per defect.
    duration_s:
        Signal length (s); ``None``: the simulator's default.
    max_epochs, patience:
        CNN training limits (early stopping on a grouped validation split).
    mc_passes:
        MC-dropout passes K per posterior.
    mc_cycles:
        Monte Carlo renewal cycles per policy.
    rel_gap, time_limit:
        Stopping rule of the point-based POMDP solver (relative gap; a safety time limit in seconds).
        A run is reproducible from its seed when the solver stops at the gap (status ``converged``);
        a stop at the time limit depends on the machine's speed and is reported as ``time_limit``.
    grid_resolution:
        Freudenthal grid resolution m of the LP lower bound.
    tau_max:
        Largest period searched for TBR and TBI.
    """

    name: str = "default"
    n_train: int | None = None
    n_test: int | None = None
    n_bank: int = 600
    signals_per_defect: int = 5
    duration_s: float | None = None
    max_epochs: int = 150
    patience: int = 25
    mc_passes: int = 100
    mc_cycles: int = 400_000
    rel_gap: float = 1e-3
    time_limit: float = 120.0
    grid_resolution: int = 20
    tau_max: int = 15

    @classmethod
    def default(cls) -> ReproduceConfig:
        """The paper's protocol: what ``cbm reproduce`` runs (under 10 minutes on 2 cores)."""
        return cls()

    @classmethod
    def quick(cls) -> ReproduceConfig:
        """Same pipeline, smaller sets, fewer epochs and cycles (``cbm reproduce --quick``, under 2 min)."""
        return cls(name="quick", duration_s=0.5, n_bank=160, signals_per_defect=4, max_epochs=25, patience=8,
                   mc_passes=30, mc_cycles=100_000, rel_gap=5e-3, time_limit=60.0, grid_resolution=10)

    @classmethod
    def tiny(cls) -> ReproduceConfig:
        """A seconds-long configuration for tests (numbers are not meaningful)."""
        return cls(name="tiny", n_train=64, n_test=24, n_bank=48, signals_per_defect=3, duration_s=0.25,
                   max_epochs=3, patience=2, mc_passes=8, mc_cycles=5_000, rel_gap=5e-2,
                   time_limit=60.0, grid_resolution=4, tau_max=8)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class StudyContext:
    """What an extra study gets from :func:`reproduce` (see the module docstring)."""

    problem: CBMProblem
    bank: PosteriorBank
    test_bank: PosteriorBank | None
    model: Any
    seed: int
    config: ReproduceConfig
    tables: Mapping[str, pd.DataFrame]
    work_dir: Path
    progress: bool = True


@dataclass(frozen=True, eq=False)
class ReproduceResult:
    """The outcome of :func:`reproduce`.

    Attributes
    ----------
    out_dir:
        The report directory.
    table3:
        The paper's Table 3 rebuilt: one row per policy, exact and Monte Carlo figures side by side,
        the paper's own numbers (``paper_*``; NaN where the paper has none).
    bounds:
        The POMDP optimum with its bounds, the grid LP lower bound and the oracle.
    excess:
        Where each heuristic loses money: excess cost per step over the POMDP optimum, by cost kind.
    tau_curves, eta_curves:
        Exact cost rate against tau (TBR, TBI) and against eta (CBR1, CBR2).
    diagnostics:
        Test-set metrics of the CNN (accuracy, recall per class, NLL, Brier, ECE).
    timings:
        Wall time of every stage (s).
    summary:
        The content of ``summary.json``.
    files:
        ``relative name -> path`` of every file written.
    """

    out_dir: Path
    table3: pd.DataFrame
    bounds: pd.DataFrame
    excess: pd.DataFrame
    tau_curves: pd.DataFrame
    eta_curves: pd.DataFrame
    diagnostics: pd.DataFrame
    timings: pd.DataFrame
    summary: Mapping[str, Any] = field(default_factory=dict)
    files: Mapping[str, Path] = field(default_factory=dict)


# ---------------------------------------------------------------------- the study
def reproduce(
    out_dir: str | os.PathLike = "cbm-report",
    quick: bool = False,
    seed: int = 0,
    progress: bool = True,
    *,
    config: ReproduceConfig | None = None,
    problem: CBMProblem | None = None,
    extra_studies: Sequence[ReportSectionLike] = (),
) -> ReproduceResult:
    """Run the paper's case study end to end and write the report into ``out_dir``.

    Parameters
    ----------
    out_dir:
        Report directory (see the module docstring for what may already be there).
    quick:
        Use :meth:`ReproduceConfig.quick` (ignored when ``config`` is given).
    seed:
        Seed of every random draw (simulation, training, MC dropout, Monte Carlo); a seed fixes the
        report's numbers.
    progress:
        Stage messages and progress bars on stderr.
    config:
        Explicit sizes (default: :meth:`ReproduceConfig.default` or ``quick``).
    problem:
        Degradation model and costs (default: the paper's case, :meth:`CBMProblem.paper`).
    extra_studies:
        Extra report sections or callables ``study(StudyContext)`` (module docstring).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("--seed", seed, "must be an integer >= 0")
    cfg = config or (ReproduceConfig.quick() if quick else ReproduceConfig.default())
    prob = problem or CBMProblem.paper()
    out = check_output_dir(out_dir, REPRODUCE_OUTPUT)
    n_stages = len(st.STAGES) + len(extra_studies)
    prog = StageProgress(n_stages, progress)
    t_start = time.perf_counter()
    with staged_dir(out, "--out", "cbm reproduce") as (tmp, scratch):
        run = st.Run(problem=prob, config=cfg, seed=int(seed), out=tmp, scratch=scratch, progress=progress)
        for name, fn in st.STAGES:
            with prog.stage(name):
                fn(run)
        sections = list(rp.report_sections(run))
        for study in extra_studies:
            label = getattr(study, "title", None) or getattr(study, "__name__", "extra study")
            with prog.stage(str(label)):
                sections.extend(_run_study(study, run))
        timings = pd.DataFrame(prog.timings)
        timings.loc[len(timings)] = {"stage": "total (before writing the report)",
                                     "seconds": time.perf_counter() - t_start}
        run.tables["timings"] = timings
        sections.append(rp.timing_section(timings))
        summary = rp.summary(run, timings)
        files = rp.write_outputs(run, sections, summary)
    files = {k: out / Path(v).relative_to(tmp) for k, v in files.items()}
    if progress:
        print(f"report written to {out / 'report.html'} ({time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
    t = run.tables
    return ReproduceResult(
        out_dir=out, table3=t["table3"], bounds=t["bounds"], excess=t["excess"], tau_curves=t["tau_curves"],
        eta_curves=t["eta_curves"], diagnostics=t["diagnostics"], timings=timings, summary=summary, files=files,
    )


def _run_study(study: ReportSectionLike, run: Any) -> list:

    if isinstance(study, ReportSection):
        return [study]
    if not callable(study):
        raise InputError("extra_studies", study, "must be a ReportSection or a callable(StudyContext)")
    work = run.scratch / f"study-{len(os.listdir(run.scratch))}"
    work.mkdir()
    ctx = StudyContext(problem=run.problem, bank=run.bank, test_bank=run.test_bank, model=run.model, seed=run.seed,
                       config=run.config, tables=dict(run.tables), work_dir=work, progress=run.progress)
    out = study(ctx)
    items = [out] if isinstance(out, ReportSection) else list(out)
    for item in items:
        if not isinstance(item, ReportSection):
            raise InputError("extra_studies", type(item).__name__, "a study must return ReportSection(s)")
        run.tables.update(item.tables)
    return items

