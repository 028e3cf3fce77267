"""``cbm sweep``: cost sensitivity grids on a local process pool or a dask cluster, stored resumably."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from analysis.cli.options import (
    BankOpt,
    ConfigOpt,
    Format,
    FormatOpt,
    SeedOpt,
    deprecated_option,
    echo_json,
    handle_errors,
    renamed,
)

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    def sweep(
        grid: list[str] = typer.Option(
            ..., "--grid",
            help="Axis NAME=start:stop:count (inclusive linspace), repeatable. Names: C_I, C_C; C_P (every state's "
            "preventive cost scaled together, the value is the largest) or C_P.<state>; C_O.<state> (operating "
            "cost); P[<from>][<to>] (a transition entry; the row's self-loop absorbs the change); "
            "detection.<state>, detection (all degraded states), false_alarm; discount (a discounted problem). "
            "The paper's states also take p_HO, p_HI, p_HB, p_OF, p_IF, p_BF (= P[H][O], ...).",
        ),
        out: str = typer.Option(..., "--out", help="Sweep store (a directory of Parquet parts; "
                                "pandas.read_parquet(STORE) reads it). Re-running the same command resumes it; points "
                                "already there are not recomputed."),
        report: str = typer.Option(None, "--report", help="Report directory (report.html, figures, tables); "
                                   "default: STORE-report beside the store. Replaced as a whole when the sweep ends."),
        max_points: int = typer.Option(None, "--max-points", min=1, help="Refuse a grid of more points than this, "
                                       "before any work (default 100,000; a point takes seconds and about 2 kB)."),
        max_memory: float = typer.Option(None, "--max-memory", min=0.0, help="GiB the sweep's driver may take for "
                                         "its points (default 4; never more than the memory available)."),
        config: str = ConfigOpt,
        bank: str = BankOpt,
        scheduler: str = typer.Option(None, "--scheduler", help="Address of a running dask scheduler, e.g. "
                                      "tcp://10.0.0.5:8786 (default: local processes)."),
        workers: int = typer.Option(None, "--workers", min=1, help="Local worker processes (default: all cores; "
                                    "1 runs in this process). Ignored with --scheduler."),
        pomdp: bool = typer.Option(True, "--pomdp/--no-pomdp", help="Solve the POMDP at every point."),
        rel_gap: float = typer.Option(None, "--rel-gap", help="Relative gap at which the POMDP solver stops "
                                      "at each point (default 0.01: looser than `cbm solve` so that sweeps stay "
                                      "feasible)."),
        time_limit: float = typer.Option(None, "--time-limit", help="Seconds per point (safety limit; default 20)."),
        old_gap: float = deprecated_option("--pomdp-gap", "--rel-gap"),
        old_limit: float = deprecated_option("--pomdp-time-limit", "--time-limit"),
        tau_max: int = typer.Option(30, "--tau-max", help="Largest period searched for TBR and TBI "
                                     "(the search usually stops earlier, at a proven bound)."),
        tornado_rel: float = typer.Option(0.5, "--tornado", help="Relative change of each parameter in the "
                                          "one-at-a-time tornado around the --config problem; 0 skips it."),
        tornado_params: str = typer.Option(None, "--tornado-params", metavar="NAME,...",
                                           help="Parameters of the tornado (default: every parameter of the "
                                                "problem: for the paper's states C_I, C_P, C_C, p_HO, p_HI, p_HB, "
                                                "p_OF, p_IF, p_BF; for another config its costs, P[from][to] entries, "
                                                "detection probabilities and discount; one with no range, a base of "
                                                "0, is left out)."),
        seed: int = SeedOpt,
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Optimised cost rate of every policy, the POMDP optimum and the value of information over a grid.

        Each point re-optimises TBR, TBI, CBR1 and CBR2, evaluates CBR0, solves the POMDP (with bounds)
        and computes the oracle and no-diagnostics costs. Any config (--config) is accepted; its
        parameters are named by its states (C_P.severe, P[worn][severe], detection.worn, ...), and for a
        discounted objective every figure is the expected discounted cost instead of the cost rate.
        The store gets the rows (one per point; the
        tornado's points in STORE/_tornado); a report with the winner heatmap, the value-of-information
        plot and the tornado goes to --report (STORE-report/). Example:

            cbm sweep --grid C_I=0.5:8:16 --grid C_C=20:200:10 --out costs.sweep
        """
        with handle_errors():
            import math

            from analysis.cli.inputs import load_case
            from analysis.sweeps.grid import SweepSettings, check_parameter, parameter_names, parse_grid
            from analysis.sweeps.runner import MAX_POINTS, check_size

            axes = [parse_grid(g) for g in grid]
            check_size(math.prod(a.count for a in axes), max_points or MAX_POINTS, "--grid", " ".join(grid),
                       None if max_memory is None else max_memory * 2**30)
            store = Path(out)
            from analysis.output.staging import OutputKind, check_output_dir

            report_dir = check_output_dir(Path(report) if report else default_report_dir(store),
                                          OutputKind("cbm sweep report", REPORT_KIND, REPORT_MARKER), field="--report",
                                          apart_from=store, apart_name="sweep store")
            if not 0 <= tornado_rel < 1:
                from cbm_common import InputError

                raise InputError("--tornado", tornado_rel, "must lie in [0, 1)")
            case = load_case(Path(config) if config else None, Path(bank) if bank else None)
            problem, posterior_bank = case.problem, case.bank
            for a, g in zip(axes, grid, strict=True):
                check_parameter(problem, a.name, g)
            chosen = None
            if tornado_params is not None:
                from cbm_common import InputError

                chosen = [s.strip() for s in tornado_params.split(",") if s.strip()]
                for c in chosen:
                    try:
                        check_parameter(problem, c)
                    except InputError as exc:
                        raise InputError("--tornado-params", c, exc.problem) from None
                if not chosen:
                    raise InputError("--tornado-params", tornado_params, "names parameters of "
                                     f"{', '.join(parameter_names(problem))}, comma-separated")
            rel_gap = renamed(rel_gap, old_gap, "--rel-gap", "--pomdp-gap", 0.01)
            time_limit = renamed(time_limit, old_limit, "--time-limit", "--pomdp-time-limit", 20.0)
            settings = SweepSettings(pomdp=pomdp, rel_gap=rel_gap, time_limit=time_limit,
                                     tau_max=tau_max, seed=seed)
            observation = None if case.source.kind == "bank" else case.source.observation_model()
            summary = _run(axes, problem, posterior_bank, store, report_dir, settings, workers, scheduler,
                           tornado_rel, progress, chosen, observation)
            if fmt == Format.json:
                echo_json(summary)
            elif fmt == Format.csv:  # the sweep's rows
                from analysis.sweeps.grid import read_store

                typer.echo(read_store(store).to_csv(index=False), nl=False)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k}: {v}")


