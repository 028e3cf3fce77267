"""``cbm decide``: today's action, belief and expected cost-to-go for every asset of a fleet.

Calls :func:`cbm_pomdp.policies.fleet.decide_fleet` (the fleet file's columns and the output columns
are documented there and in ``docs/explain-and-decide.md``) and writes its table atomically.
"""

from __future__ import annotations

from pathlib import Path

import typer

from analysis.cli.options import Format, FormatOpt, echo_err, handle_errors

__all__ = ["register"]


def register(app: typer.Typer) -> None:
    @app.command("decide")
    def decide(
        policy: Path = typer.Option(Path("cbm_pomdp_policy.json"), "--policy", dir_okay=False,
                                    help="Policy file written by `cbm solve --solver pbvi --out FILE`."),
        fleet: Path = typer.Option(..., "--fleet", dir_okay=False,
                                   help="CSV (or Parquet) with one row per asset and step since its last renewal: "
                                        "asset, step (1, 2, ... consecutive), label (one of the policy's labels) "
                                        "or p_<label> posterior columns, optional inspection (empty or clean) and "
                                        "action (none or inspect). See docs/explain-and-decide.md."),
        out: Path = typer.Option(None, "--out", dir_okay=False,
                                 help="Write the decisions here (.csv, or .parquet); default: print them."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Run the policy on a fleet: each asset's belief filtered from its history, today's decision.

        Output, one row per asset: asset, steps (since its renewal), label (today's), action (none /
        replace / inspect), belief_<state> per non-failed state, cost_to_renewal (expected cost until the
        next renewal under the policy's chosen plan, today's action included), steps_to_renewal,
        relative_value (that cost less the policy's cost rate per step), inspected_today and, when the
        fleet records the actions taken, deviations (steps where they differ from the policy's).
        A bad row stops the run with one line naming its asset, step and column (exit 2); nothing is
        written then.
        """
        with handle_errors():
            import time

            from cbm_common import InputError, atomic_output, check_distinct, check_writable
            from cbm_pomdp import POMDPPolicy
            from cbm_pomdp.policies.fleet import decide_fleet, read_fleet

            if out is not None:
                check_writable(out, "--out")
                check_distinct(out, {"--fleet": fleet, "--policy": policy}, "--out")
                if out.suffix.lower() not in (".csv", ".parquet"):
                    raise InputError("--out", str(out), "must end in .csv or .parquet")
            pol = POMDPPolicy.load(policy)
            t0 = time.perf_counter()
            frame = read_fleet(fleet)
            t1 = time.perf_counter()
            result = decide_fleet(pol, frame)
            t2 = time.perf_counter()
            if out is not None:
                with atomic_output(out, "--out") as tmp:
                    if out.suffix.lower() == ".parquet":
                        result.to_parquet(tmp, index=False)
                    else:
                        result.to_csv(tmp, index=False)
                counts = result["action"].value_counts()
                tally = ", ".join(f"{k} {v:,}" for k, v in counts.items())
                echo_err(f"{len(result):,} assets ({len(frame):,} rows; read {t1 - t0:.2f} s, "
                         f"decided {t2 - t1:.2f} s): {tally}; written to {out}")
            elif fmt == Format.json:
                typer.echo(result.to_json(orient="records", indent=2))
            elif fmt == Format.csv:
                typer.echo(result.to_csv(index=False), nl=False)
            else:
                typer.echo(result.to_string(index=False, float_format=lambda x: f"{x:.4g}"))
