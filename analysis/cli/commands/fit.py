"""``cbm fit``: fit the transition matrix (and confusion matrix) of a config from maintenance logs.

Reads the log (:mod:`cbm_pomdp.observe.logs`), runs the multi-start EM and the asset bootstrap
(:mod:`cbm_pomdp.observe.fit`), writes the fitted config atomically and, with ``--report``, a report
directory with the estimates and the robustness of the policy solved on them
(:mod:`analysis.reports.fit`). Nothing is written when anything fails.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from analysis.cli.options import BankOpt, Format, FormatOpt, SeedOpt, echo_err, echo_json, handle_errors

__all__ = ["REPORT_KIND", "REPORT_MARKER", "register"]

#: The marker file of a fit report directory (how a previous report is recognised and replaced).
REPORT_MARKER = "fit-report.json"
REPORT_KIND = "cbm-fit-report"


def _estimates_table(fit) -> str:
    """The fitted transition matrix with its intervals, one line per allowed entry."""
    from analysis.reports.fit import estimate_tables

    frame = estimate_tables(fit)["fit_transition"]
    pct = f"{fit.level * 100:g} %"
    lines = [f"{'from':>10} -> {'to':<10} {'estimate':>9}  {pct + ' interval':>20}  {'expected count':>14}"]
    for r in frame.itertuples():
        lines.append(f"{r[1]:>10} -> {r[2]:<10} {r.estimate:9.4f}  [{r.lo:8.4f}, {r.hi:8.4f}]  "
                     f"{r.expected_count:14.1f}")
    return "\n".join(lines)


def _detect_table(fit) -> str:
    """The fitted inspection quality with its intervals, one line per non-failed state."""
    from analysis.reports.fit import estimate_tables

    frame = estimate_tables(fit)["fit_inspection"]
    pct = f"{fit.level * 100:g} %"
    lines = [f"{'inspection':<22} {'estimate':>9}  {pct + ' interval':>20}  {'inspections':>11}"]
    for r in frame.itertuples():
        lines.append(f"{r.quantity:<22} {r.estimate:9.4f}  [{r.lo:8.4f}, {r.hi:8.4f}]  {r.expected_inspections:11.1f}")
    return "\n".join(lines)


def register(app: typer.Typer) -> None:
    @app.command("fit")
    def fit(
        logs: Path = typer.Option(..., "--logs", help="Maintenance log (CSV or Parquet): one row per asset and step "
                                  "with columns asset, [cycle], step, label or p_<label>..., inspection, replacement, "
                                  "cause (docs/fitting.md)."),
        config: Path = typer.Option(..., "--config", help="Structure config (TOML, docs/configuration.md): its "
                                    "[model] transition gives the allowed transitions (zero = impossible; the "
                                    "positive values are EM's first start), the rest of it is copied to --out."),
        out: Path = typer.Option(..., "--out", help="Fitted config to write (TOML): the structure with the fitted "
                                 "matrices and a [fit] section; `cbm solve --config OUT` reads it."),
        bank: Path = BankOpt,
        starts: int = typer.Option(5, "--starts", min=1, help="EM starts: the structure's matrix and STARTS - 1 "
                                   "random ones; the best likelihood is kept."),
        bootstrap: int = typer.Option(200, "--bootstrap", min=0, help="Bootstrap resamples of the assets for the "
                                      "intervals and the robustness report (0: none)."),
        level: float = typer.Option(0.9, "--level", help="Level of the bootstrap percentile intervals, in (0, 1)."),
        fit_confusion: bool = typer.Option(False, "--fit-confusion", help="Also fit the confusion matrix (needs "
                                           "[observation] kind = \"confusion\"; its matrix is the start)."),
        fit_detect: bool = typer.Option(False, "--fit-detect", help="Also fit the inspection quality ([inspection] "
                                        "false_alarm and detection) from the log's clean/defect outcomes; the "
                                        "config's values, pulled towards 1/2, are the start."),
        seed: int = SeedOpt,
        workers: int = typer.Option(1, "--workers", min=1, help="Processes for the bootstrap and the robustness "
                                    "report (the result does not depend on it)."),
        report: Path = typer.Option(None, "--report", help="Also write a report directory: report.html/.md, "
                                    "tables (CSV and Parquet) of the estimates with intervals, and the robustness "
                                    "of the policy solved on the estimate (its regret under the resamples)."),
        pomdp_draws: int = typer.Option(0, "--pomdp-draws", min=0, help="With --report: also solve the POMDP "
                                        "(PBVI, 1 % gap) on the estimate and on the first N resamples and report its "
                                        "regret (Monte Carlo cost under each resample minus that resample's POMDP "
                                        "optimum). About two solves per resample: seconds each on small chains."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bars on stderr (shown only "
                                      "when stderr is a terminal)."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Fit a config's transition matrix P (and its confusion matrix, inspection quality) to maintenance logs.

        EM over the logged histories (censored cycles included: an asset still running, a preventive
        replacement with the state unknown; imperfect inspections weighed by the config's detection
        probabilities, or fitted with --fit-detect), from several starts; bootstrap percentile intervals
        for every entry by resampling assets; the log-likelihood and the log's size and censoring are
        reported. Table output: the estimates with their intervals; json: the whole summary with the
        [fit] section; csv: the estimates table. Example:

        \b
            cbm fit --logs logs.csv --config pump.toml --out fitted.toml --report rep
        """
        with handle_errors():
            from analysis.cli.inputs import load_case, read_config
            from analysis.output.render import write_report
            from analysis.output.staging import staged_dir
            from analysis.reports.fit import fit_report, pomdp_robustness, robustness, weak_inspections, weak_rows
            from cbm_common import InputError, atomic_output, check_distinct, check_writable
            from cbm_common.config import dumps
            from cbm_pomdp.observe.fit import check_fit_confusion, fit_logs, fitted_config
            from cbm_pomdp.observe.logs import read_logs

            if not 0.0 < level < 1.0:
                raise InputError("--level", level, "must lie in (0, 1)")
            out_path = check_writable(out, "--out")
            check_distinct(out, {"--config": config, "--logs": logs}, "--out")
            report_dir = None
            if report is not None:
                from analysis.output.staging import OutputKind, check_output_dir

                report_dir = check_output_dir(report, OutputKind("cbm fit report", REPORT_KIND, REPORT_MARKER),
                                              field="--report", apart_from=out, apart_name="fitted config (--out)")
            if pomdp_draws and report_dir is None:
                raise InputError("--pomdp-draws", pomdp_draws, "needs --report (the regret goes into the report)")
            structure = read_config(config)  # parsed once: the case, then copied into the fitted config
            case = load_case(structure, bank)
            if fit_confusion:
                check_fit_confusion(case)
            obs = case.source.observation_model()
            log = read_logs(logs, case.problem, obs, labels=case.source.labels)
            res = fit_logs(log, case, n_starts=starts, bootstrap=bootstrap, level=level, fit_confusion=fit_confusion,
                           fit_detect=fit_detect, seed=seed, workers=workers, progress=progress)
            data = fitted_config(res, structure, config, out_path)
            header = (f"Fitted by `cbm fit` from the log {log.source} ({log.n_assets} assets, {log.n_cycles} cycles, "
                      f"{log.n_steps} steps) on the structure {Path(config).name}.\n"
                      f"log-likelihood {res.log_likelihood:.6f}; {starts} EM starts; {bootstrap} bootstrap resamples "
                      f"({level * 100:g} % intervals in [fit]); seed {seed}.")
            text = dumps(data, header)
            robust = robustness(res, case, progress=progress, workers=workers) if report_dir is not None else None
            robust_pomdp = pomdp_robustness(res, case, pomdp_draws, seed=seed, progress=progress) \
                if pomdp_draws else None
            if report_dir is not None:
                with staged_dir(report_dir, "--report", "cbm fit") as (new, scratch):
                    (scratch / "figures").mkdir()
                    rep = fit_report(res, case, scratch / "figures", robust, Path(config).name, robust_pomdp)
                    write_report(rep, new)
                    with atomic_output(new / REPORT_MARKER) as tmp:
                        tmp.write_text(json.dumps({"kind": REPORT_KIND, "config": str(config), "logs": str(logs),
                                                   "robustness": robust[0],
                                                   "robustness_pomdp": robust_pomdp and robust_pomdp[0]}, indent=2))
            with atomic_output(out_path, "--out") as tmp:
                tmp.write_text(text, encoding="utf-8")
            summary = {"out": str(out), "logs": log.source, "n_assets": log.n_assets, "n_cycles": log.n_cycles,
                       "n_steps": log.n_steps, "censoring": log.censoring(), "log_likelihood": res.log_likelihood,
                       "starts": starts, "best_start": res.em.best_start,
                       "start_log_likelihoods": [float(x) for x in res.em.start_log_likelihoods],
                       "em_iterations": res.em.n_iter, "converged": bool(res.em.converged),
                       "bootstrap": bootstrap, "level": level, "poorly_determined": weak_rows(res),
                       "poorly_inspected": weak_inspections(res),
                       "fit": data["fit"]}
            if report_dir is not None:
                summary["report"] = str(Path(report_dir) / "report.html")
                summary["robustness"] = robust[0]
                if robust_pomdp is not None:
                    summary["robustness_pomdp"] = robust_pomdp[0]
            if fmt == Format.json:
                echo_json(summary)
                return
            if fmt == Format.csv:
                from analysis.reports.fit import estimate_tables

                typer.echo(estimate_tables(res)["fit_transition"].to_csv(index=False), nl=False)
                echo_err(f"wrote {out}")
                return
            c = log.censoring()
            typer.echo(f"log: {log.source}: {log.n_assets} assets, {log.n_cycles} cycles, {log.n_steps} steps; cycles "
                       f"ended by failure {c['corrective']}, by preventive replacement {c['preventive']} (after a "
                       f"reported defect {c['defect']}), still running {c['running']}")
            typer.echo(f"log-likelihood {res.log_likelihood:.6f} (best of {starts} starts: start {res.em.best_start}; "
                       f"{res.em.n_iter} EM iterations, {'converged' if res.em.converged else 'NOT converged'})")
            typer.echo(_estimates_table(res))
            if res.fit_detect:
                typer.echo(_detect_table(res))
            from analysis.reports.fit import FEW_TRANSITIONS, weak_inspections, weak_rows

            for state, left in weak_rows(res).items():
                echo_err(f"note: the log leaves state {state} only {left:.1f} times (expected; fewer than "
                         f"{FEW_TRANSITIONS:g}): its row is poorly determined")
            for state, seen in weak_inspections(res).items():
                echo_err(f"note: the log inspects state {state} only {seen:.1f} times (expected; fewer than "
                         f"{FEW_TRANSITIONS:g}): its {'false-alarm' if state == res.problem.new else 'detection'} "
                         "probability is poorly determined")
            if robust is not None and robust[1].shape[0]:
                s = robust[0]
                typer.echo(f"robustness: {s['policy']} (solved on the estimate) has regret mean "
                           f"{s['regret_mean']:.4g}, "
                           f"90 % quantile {s['regret_q90']:.4g}, P(regret > 1 %) = {s['p_regret_over_1pct']:.3f} "
                           f"over {s['resamples']} resamples")
            typer.echo(f"wrote {out}" + (f" and {report_dir}/" if report_dir is not None else ""))
