"""``cbm optimize``: the best tau (TBR, TBI) or eta (CBR1, CBR2), found exactly."""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import (
    BankOpt,
    ConfigOpt,
    Format,
    FormatOpt,
    PersistentOpt,
    echo_err,
    echo_json,
    handle_errors,
)

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("optimize")
    def optimize(
        config: Path = ConfigOpt,
        bank: Path = BankOpt,
        persistent: bool = PersistentOpt,
        policy: str = typer.Option(..., "--policy", "-p", metavar="tbr|tbi|cbr1|cbr2",
                                   help="Policy family: tbr or tbi (integer tau), cbr1 or cbr2 (threshold eta in "
                                   "(0, 1])."),
        tau_max: int = typer.Option(1000, "--tau-max", help="Largest tau tried (the search normally stops "
                                    "earlier, by a lower bound on the cost of every larger tau)."),
        curve: bool = typer.Option(False, "--curve", help="Also print the cost of every evaluated parameter "
                                   "(table and csv formats)."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Find the optimal parameter of a policy family by exact evaluation (any config).

        The objective is the problem's: the long-run cost rate, or with [objective] kind =
        "discounted" the expected discounted cost from a new component (shown instead of the rate).
        tau: integer search from 1 with a proven stopping rule. eta: the exact cost is piecewise
        constant in eta with breakpoints at the bank's max-posterior values, so one eta per piece is
        evaluated (global optimum over (0, 1]). Prints the best parameter and its evaluation.
        """
        with handle_errors():
            from analysis.cli.commands.evaluate import render_table
            from analysis.cli.inputs import load_case
            from analysis.output.describe import observation_note, problem_line
            from cbm_common import InputError
            from cbm_pomdp import optimize as run_optimize

            if tau_max < 1:
                raise InputError("--tau-max", tau_max, "must be an integer >= 1")
            case = load_case(config, bank)
            problem = case.problem
            kind = policy.strip().lower()
            uses_bank = kind in ("cbr1", "cbr2")
            if persistent and (uses_bank or bank is not None):
                case.bank.require_defects()
            result = run_optimize(case, kind, persistent=persistent, tau_max=tau_max, progress=True)
            note = observation_note(case, persistent) if uses_bank else "bank: not used (time-based policy)"
            if fmt == Format.json:
                echo_err(note)
                echo_json(result.to_dict())
                return
            frame = result.curve
            if fmt == Format.csv:
                echo_err(note)
                if curve:
                    typer.echo(frame.to_csv(index=False), nl=False)
                else:
                    from analysis.cli.commands.evaluate import csv_frame

                    d = result.to_dict()
                    params = d.pop("params")
                    d.pop("optimal_interval", None)
                    d.pop("search", None)
                    typer.echo(csv_frame([{**params, **d}]).to_csv(index=False), nl=False)
                return
            if result.param == "tau":
                best = f"best tau = {result.value}"
            else:
                lo, hi = result.interval
                # CBR1 acts on p > eta (pieces [v_k, v_k+1)), CBR2 on p < eta (pieces (v_k, v_k+1]); eta > 0.
                if kind == "cbr2" or lo == hi:
                    piece = f"({lo:.6g}, {hi:.6g}]" if lo < hi else f"[{lo:.6g}, {hi:.6g}]"
                else:
                    piece = f"{'(' if lo == 0 else '['}{lo:.6g}, {hi:.6g})"
                best = f"best eta = {result.value:g} (every eta in the piece {piece} is equivalent)"
            title = [f"problem: {problem.name}" if problem.is_paper_layout else problem_line(problem),
                     note, f"search: {result.stop_reason}", best]
            typer.echo(render_table([result.evaluation.to_dict()], title, discounted=problem.discount is not None))
            if curve:
                typer.echo("")
                typer.echo(frame.to_string(index=False, float_format=lambda x: f"{x:.6g}"))
