"""``cbm evaluate``: cost rate, ECC, ECL and events per cycle of maintenance policies.

Calls :func:`cbm_pomdp.evaluate` on the config's case and renders its table; also holds the
evaluation-table renderers that ``cbm optimize`` shares.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from analysis.cli.inputs import load_case
from analysis.cli.options import (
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
from analysis.output.describe import observation_note, problem_line

__all__ = ["OPTIMISED_DEFAULTS", "csv_frame", "default_policies", "evaluation_rows", "register", "render_table"]

_POLICY_HELP = (
    "Policy spec, repeatable: tbr:tau=4, tbi:tau=1, cbr0, cbr1:eta=0.4, cbr2:eta=0.4, rtf, oracle "
    "(see docs/decision-model.md, docs/general-model.md); pomdp:file=POLICY.json (a policy saved by `cbm solve "
    "--solver pbvi`; plain `pomdp` solves it first; Monte Carlo only). Default for the paper's states: all of "
    "these but pomdp, with the parameters shown. Default for any other config: TBR, TBI, CBR1 and CBR2 at their "
    "exact optimum (tau, eta found as by `cbm optimize`), CBR0, RTF and Oracle."
)
#: The families the default set of a non-paper config optimises (``cbm optimize``'s kinds).
OPTIMISED_DEFAULTS = ("tbr", "tbi", "cbr0", "cbr1", "cbr2", "rtf", "oracle")


def default_policies(case: Any, persistent: bool, progress: bool = False) -> list[Any]:
    """The policies of ``cbm evaluate`` without ``--policy``.

    The paper's states keep the paper's set (:data:`cbm_pomdp.specs.DEFAULT_POLICY_SPECS`: TBR(4),
    TBI(1), CBR0, CBR1(0.4), CBR2(0.4), RTF, Oracle). Any other problem has no paper parameters to
    borrow, so TBR/TBI get their optimal tau and CBR1/CBR2 their optimal eta (exact search,
    :func:`cbm_pomdp.optimize`), next to CBR0, RTF and Oracle.
    """
    from cbm_pomdp import default_policies as paper_policies
    from cbm_pomdp import optimize, parse_policy_spec

    if case.problem.is_paper_layout:
        return paper_policies()
    out = []
    for kind in OPTIMISED_DEFAULTS:
        if kind in ("tbr", "tbi", "cbr1", "cbr2"):
            out.append(optimize(case, kind, persistent=persistent, progress=progress).policy)
        else:
            out.append(parse_policy_spec(kind))
    return out


def evaluation_rows(frame: Any) -> list[dict[str, Any]]:
    """The JSON objects of ``cbm evaluate`` (each evaluation's ``to_dict()``) from the table of
    :func:`cbm_pomdp.evaluate`: its interval columns become ``cost_rate_ci95`` / ``value_ci95`` = ``[lo, hi]``,
    and a zero (or absent) ``operating`` is left out, as ``to_dict`` leaves it out."""
    rows = []
    for rec in frame.to_dict("records"):
        d: dict[str, Any] = {}
        for k, v in rec.items():
            if k == "operating" and (v is None or v != v or v == 0):
                continue
            if k in ("cost_rate_lo", "value_lo"):
                head = k[: -len("_lo")]
                d[f"{head}_ci95"] = [rec[f"{head}_lo"], rec[f"{head}_hi"]]
            elif k not in ("cost_rate_hi", "cost_rate_half_width", "value_hi", "value_half_width"):
                d[k] = v
        rows.append(d)
    return rows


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


def _objective_value(r: dict[str, Any], discounted: bool) -> float:
    """The figure a row is ranked by: the cost rate, or the expected discounted cost ``value``."""
    if not discounted:
        return float(r["cost_rate"])
    return float(r.get("value", float("nan")))


def render_table(rows: list[dict[str, Any]], title: list[str], discounted: bool = False) -> str:
    """Fixed-width table of evaluation dicts, with the change against the first TBR policy (if several).

    ``discounted``: the first figure is the expected discounted cost from a new component (the
    evaluation's ``value``) instead of the cost rate; an operating-cost column appears when the rows
    carry one (``operating``, expected operating cost per cycle) and any is non-zero.
    """
    ref = next((r for r in rows if str(r["policy"]).startswith("TBR")), None) if len(rows) > 1 else None
    mc = any("cycles" in r for r in rows)
    ci_key = "value_ci95" if discounted else "cost_rate_ci95"
    mc = mc and all(ci_key in r for r in rows)
    op = any(float(r.get("operating", 0.0) or 0.0) != 0.0 for r in rows)
    head = ["policy", "disc. cost" if discounted else "cost rate"] + (["95% CI"] if mc else []) + (
        ["vs " + ref["policy"]] if ref else []) + ["ECC", "ECL", "IN/cycle", "PM/cycle", "CM/cycle"] + (
        ["OP/cycle"] if op else [])
    body = []
    for r in rows:
        v = _objective_value(r, discounted)
        line = [str(r["policy"]), f"{v:.4f}"]
        if mc:
            lo, hi = r[ci_key]
            line.append(f"[{lo:.4f}, {hi:.4f}]")
        if ref is not None:  # n/a against a reference that costs nothing (preventive = 0 can make it so)
            base = _objective_value(ref, discounted)
            line.append(f"{100.0 * (v / base - 1.0):+.1f}%" if base > 0 else "n/a")
        line += [f"{r['ecc']:.3f}", f"{r['ecl']:.4f}", f"{r['inspections']:.3f}", f"{r['preventive']:.4f}",
                 f"{r['corrective']:.4f}"]
        if op:
            line.append(f"{float(r.get('operating', 0.0)):.4f}")
        body.append(line)
    widths = [max(len(x[j]) for x in [head, *body]) for j in range(len(head))]

    def fmt(cells: list[str]) -> str:
        return "  ".join(c.ljust(w) if j == 0 else c.rjust(w) for j, (c, w) in enumerate(zip(cells, widths,
                                                                                             strict=True)))

    legend = ("ECC, ECL: expected cost and length (steps) of a renewal cycle; cost rate = ECC/ECL per step; "
              "IN/PM/CM: inspections, preventive and corrective replacements per cycle.")
    if op:
        legend += " OP: operating cost per cycle (included in ECC)."
    if ref is not None and not _objective_value(ref, discounted) > 0:
        legend += f" vs {ref['policy']}: n/a, as {ref['policy']} costs nothing (a change relative to 0 is undefined)."
    if discounted:
        legend = ("disc. cost: expected discounted cost from a new component, V = E sum_t gamma^(t-1) c_t "
                  "(the objective here; not a cost rate). " + legend)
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
        """Evaluate maintenance policies on the problem (default: the paper's case) and its observations.

        Prints the long-run cost rate g = ECC/ECL, the expected cycle cost ECC and length ECL
        (steps), and the inspections, preventive (PM) and corrective (CM) replacements per cycle.
        Any config is accepted (docs/general-model.md): the header names its states, costs (per-state
        C_P, operating costs), inspection quality and objective, and its labels with the state each
        stands for. With [objective] kind = "discounted" the first column is the expected discounted
        cost from a new component instead of the cost rate. Without --policy: the paper's set for the
        paper's states; for any other config TBR, TBI, CBR1, CBR2 at their exact optimum, CBR0, RTF,
        Oracle.
        --method mc simulates renewal cycles with common random numbers across the policies and
        adds a 95% confidence interval of the cost rate.
        """
        with handle_errors():
            from cbm_common import InputError
            from cbm_pomdp import evaluate as evaluate_case
            from cbm_pomdp import parse_policy_spec
            from cbm_pomdp.api import EVALUATE_SETTINGS

            m = str(method).strip().lower()
            if cycles is not None and m != "mc":
                raise InputError("--cycles", cycles, "only applies to --method mc")
            n_cycles = EVALUATE_SETTINGS["mc"]["cycles"] if cycles is None else cycles
            specs = [parse_policy_spec(s) for s in policy] if policy else None
            case = load_case(config, bank)
            problem, bank_obj = case.problem, case.bank
            policies = specs if specs is not None else default_policies(case, persistent, progress=True)
            settings = {"cycles": n_cycles, "seed": seed, "progress": True} if m == "mc" else {"progress": True}
            rows = evaluation_rows(evaluate_case(case, policies, m, persistent=persistent, **settings))
            for p in policies:  # a saved POMDP policy keeps the model it was solved for: say so if it differs
                own = getattr(p, "problem", None)
                if own is not None and own.to_dict() != problem.to_dict():
                    echo_err(f"note: policy {p.name} was solved for another problem ({own!r}); its belief filter "
                             "and plans use that model, the costs and draws here use this one")
            note = observation_note(case, persistent)
            if fmt == Format.json:
                echo_err(note)
                echo_json(rows)
            elif fmt == Format.csv:
                echo_err(note)
                typer.echo(csv_frame(rows).to_csv(index=False), nl=False)
            else:
                how = "exact (absorbing Markov chain)" if m == "exact" else (
                    f"Monte Carlo, {n_cycles:,} cycles per policy, seed {seed}, common random numbers")
                title = [problem_line(problem), note, f"method: {how}"]
                typer.echo(render_table(rows, title, discounted=problem.discount is not None))
                if bank_obj.synthetic:
                    typer.echo("note: the bank is synthetic; CBR costs illustrate the method, not the diagnostics.")
