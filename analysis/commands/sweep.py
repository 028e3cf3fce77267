"""``cbm sweep``: cost sensitivity grids on a local process pool or a dask cluster, stored resumably."""

from __future__ import annotations

import typer

from analysis._options import BankOpt, ConfigOpt, Format, FormatOpt, SeedOpt, echo_json, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    def sweep(
        grid: list[str] = typer.Option(
            ..., "--grid",
            help="Axis NAME=start:stop:count (inclusive linspace), repeatable. Names: C_I, C_P, C_C, p_HO, p_HI, "
            "p_HB, p_OF, p_IF, p_BF (probabilities move p_HH or the fault's stay probability).",
        ),
        out: str = typer.Option(..., "--out", help="Sweep store (a directory of Parquet parts). Re-running the "
                                "same command resumes it; points already there are not recomputed."),
        config: str = ConfigOpt,
        bank: str = BankOpt,
        scheduler: str = typer.Option(None, "--scheduler", help="Address of a running dask scheduler, e.g. "
                                      "tcp://10.0.0.5:8786 (default: local processes)."),
        workers: int = typer.Option(None, "--workers", min=1, help="Local worker processes (default: all cores; "
                                    "1 runs in this process). Ignored with --scheduler."),
        pomdp: bool = typer.Option(True, "--pomdp/--no-pomdp", help="Solve the POMDP at every point."),
        pomdp_gap: float = typer.Option(0.01, "--pomdp-gap", help="Relative gap at which the POMDP solver stops "
                                        "at each point (looser than `cbm solve` so that sweeps stay feasible)."),
        pomdp_time_limit: float = typer.Option(20.0, "--pomdp-time-limit", help="Seconds per point (safety limit)."),
        tau_max: int = typer.Option(30, "--tau-max", help="Largest period searched for TBR and TBI "
                                     "(the search usually stops earlier, at a proven bound)."),
        tornado_rel: float = typer.Option(0.5, "--tornado", help="Relative change of each parameter in the "
                                          "one-at-a-time tornado around the --config problem; 0 skips it."),
        seed: int = SeedOpt,
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar on stderr."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Optimised cost rate of every policy, the POMDP optimum and the value of information over a grid.

        Each point re-optimises TBR, TBI, CBR1 and CBR2, evaluates CBR0, solves the POMDP (with bounds)
        and computes the oracle and no-diagnostics costs. The store gets the rows (one per point); a
        report with the winner heatmap, the value-of-information plot and the tornado goes to
        STORE/report/. Example:

            cbm sweep --grid C_I=0.5:8:16 --grid C_C=20:200:10 --out costs.sweep
        """
        with handle_errors():
            from pathlib import Path

            from analysis.sweeps import PARAMETERS, SweepSettings, parse_grid

            axes = [parse_grid(g, PARAMETERS) for g in grid]
            if not 0 <= tornado_rel < 1:
                from cbm_common import InputError

                raise InputError("--tornado", tornado_rel, "must lie in [0, 1)")
            settings = SweepSettings(pomdp=pomdp, pomdp_gap=pomdp_gap, pomdp_time_limit_s=pomdp_time_limit,
                                     tau_max=tau_max, seed=seed)
            from cbm_pomdp.model import CBMProblem
            from cbm_pomdp.observe.bank import PosteriorBank, default_bank

            problem = CBMProblem.from_toml(config) if config else CBMProblem.paper()
            posterior_bank = PosteriorBank.read(bank) if bank else default_bank()
            store = Path(out)
            summary = _run(axes, problem, posterior_bank, store, settings, workers, scheduler, tornado_rel,
                           progress)
            if fmt == Format.json:
                echo_json(summary)
            elif fmt == Format.csv:  # the sweep's rows
                from analysis.sweeps import read_store

                typer.echo(read_store(store).to_csv(index=False), nl=False)
            else:
                for k, v in summary.items():
                    typer.echo(f"{k}: {v}")


def _run(axes, problem, bank, store, settings, workers, scheduler, tornado_rel, progress) -> dict:
    from analysis.reports import Report, write_report
    from analysis.sensitivity import run_tornado, sweep_section
    from analysis.sweeps import param_values, run_sweep

    res = run_sweep(axes, problem, bank, store, settings, workers=workers, scheduler=scheduler, progress=progress)
    tornado = None
    if tornado_rel > 0:
        tornado, _ = run_tornado(problem, bank, rel=tornado_rel, store=store / "tornado", settings=settings,
                                 workers=workers, scheduler=scheduler, progress=progress)
    report_dir = store / "report"
    report_dir.mkdir(exist_ok=True)
    section = sweep_section(res.frame, [a.name for a in axes], store / "figures", tornado, settings, bank,
                            base=param_values(problem))
    meta = {"problem": problem.name, "bank": bank.source + (" (synthetic)" if bank.synthetic else ""),
            "grid": " ".join(a.spec for a in axes)}
    write_report(Report("cbm sweep", [section], meta), report_dir)
    return {
        "store": str(store), "n_points": len(res.frame), "n_computed": res.n_computed, "n_reused": res.n_reused,
        "seconds": round(res.wall_time_s, 3), "winners": res.frame["winner"].value_counts().to_dict(),
        "report": str(report_dir / "report.html"),
    }
