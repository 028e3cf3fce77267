"""``cbm evaluate``: cost rate, ECC, ECL and events per cycle of maintenance policies.

Calls :func:`cbm_pomdp.evaluation.compare.evaluate_policies` and renders its results; also holds the
evaluation-table renderers that ``cbm optimize`` shares.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from analysis._inputs import bank_note, load_case
from analysis._options import (
    BankOpt,
    ConfigOpt,
    Format,
    FormatOpt,
    PersistentOpt,
    SeedOpt,
    echo_err,
    echo_json,
    handle_errors,
)

__all__ = ["csv_frame", "register", "render_table"]

_POLICY_HELP = (
    "Policy spec, repeatable: tbr:tau=4, tbi:tau=1, cbr0, cbr1:eta=0.4, cbr2:eta=0.4, rtf, oracle "
    "(see docs/decision-model.md); pomdp:file=POLICY.json (a policy saved by `cbm solve --solver pbvi`; "
    "plain `pomdp` solves it first; Monte Carlo only). Default: all of these but pomdp."
)


def csv_frame(rows: list[dict[str, Any]]) -> Any:
    """A DataFrame of evaluation dicts; ``cost_rate_ci95`` becomes ``cost_rate_lo``/``cost_rate_hi``."""
    import pandas as pd

    flat = []
    for r in rows:
        r = dict(r)
        if "cost_rate_ci95" in r:
            r["cost_rate_lo"], r["cost_rate_hi"] = r.pop("cost_rate_ci95")
        flat.append(r)
    return pd.DataFrame(flat)


def render_table(rows: list[dict[str, Any]], title: list[str]) -> str:
    """Fixed-width table of evaluation dicts, with the change against the first TBR policy (if several)."""
    ref = next((r for r in rows if str(r["policy"]).startswith("TBR")), None) if len(rows) > 1 else None
    mc = any("cycles" in r for r in rows)
    head = ["policy", "cost rate"] + (["95% CI"] if mc else []) + (["vs " + ref["policy"]] if ref else []) + [
        "ECC", "ECL", "IN/cycle", "PM/cycle", "CM/cycle"]
    body = []
    for r in rows:
        line = [str(r["policy"]), f"{r['cost_rate']:.4f}"]
        if mc:
            lo, hi = r["cost_rate_ci95"]
            line.append(f"[{lo:.4f}, {hi:.4f}]")
        if ref is not None:
            line.append(f"{100.0 * (r['cost_rate'] / ref['cost_rate'] - 1.0):+.1f}%")
        line += [f"{r['ecc']:.3f}", f"{r['ecl']:.4f}", f"{r['inspections']:.3f}", f"{r['preventive']:.4f}",
                 f"{r['corrective']:.4f}"]
        body.append(line)
    widths = [max(len(x[j]) for x in [head, *body]) for j in range(len(head))]

    def fmt(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if j == 0 else c.rjust(w) for j, (c, w) in enumerate(zip(cells, widths,
                                                                                             strict=True)))

    legend = ("ECC, ECL: expected cost and length (steps) of a renewal cycle; cost rate = ECC/ECL per step; "
              "IN/PM/CM: inspections, preventive and corrective replacements per cycle.")
    out = [*title, "", fmt(head), "  ".join("-" * w for w in widths), *(fmt(b) for b in body), "", legend]
    return "\n".join(out)


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    def evaluate(
        config: Path = ConfigOpt,
        bank: Path = BankOpt,
        persistent: bool = PersistentOpt,
        policy: list[str] = typer.Option(None, "--policy", "-p", metavar="SPEC", help=_POLICY_HELP),
        method: str = typer.Option("exact", "--method", metavar="exact|mc",
                                   help="exact (absorbing Markov chain) or mc (Monte Carlo)."),
        cycles: int = typer.Option(None, "--cycles", metavar="N", help="Monte Carlo cycles per policy (default "
                                   "1,000,000: 95% CI half-width <= 0.5% of the cost rate)."),
        seed: int = SeedOpt,
        fmt: Format = FormatOpt,
    ) -> None:
        """Evaluate maintenance policies on the problem (default: the paper's case) and the bank.

        Prints the long-run cost rate g = ECC/ECL, the expected cycle cost ECC and length ECL
        (steps), and the inspections, preventive (PM) and corrective (CM) replacements per cycle.
        --method mc simulates renewal cycles with common random numbers across the policies and
        adds a 95% confidence interval of the cost rate.
        """
        with handle_errors():
            from cbm_common import InputError
            from cbm_pomdp.evaluation.compare import evaluate_policies
            from cbm_pomdp.evaluation.montecarlo import DEFAULT_CYCLES
            from cbm_pomdp.specs import DEFAULT_POLICY_SPECS, parse_policy_spec

            m = str(method).strip().lower()
            if cycles is not None and m != "mc":
                raise InputError("--cycles", cycles, "only applies to --method mc")
            n_cycles = DEFAULT_CYCLES if cycles is None else cycles
            policies = [parse_policy_spec(s) for s in (policy or DEFAULT_POLICY_SPECS)]
            case = load_case(config, bank)
            problem, bank_obj = case.problem, case.bank
            results = evaluate_policies(problem, policies, bank_obj, m, persistent, cycles=n_cycles, seed=seed,
                                        progress=True)
            for p in policies:  # a saved POMDP policy keeps the model it was solved for: say so if it differs
                own = getattr(p, "problem", None)
                if own is not None and own.to_dict() != problem.to_dict():
                    echo_err(f"note: policy {p.name} was solved for another problem ({own!r}); its belief filter "
                             "and plans use that model, the costs and draws here use this one")
            rows = [r.to_dict() for r in results]
            note = bank_note(bank_obj, persistent)
            if fmt == Format.json:
                echo_err(note)
                echo_json(rows)
            elif fmt == Format.csv:
                echo_err(note)
                typer.echo(csv_frame(rows).to_csv(index=False), nl=False)
            else:
                costs = f"C_I={problem.c_i:g}, C_P={problem.c_p:g}, C_C={problem.c_c:g}"
                how = "exact (absorbing Markov chain)" if m == "exact" else (
                    f"Monte Carlo, {n_cycles:,} cycles per policy, seed {seed}, common random numbers")
                title = [f"problem: {problem.name} ({costs})", note, f"method: {how}"]
                typer.echo(render_table(rows, title))
                if bank_obj.synthetic:
                    typer.echo("note: the bank is synthetic; CBR costs illustrate the method, not the diagnostics.")