#: What a sweep report directory holds besides report.md/html, tables/ and figures/ (how it is recognised).
REPORT_MARKER = "sweep-report.json"
REPORT_KIND = "cbm-sweep-report"


def default_report_dir(store: Path) -> Path:
    """``STORE-report`` beside the store (data and figures apart: the store holds only Parquet rows)."""
    target = Path(os.path.abspath(store))
    beside = target.with_name(f"{target.name}-report")
    return beside if store.is_absolute() else Path(os.path.relpath(beside))


#: The tornado's points, a store of its own inside the grid's (skipped by Parquet readers: leading "_").
TORNADO_STORE = "_tornado"


def _run(axes, problem, bank, store, report_dir, settings, workers, scheduler, tornado_rel, progress,
         tornado_params=None, observation=None) -> dict:
    from analysis.output.describe import problem_line
    from analysis.output.render import Report, write_report
    from analysis.output.staging import staged_dir
    from analysis.sweeps.grid import param_values, run_sweep
    from analysis.sweeps.sensitivity import run_tornado, sweep_section
    from cbm_common.atomic import atomic_output

    obs = {} if observation is None else {"observation": observation}
    res = run_sweep(axes, problem, bank, store, settings, workers=workers, scheduler=scheduler, progress=progress,
                    **obs)
    tornado = None
    if tornado_rel > 0:
        tornado, _ = run_tornado(problem, bank, rel=tornado_rel, parameters=tornado_params,
                                 store=store / TORNADO_STORE, settings=settings, **obs,
                                 workers=workers, scheduler=scheduler, progress=progress)
    meta = {"problem": problem.name, "bank": bank.source + (" (synthetic)" if bank.synthetic else ""),
            "grid": " ".join(a.spec for a in axes)}
    if not problem.is_paper_layout or not problem.perfect_inspection or problem.discount is not None:
        meta["problem"] = problem_line(problem).removeprefix("problem: ")
    with staged_dir(report_dir, "--report", "cbm sweep") as (new, scratch):
        section = sweep_section(res.frame, [a.name for a in axes], scratch / "figures", tornado, settings, bank,
                                base=param_values(problem))
        write_report(Report("cbm sweep", [section], meta), new)
        with atomic_output(new / REPORT_MARKER) as tmp:
            tmp.write_text(json.dumps({"kind": REPORT_KIND, "store": os.path.abspath(store), **meta}, indent=2))
    return {
        "store": str(store), "n_points": len(res.frame), "n_computed": res.n_computed, "n_reused": res.n_reused,
        "seconds": round(res.wall_time_s, 3), "winners": res.frame["winner"].value_counts().to_dict(),
        "report": str(report_dir / "report.html"),
    }
