"""``cbm explain``: the optimal policy of ``cbm solve`` as a decision table, a plain rule and pictures.

Calls :func:`analysis.reports.explain.explain_policy` (library: :mod:`cbm_pomdp.policies.explain`) and
prints the plain rule, its cost distance from the policy and the decision table; ``--out DIR`` writes
the report (``report.html``, ``report.md``, ``tables/*.csv|parquet``, ``figures/*.png``,
``summary.json``), built beside ``DIR`` and published in one step (nothing partial on failure).
"""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, echo_err, echo_json, handle_errors

__all__ = ["SUMMARY_KIND", "register"]

#: ``summary.json``'s kind: an output directory of ``cbm explain`` may be overwritten by the next run.
SUMMARY_KIND = "cbm-explain"


def _table_text(ex) -> str:
    states = ex.policy.problem.alive
    cols = ["node", "depth", "path", "prob", *(f"P({s})" for s in states), "action"]
    frame = ex.table[cols]
    fmt = {c: (lambda x: f"{x:.4g}") for c in cols[3:-1]}
    return frame.to_string(index=False, formatters=fmt, max_colwidth=60)


def register(app: typer.Typer) -> None:
    @app.command("explain")
    def explain(
        policy: Path = typer.Option(Path("cbm_pomdp_policy.json"), "--policy", dir_okay=False,
                                    help="Policy file written by `cbm solve --solver pbvi --out FILE` "
                                         "(default ./cbm_pomdp_policy.json)."),
        depth: int = typer.Option(6, "--depth", min=1, max=50,
                                  help="Steps from a new component covered by the decision table."),
        config: Path = typer.Option(None, "--config", dir_okay=False,
                                    help="The policy's problem config (TOML; the paper's case: `cbm config show "
                                         "--example paper`): what its labels stand for (the CBR0 marks of the "
                                         "pictures) and the observations of the Monte Carlo check. Optional."),
        min_prob: float = typer.Option(1e-6, "--min-prob", min=0.0, max=1.0,
                                       help="Leave out of the decision table the beliefs reached with a smaller "
                                            "probability (their total is reported per step)."),
        budget: int = typer.Option(100_000, "--budget", min=100,
                                   help="Beliefs explored (most probable first) to compute the rule's and the "
                                        "policy's cost rates; exact when the reachable beliefs close within it, "
                                        "else a certified interval."),
        out: Path = typer.Option(None, "--out", file_okay=False,
                                 help="Write the report (report.html, report.md, tables, figures, summary.json) "
                                      "into this directory."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the Monte Carlo check (with --config)."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Explain the optimal policy: a plain rule with its exact cost distance, the decision table, pictures.

        The decision table lists every belief reachable from a new component within --depth steps
        (label sequences leading to the same belief merged), with the probability of reaching it and
        the action. The plain rule ("replace when P(worn or severe) >= t1, inspect when >= t2; after
        label X: ...") is the readable rule that agrees with the policy on most of its decisions; its
        cost rate and the policy's are computed on their reachable-belief graphs (exact when the
        beliefs close, else a certified interval; with --config also by Monte Carlo). --config names
        the problem's config: the meaning of its labels (for the pictures) and the Monte Carlo check.
        --format json prints the summary and the table; csv the decision table.
        Example: `cbm solve --config pump.toml --out pump.json && cbm explain --policy pump.json --config
        pump.toml --out pump-explained`.
        """
        with handle_errors():
            import json

            from analysis.reports.explain import explain_policy, explain_sections
            from cbm_pomdp import POMDPPolicy

            if out is not None:
                from analysis.output.staging import OutputKind, check_output_dir

                check_output_dir(out, OutputKind("cbm explain output", SUMMARY_KIND))
            pol = POMDPPolicy.load(policy)
            case = None
            if config is not None:
                from analysis.cli.inputs import load_case

                case = load_case(config)
                if case.problem.alive != pol.problem.alive:
                    from cbm_common import InputError

                    raise InputError("--config", str(config), f"its states ({', '.join(case.problem.alive)}) are "
                                     f"not the policy's ({', '.join(pol.problem.alive)})")
            ex = explain_policy(pol, depth=depth, case=case, min_prob=min_prob, budget=budget, seed=seed,
                                progress=True)
            summary = ex.summary()
            if fmt == Format.json:
                echo_json({**summary, "fsc": None if ex.fsc is None else ex.fsc.to_dict("records"),
                           "table": ex.table.to_dict("records")})
            elif fmt == Format.csv:
                typer.echo(ex.table.to_csv(index=False), nl=False)
            else:
                states = ", ".join(pol.problem.alive)
                lines = [f"policy: {pol.name} (cost rate {pol.rate:.6g} per step; states {states})",
                         f"plain rule: {ex.rule.describe()}",
                         f"agreement: {100 * summary['agreement']:.3f} % of the policy's decisions (weighted by how "
                         "often a cycle meets them)",
                         *ex.distance_lines(),
                         ("finite-state controller: " + (f"{summary['fsc_nodes']} nodes (see --format json or the "
                                                         "report)" if ex.fsc is not None else
                                                         "no (the reachable beliefs do not close within 2,000)")),
                         "", f"decision table (beliefs reachable within {depth} steps):", _table_text(ex)]
                typer.echo("\n".join(lines))
            if out is not None:
                from analysis.output.render import Report, write_report
                from analysis.output.staging import staged_dir
                from cbm_common import atomic_output

                with staged_dir(out, "--out", "cbm explain") as (new, scratch):
                    sections = explain_sections(pol, depth=depth, figure_dir=scratch, case=case, explanation=ex)
                    meta = {"policy": str(policy), "cost rate": f"{pol.rate:.6g}",
                            "states": ", ".join(pol.problem.alive)}
                    if pol.problem.step:
                        meta["step"] = pol.problem.step
                    write_report(Report(f"The optimal policy explained: {pol.name}", sections, meta), new)
                    with atomic_output(new / "summary.json") as tmp:
                        from analysis.cli.options import jsonable

                        Path(tmp).write_text(json.dumps({"kind": SUMMARY_KIND, **jsonable(summary)}, indent=2))
                echo_err(f"report written to {out}")
