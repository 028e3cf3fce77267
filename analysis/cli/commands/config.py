"""``cbm config``: inspect the configuration (and the shipped examples)."""

from __future__ import annotations

from typing import Any

import typer

from analysis.cli.options import ConfigOpt, handle_errors

__all__ = ["checked_config", "observation_table", "register"]


def observation_table(case: Any, raw: dict[str, Any] | None = None) -> dict[str, Any]:
    """The checked ``[observation]`` table of a case: its kind, labels, the state each label maps to
    and, for a confusion matrix, the matrix (rows the non-failed states, canonical order). ``raw`` is
    the file's own table: its ``bank`` file name is kept as written (relative to the config)."""
    src, bank = case.source, case.bank
    out: dict[str, Any] = {"kind": src.kind}
    if src.kind == "none":
        return out
    if src.kind == "bank" and raw and "bank" in raw:
        out["bank"] = raw["bank"]
    out["labels"] = list(bank.labels)
    out["map"] = {lab: bank.state_names[int(k)] for lab, k in zip(bank.labels, bank.label_states, strict=True)}
    if src.kind == "confusion":
        out["matrix"] = {s: [float(x) for x in row] for s, row in zip(case.problem.alive, src.matrix, strict=True)}
    else:
        out["encoder"] = src.encoder
        if src.smoothing is not None:
            out["smoothing"] = src.smoothing
    return out


def checked_config(doc: Any) -> dict[str, Any]:
    """Every section of a config document checked by the stage that owns it, as ``cbm config show``
    prints it: the decision sections and ``[observation]`` with defaults filled in, the simulator's
    sections (for a general chain only those the file has), ``[fit]``, ``[psa]`` and ``[diagnosis]`` as
    written (the last read as ``cbm diagnose --method envelope`` reads it, its OOD file included).
    Raises :class:`~cbm_common.InputError` naming the first bad entry."""
    from analysis.cli.inputs import load_case
    from analysis.psa.draws import parse_psa
    from cbm_pomdp.observe.fit import read_fit
    from simulator.config import config_sections

    case = load_case(doc)
    tables = case.problem.to_dict()
    if "observation" in doc or not case.problem.is_paper_layout:
        tables["observation"] = observation_table(case, doc.get("observation"))
    sim = config_sections(doc)
    if not case.problem.is_paper_layout:
        sim = {k: v for k, v in sim.items() if k in doc}
    read_fit(doc, case)  # [fit] and [psa]: checked as `cbm psa` reads them, printed as written
    if "psa" in doc:
        parse_psa(doc, case)
    if "diagnosis" in doc:
        from diagnostics.envelope import load_envelope

        load_envelope(doc)
    return {**tables, **sim, **{k: doc[k] for k in ("fit", "psa", "diagnosis") if k in doc}}


def register(app: typer.Typer) -> None:
    group = typer.Typer(help="Show or check configuration files.", no_args_is_help=True)

    @group.command("show")
    def show(
        config: str = ConfigOpt,
        example: str = typer.Option(None, "--example", metavar="NAME",
                                    help="Print a shipped example verbatim: paper, pump or competing."),
    ) -> None:
        """Print the embedded default configuration as TOML (or a checked copy of --config, or an example).

        A checked copy has every decision section with defaults filled in and validated: [model]
        (states in canonical order: new, degraded, failed), [costs], [inspection] and [objective] when
        they differ from the defaults, and [observation] (kind, labels, the state each label stands
        for, the confusion matrix). The simulator's [bearing] and [operation] are added for the
        paper's states or when the file has them, [transfer]/[background] when the file has them, and
        [fit] (written by `cbm fit`), [psa] (checked as `cbm psa` reads it) and [diagnosis] (written by
        `cbm calibrate`, checked as `cbm diagnose` reads it) as the file has them.
        Any error of the file is one line naming the field (exit code 2). --example NAME prints a
        shipped example as it is (save it, edit it, pass it as --config).
        """
        with handle_errors():
            if example is not None:
                from cbm_common import InputError
                from cbm_pomdp.case import EXAMPLES, example_text

                if config is not None:
                    raise InputError("--example", example, "give either --example or --config, not both")
                if example not in EXAMPLES:
                    raise InputError("--example", example, f"unknown example (examples: {', '.join(EXAMPLES)})")
                typer.echo(example_text(example), nl=False)
            elif config is None:
                from analysis.cli.config_doc import default_config_toml

                typer.echo(default_config_toml(), nl=False)
            else:
                from analysis.cli.inputs import read_config
                from cbm_common.config import dumps

                doc = read_config(config)  # parsed once; every section's reader gets this document
                typer.echo(dumps(checked_config(doc)), nl=False)

    app.add_typer(group, name="config")
