"""``cbm psa``: probabilistic sensitivity analysis of the maintenance decision (``docs/psa.md``)."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import typer

from analysis.cli.options import (
    BankOpt,
    Format,
    FormatOpt,
    SeedOpt,
    deprecated_option,
    echo_json,
    handle_errors,
    jsonable,
    renamed,
)

__all__ = ["register"]

#: The marker of a PSA report directory (how a previous report is recognised and may be replaced).
REPORT_MARKER = "psa-report.json"
REPORT_KIND = "cbm-psa-report"


def register(app: typer.Typer) -> None:
    @app.command("psa")
    def psa(
        config: str = typer.Option(..., "--config", help="Config (TOML) with a [psa] section declaring the "
                                   "uncertain inputs (docs/psa.md); its other sections are the base case."),
        draws: int = typer.Option(..., "--draws", min=1, help="Number of draws. Draw i depends only on "
                                  "(--seed, i): a larger --draws on the same store computes only the new ones."),
        out: str = typer.Option(..., "--out", help="Report directory: report.html, report.md, summary.json, "
                                "tables/ (CSV and Parquet), figures/. Replaced as a whole when the run ends."),
        store: str = typer.Option(None, "--store", help="Store of the draws (a directory of Parquet parts, "
                                  "pandas.read_parquet(STORE) reads it); default OUT-draws beside --out. "
                                  "Re-running resumes it."),
        bank: str = BankOpt,
        workers: int = typer.Option(None, "--workers", min=1, help="Local worker processes (default: all "
                                    "cores; 1 runs in this process). Ignored with --scheduler."),
        scheduler: str = typer.Option(None, "--scheduler", help="Address of a running dask scheduler, "
                                      "e.g. tcp://10.0.0.5:8786 (default: local processes)."),
        seed: int = SeedOpt,
        wtp: str = typer.Option(None, "--wtp", metavar="START:STOP:COUNT", help="Willingness-to-pay grid of "
                                "the acceptability curve: the price per step of the monitoring service, in "
                                "cost units (default 0 to 1.2 x the largest saving of monitoring, 51 points)."),
        pomdp: bool = typer.Option(True, "--pomdp/--no-pomdp", help="Solve the POMDP in every draw and "
                                   "evaluate the base-case POMDP policy under it (Monte Carlo)."),
        rel_gap: float = typer.Option(None, "--rel-gap", help="Relative gap at which each draw's POMDP "
                                      "solve stops (default 0.01)."),
        time_limit: float = typer.Option(None, "--time-limit", help="Seconds per POMDP solve (safety limit; "
                                         "default 20)."),
        old_gap: float = deprecated_option("--pomdp-gap", "--rel-gap"),
        old_limit: float = deprecated_option("--pomdp-time-limit", "--time-limit"),
        mc_cycles: int = typer.Option(200_000, "--mc-cycles", min=2, help="Monte Carlo renewal cycles of the "
                                      "base POMDP policy under each draw."),
        tau_max: int = typer.Option(30, "--tau-max", help="Largest period searched for TBR and TBI."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar over the draws "
                                      "on stderr (only when it is a terminal)."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Probabilistic sensitivity: P(each policy is optimal), EVPI and the acceptability curve of monitoring.

        Each draw samples the [psa] inputs (Dirichlet rows of P and of a confusion matrix, lognormal,
        uniform or gamma costs), re-optimises every policy (TBR, TBI, CBR0-2, RTF, the POMDP with its
        bounds) and evaluates the base-case optimum of each family under the draw (exactly; the base
        POMDP policy by Monte Carlo). Example:

            cbm psa --config pump.toml --draws 500 --out pump-psa --workers 4
        """
        with handle_errors():
            from analysis.cli.inputs import load_case, read_config
            from analysis.output.staging import OutputKind, check_output_dir
            from analysis.psa.draws import PSASettings, description, parse_psa
            from analysis.psa.summary import parse_wtp
            from analysis.sweeps.runner import check_store, fingerprint

            rel_gap = renamed(rel_gap, old_gap, "--rel-gap", "--pomdp-gap", 0.01)
            time_limit = renamed(time_limit, old_limit, "--time-limit", "--pomdp-time-limit", 20.0)
            grid = None if wtp is None else parse_wtp(wtp)
            report_dir = Path(out)
            store_dir = Path(store) if store else _default_store(report_dir)
            check_output_dir(report_dir, OutputKind("cbm psa report", REPORT_KIND, REPORT_MARKER), apart_from=store_dir)
            doc = read_config(config)  # parsed once: the case and the [psa] section read the same document
            case = load_case(doc, Path(bank) if bank else None)
            spec = parse_psa(doc, case)
            settings = PSASettings(pomdp=pomdp, rel_gap=rel_gap, time_limit=time_limit,
                                   tau_max=tau_max, mc_cycles=mc_cycles, seed=seed)
            with _store_errors(store_dir):  # the sweep runner names its store --out; here it is --store
                check_store(store_dir, fingerprint(description(case, spec, settings)))
                summary = _run(case, spec, draws, store_dir, report_dir, settings, workers, scheduler, progress,
                               grid)
            if fmt == Format.json:
                echo_json(summary)
            elif fmt == Format.csv:
                from analysis.sweeps.runner import read_store

                typer.echo(read_store(store_dir).to_csv(index=False), nl=False)
            else:
                for k in ("n_draws", "n_computed", "n_reused", "p_optimal", "evpi", "monitoring", "report", "store"):
                    typer.echo(f"{k}: {summary[k]}")


