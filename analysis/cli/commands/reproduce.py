"""``cbm reproduce``: the paper's whole case study, end to end, into one report directory."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, SeedOpt, echo_json, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("reproduce")
    def reproduce_cmd(
        out: Path = typer.Option(
            Path("cbm-report"), "--out",
            help="Report directory. It may be missing, empty, or a previous `cbm reproduce` output (replaced "
            "only when the new run succeeds); anything else is refused.",
            file_okay=True, dir_okay=True,
        ),
        quick: bool = typer.Option(
            False, "--quick",
            help="Same pipeline with smaller datasets, fewer epochs and fewer Monte Carlo cycles (under 2 minutes).",
        ),
        seed: int = SeedOpt,
        fmt: Format = typer.Option(
            Format.table, "--format", case_sensitive=False,
            help="What to print on stdout at the end: `table` (Table 3, short), `json` (summary.json) or `csv` "
            "(Table 3, every column; the same as tables/table3.csv).",
        ),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Stage messages and bars on stderr."),
        study: list[str] = typer.Option(
            [], "--study",
            help="Also run a study beyond the paper and add its section to the report (repeatable): sensor, "
            "correlation, uq, unknown-p, or all. Each adds minutes.",
        ),
    ) -> None:
        """Simulate -> train -> diagnose -> posterior bank -> optimise and evaluate every policy -> report.

        Runs the paper's case study on the embedded defaults: the policies TBR*, TBI*, CBR0, CBR1*,
        CBR2* (optimised) and the POMDP optimum, with the oracle and the belief-grid LP lower bound as
        bounds. Writes report.html (self-contained), report.md, tables/*.csv|parquet, figures/*.png,
        summary.json, the trained model (model/) and the posterior banks (data/) into --out.
        About a minute on 2 cores (--quick: about 20 s). Progress goes to stderr.

        Examples: cbm reproduce --out report --quick --seed 1;
        cbm reproduce --out report --study correlation --study unknown-p
        """
        with handle_errors():
            from analysis.output.staging import check_output_dir
            from analysis.studies.reproduce import NAMED_STUDIES, REPRODUCE_OUTPUT, named_study, reproduce

            check_output_dir(out, REPRODUCE_OUTPUT)
            names = list(NAMED_STUDIES) if "all" in [s.strip().lower() for s in study] else list(study)
            extra = tuple(named_study(n) for n in names)
            result = reproduce(out, quick=quick, seed=seed, progress=progress, extra_studies=extra)
            if fmt == Format.json:
                echo_json(result.summary)
            elif fmt == Format.csv:
                typer.echo(result.table3.to_csv(index=False), nl=False)
            else:
                cols = ["policy", "exact_cost_rate", "mc_cost_rate", "mc_half_width", "paper_cost_rate"]
                view = result.table3[cols].rename(columns={
                    "exact_cost_rate": "exact", "mc_cost_rate": "mc", "mc_half_width": "mc_hw95",
                    "paper_cost_rate": "paper"})
                typer.echo(view.to_string(index=False, float_format=lambda x: f"{x:.4f}", na_rep="-"))
                typer.echo(f"report: {result.out_dir / 'report.html'}")
