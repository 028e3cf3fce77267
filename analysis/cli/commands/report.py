"""``cbm report``: the policy-comparison report for any config, with a recommendation (docs/report.md).

Calls :func:`analysis.reports.policy.policy_report` and :func:`~analysis.reports.policy_sections.write_policy_report`;
prints the recommendation on stdout (``--format json``: ``summary.json``).
"""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import (
    BankOpt,
    ConfigOpt,
    Format,
    SeedOpt,
    deprecated_option,
    echo_err,
    echo_json,
    handle_errors,
    renamed,
)

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("report")
    def report_cmd(
        config: Path = ConfigOpt,
        bank: Path = BankOpt,
        baseline: str = typer.Option(
            None, "--baseline", metavar="SPEC",
            help="The current practice the savings are measured against, as a policy spec: tbr:tau=4, tbi:tau=2, "
                 "cbr0, cbr1:eta=0.6, cbr2:eta=0.6, rtf. Default: the best time-based policy (the cheaper of TBR* "
                 "and TBI*, at their optimal tau)."),
        horizon: int = typer.Option(
            None, "--horizon", min=1, metavar="N",
            help="Steps over which the saving is also given in money. Default: one year of steps when the config "
                 "states [model] step (52 for \"1 week\"), else 100."),
        policy_file: Path = typer.Option(
            None, "--policy-file", dir_okay=False, metavar="P.json",
            help="Use this saved POMDP policy (`cbm solve --out`, or a previous report's policy.json) instead of "
                 "solving; it must have been solved for this config."),
        solver: str = typer.Option("pbvi", "--solver", metavar="pbvi",
                                   help="POMDP method of the solver registry that gives a belief policy (pbvi)."),
        time_limit: float = typer.Option(60.0, "--time-limit", min=0.0, metavar="S",
                                         help="Wall-time limit of each POMDP solve, in seconds."),
        rel_gap: float = typer.Option(None, "--rel-gap", min=0.0, metavar="G",
                                      help="Relative gap at which the POMDP solver stops (default 1e-3: 0.1 % of the "
                                           "cost); a heuristic within the certified gap is recommended instead of "
                                           "the POMDP."),
        gap: float = deprecated_option("--gap", "--rel-gap"),
        mc_cycles: int = typer.Option(100_000, "--mc-cycles", min=2, metavar="N",
                                      help="Monte Carlo renewal cycles per policy (common random numbers)."),
        seed: int = SeedOpt,
        explain_depth: int = typer.Option(
            6, "--explain-depth", min=0, metavar="K",
            help="Explain the optimal policy in the report (`cbm explain`): its decisions at the beliefs reachable "
                 "within K steps of a new component, the plain rule with its exact cost distance, and belief-space "
                 "pictures. 0: leave the section out."),
        out: Path = typer.Option(
            Path("cbm-policy-report"), "--out", file_okay=True, dir_okay=True,
            help="Report directory. It may be missing, empty, or a previous `cbm report` output (replaced only "
                 "when the new run succeeds); anything else is refused."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Stage messages and bars on stderr."),
        fmt: Format = typer.Option(Format.table, "--format", case_sensitive=False,
                                   help="stdout at the end: table (the recommendation), json (summary.json) or csv "
                                        "(tables/policies.csv)."),
    ) -> None:
        """Compare every policy on your problem and recommend one, with the money it saves.

        For the config's problem (default: the paper's case with the embedded bank) it optimises and
        evaluates TBR, TBI, CBR0, CBR1, CBR2 (exact and Monte Carlo), RTF and the oracle, solves the
        POMDP with certified bounds, and recommends the POMDP policy unless a heuristic is within the
        certified gap. The saving against --baseline is given per step, over --horizon steps and per year
        (when [model] step is stated), with its certified interval and its Monte Carlo 95 % CI.

        Writes into --out: report.html (self-contained), report.md, tables/*.csv|parquet, figures/*.png,
        summary.json and policy.json (the POMDP policy, for `cbm evaluate -p pomdp:file=...`).
        Discounted problems are refused (the savings are long-run costs per step).

        Examples: cbm report --config pump.toml --out pump-report;
        cbm report --config pump.toml --baseline tbr:tau=3 --horizon 104 --out pump-report
        """
        with handle_errors():
            from cbm_common import InputError

            if time_limit <= 0:
                raise InputError("--time-limit", time_limit, "must be > 0")
            rel_gap = renamed(rel_gap, gap, "--rel-gap", "--gap", 1e-3)
            if rel_gap <= 0:
                raise InputError("--rel-gap", rel_gap, "must be > 0")
            from analysis.cli.inputs import load_case
            from analysis.output.staging import check_output_dir
            from analysis.reports.policy import POLICY_REPORT, baseline_policy, policy_report
            from analysis.reports.policy_sections import write_policy_report

            check_output_dir(out, POLICY_REPORT)
            if baseline is not None:
                baseline_policy(baseline)  # a bad spec fails before any work
            if solver.strip().lower() not in ("pbvi", "auto"):
                raise InputError("--solver", solver, "must give a belief policy: pbvi (or auto, the same)")
            case = load_case(config, bank)
            try:
                result = policy_report(case, baseline=baseline, horizon=horizon, policy=policy_file,
                                       solver=solver.strip().lower(), time_limit=time_limit, rel_gap=rel_gap,
                                       mc_cycles=mc_cycles, seed=seed, progress=progress)
            except InputError as exc:
                if exc.field != "policy":  # the library's `policy` is this command's --policy-file
                    raise
                raise InputError("--policy-file", exc.value, exc.problem) from None
            files = write_policy_report(result, out, explain_depth=explain_depth, progress=progress)
            if fmt == Format.json:
                echo_json(result.summary)
                return
            if fmt == Format.csv:
                typer.echo(result.policies.to_csv(index=False), nl=False)
                return
            rec = result.recommendation
            lines = [f"recommended: {rec['policy']} ({rec['cost_per_step']:.4f} per step)",
                     f"  why: {rec['reason']}",
                     f"baseline: {rec['baseline']} ({rec['baseline_cost_per_step']:.4f} per step)",
                     f"saving per step: {rec['saving_per_step']:.4f}  certified "
                     f"[{rec['saving_per_step_certified'][0]:.4f}, {rec['saving_per_step_certified'][1]:.4f}]  "
                     f"MC 95% CI [{rec['saving_per_step_mc95'][0]:.4f}, {rec['saving_per_step_mc95'][1]:.4f}]",
                     f"saving over {rec['horizon_steps']} steps: {rec['saving_horizon']:,.2f}"]
            if rec["saving_per_year"] is not None:
                lines.append(f"saving per year ({rec['steps_per_year']:.2f} steps): {rec['saving_per_year']:,.2f}")
            else:
                lines.append(f"saving per year: {rec['per_year_note']}")
            lines.append(f"report: {files['report.html']}")
            typer.echo("\n".join(lines))
            if not progress:
                return
            echo_err(f"policy written to {files['policy.json']}")