@contextlib.contextmanager
def _store_errors(store: Path):
    """Re-raise the sweep runner's errors about its store (field ``--out``) as errors about ``--store``."""
    from cbm_common import InputError

    try:
        yield
    except InputError as exc:
        if exc.field == "--out" and str(exc.value) == str(store):
            raise InputError("--store", exc.value, exc.problem) from None
        raise


def _default_store(report: Path) -> Path:
    target = Path(os.path.abspath(report))
    beside = target.with_name(f"{target.name}-draws")
    return beside if report.is_absolute() else Path(os.path.relpath(beside))


def _run(case, spec, draws, store, report_dir, settings, workers, scheduler, progress, grid) -> dict:
    from analysis.output.describe import observation_note, problem_line
    from analysis.output.render import Report, write_report
    from analysis.output.staging import staged_dir
    from analysis.psa.draws import base_case, run_psa
    from analysis.psa.figures import psa_section
    from analysis.psa.summary import strategy_costs, summarize
    from analysis.sweeps.runner import open_executor
    from cbm_common.atomic import atomic_output

    with open_executor(workers, scheduler) as executor:  # an unreachable scheduler fails here, before any work
        base = base_case(case, settings)
        res = run_psa(case, spec, draws, store, settings, workers=workers, progress=progress, base=base,
                      executor=executor)
    summary, tables = summarize(res, grid)
    summary.update(store=str(store), report=str(report_dir / "report.html"))
    meta = {"problem": problem_line(case.problem).removeprefix("problem: "),
            "observations": observation_note(case).removeprefix("observations: "),
            "uncertain inputs": "; ".join([*(f"{k}: {v}" for k, v in spec.source.items()),
                                           *(f"{c.key}: {c.dist}" for c in spec.costs)]),
            "draws": f"{summary['n_draws']} (seed {settings.seed}; store {store})"}
    with staged_dir(report_dir, "--out", "cbm psa") as (new, scratch):
        section = psa_section(summary, tables, strategy_costs(res.frame, res.base), scratch / "figures",
                              discounted=case.problem.discount is not None)
        write_report(Report("cbm psa", [section], meta), new)
        with atomic_output(new / "summary.json") as tmp:
            tmp.write_text(json.dumps(jsonable(summary), indent=2, allow_nan=False))  # NaN as null, as --format json
        with atomic_output(new / REPORT_MARKER) as tmp:
            tmp.write_text(json.dumps({"kind": REPORT_KIND, "store": os.path.abspath(store)}, indent=2))
    return summary
