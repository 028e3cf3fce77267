"""``cbm study``: the studies beyond the paper (sensor quality, observation correlation, UQ method, unknown P)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from analysis.cli.options import ConfigOpt, SeedOpt, handle_errors

__all__ = ["register"]

#: The ``kind`` in a study report's ``summary.json`` (how a later run recognises a report it may replace).
STUDY_KIND = "cbm-study"


class StudyName(str, Enum):
    sensor = "sensor"
    correlation = "correlation"
    uq = "uq"
    unknown_p = "unknown-p"


def register(app: typer.Typer) -> None:
    @app.command("study")
    def study(
        name: StudyName = typer.Argument(..., help="sensor | correlation | uq | unknown-p"),
        out: str = typer.Option(..., "--out", help="Report directory (report.md, report.html, tables/, figures/): "
                               "missing, empty, or a previous report (its files are overwritten); anything else "
                               "is refused."),
        config: str = ConfigOpt,
        bank: str = typer.Option(None, "--bank", help="Posterior bank for correlation and unknown-p (default: the "
                                 "embedded bank). sensor and uq build their own banks from the simulator."),
        quick: bool = typer.Option(False, "--quick", help="Small sizes (seconds to a minute); indicative numbers."),
        seed: int = SeedOpt,
    ) -> None:
        """Run one study beyond the paper and write it as a report (report.md, report.html, tables, figures).

        sensor: cost of every policy as the sensor noise grows (simulate, train, diagnose per level).
        correlation: the POMDP policy on i.i.d. against defect-persistent observations.
        uq: MC dropout, temperature scaling, deep ensemble and plain softmax, by maintenance cost.
        unknown-p: P estimated by EM from simulated maintenance logs; the cost of acting on it.

        sensor and uq run the bearing simulator and the CNN: they stay on the paper's states (H, O, I,
        B, F) and refuse a --config with other states. correlation takes any --config whose
        observations are a bank with defect ids. unknown-p takes any --config: EM starts from the
        chain's zero pattern (which transitions can happen) and estimates every allowed entry.

        Example: cbm study correlation --out corr-report --quick   (see docs/sweeps-and-studies.md)
        """
        with handle_errors():
            import json

            from analysis.cli.inputs import load_case
            from analysis.output.render import Report, write_report
            from analysis.output.staging import OutputKind, check_output_dir, staged_dir
            from cbm_common import InputError, atomic_output

            target = check_output_dir(Path(out), OutputKind("cbm study report", STUDY_KIND))
            case = load_case(Path(config) if config else None, Path(bank) if bank else None)
            problem, bnk = case.problem, case.bank
            if name in (StudyName.sensor, StudyName.uq) and not problem.is_paper_layout:
                why = "runs the bearing simulator and the CNN, whose states are H, O, I, B, F"
                raise InputError("--config", config, f"the {name.value} study {why}; this config has states "
                                 f"{', '.join(problem.states)}")
            if name == StudyName.correlation and case.source.kind != "bank":
                raise InputError("--config", config, f"the correlation study needs a posterior bank with defect ids "
                                 f"(this config's observations: {case.source.kind})")
            with staged_dir(target, "--out", "cbm study") as (new, work):
                if name == StudyName.correlation:
                    from analysis.studies.correlation import run_correlation

                    res = run_correlation(work, problem, bnk, cycles=50_000 if quick else 400_000,
                                          rel_gap=0.02 if quick else 0.005, seed=seed)
                elif name == StudyName.unknown_p:
                    from analysis.studies.unknown_p import run_unknown_p

                    res = run_unknown_p(work, problem, bnk, sizes=(50, 500) if quick else (30, 100, 300, 1000),
                                        cycles=20_000 if quick else 200_000, rel_gap=0.05 if quick else 0.01, seed=seed,
                                        obs=case.source.observation_model())
                elif name == StudyName.sensor:
                    from analysis.studies.sensor import DEFAULT_NOISE, QUICK_NOISE, run_sensor

                    res = run_sensor(work, QUICK_NOISE if quick else DEFAULT_NOISE, problem, quick=quick, seed=seed)
                else:
                    from analysis.studies.uq import run_uq

                    res = run_uq(work, problem, quick=quick, seed=seed)
                write_report(Report(f"cbm study {name.value}", [res.section()], {"seed": str(seed)}), new)
                with atomic_output(new / "summary.json") as tmp:
                    tmp.write_text(json.dumps({"kind": STUDY_KIND, "study": name.value, "seed": seed}, indent=2))
            typer.echo(res.markdown)
