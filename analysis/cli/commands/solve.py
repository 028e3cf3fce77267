"""``cbm solve``: optimal policies with lower and upper bounds.

Two paths share the command:

* ``cbm solve --pomdp FILE``: any finite POMDP in Cassandra's ``.POMDP`` format, solved by point-based
  value iteration (:mod:`cbm_pomdp.finite.pbvi`); the value and bounds are at the file's start belief, in the
  file's own sense (reward or cost).
* ``cbm solve [--config] [--bank] --solver ...``: the CBM problem.

Both call :func:`cbm_pomdp.solve` (imported lazily so that ``cbm --help`` stays fast): the method's
solver from the registry, with the options the method takes (:func:`cbm_pomdp.solver_settings`).

An option that the chosen path would ignore (``--resolution`` without grid-lp/all, ``--out`` for a
result without a policy file, ``--discount`` without ``--pomdp``, ``--persistent`` with it) is refused
with exit code 2.

``--format json`` prints the result's ``to_dict()`` (value, lower_bound, upper_bound, iterations,
seconds, n_alpha, n_beliefs, status, ...). Exit code 0 on a certified result, 1 when the solver
stopped at a limit (the bounds are still printed), 2 on bad input.
"""

from __future__ import annotations

import math
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from analysis.cli.options import (
    BankOpt,
    ConfigOpt,
    Format,
    FormatOpt,
    PersistentOpt,
    command_started,
    deprecated_option,
    echo_err,
    echo_json,
    fail,
    handle_errors,
    renamed,
)
from cbm_pomdp import METHODS

__all__ = ["SolverName", "register", "render"]


#: Seconds the solver gets at least, however long start-up took (it runs at least one round anyway).
MIN_SOLVER_S = 0.01

#: ``--solver`` choices: the methods of the registry (:data:`cbm_pomdp.METHODS`).
SolverName = Enum("SolverName", {m.replace("-", "_"): m for m in METHODS}, type=str)


def render(d: dict[str, Any]) -> str:
    """A small two-column table of a result dict."""
    keys = ["status", "value", "lower_bound", "upper_bound", "abs_gap", "rel_gap", "iterations", "seconds", "n_alpha",
            "n_beliefs", "cost_rate", "message"]
    rows = []
    for k in keys + [k for k in d if k not in keys and k != "success"]:
        if k not in d:
            continue
        v = d[k]
        if isinstance(v, float):
            v = "nan" if not math.isfinite(v) else f"{v:.6g}"
        elif isinstance(v, (dict, list, tuple)):
            continue
        rows.append((k, str(v)))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def _model(pomdp: Path | None, config: Path | None, bank: Path | None, discount: float | None,
           max_memory_gib: float | None = None) -> tuple[Any, list[str]]:
    """The model to solve: the ``.POMDP`` file, or the CBM problem observed through the bank; and the
    header lines naming a general problem's states, costs and labels (none for a file or the paper's states)."""
    if pomdp is not None:
        from cbm_pomdp import read_pomdp

        limit = None if max_memory_gib is None else max_memory_gib * 2**30
        return read_pomdp(pomdp, discount=discount, max_memory=limit), []
    from analysis.cli.inputs import load_case
    from analysis.output.describe import observation_note, problem_line

    case = load_case(config, bank)
    head = [] if case.problem.is_paper_layout else [problem_line(case.problem), observation_note(case)]
    return case.pomdp, head


def register(app: typer.Typer) -> None:
    @app.command("solve")
    def solve(
        pomdp: Path = typer.Option(None, "--pomdp", dir_okay=False,
                                   help="Solve this Cassandra .POMDP file instead of the CBM problem."),
        config: Path = ConfigOpt,
        bank: Path = BankOpt,
        solver: SolverName = typer.Option(SolverName.auto, "--solver", case_sensitive=False,
                                          help="auto (default; with --pomdp: hsvi, then pbvi, or with --horizon "
                                               "the finite-horizon value; for the CBM problem: the policy "
                                               "solver's bounds, then for up to 5 alive states the grid-vi lower "
                                               "bound until the gap is met); pbvi (point-based VI with bounds); "
                                               "hsvi, sarsop (heuristic belief search, both bounds; for the CBM "
                                               "problem over the same renewal bounds as pbvi); lp-mdp (MDP LPs: "
                                               "fully observed bound), grid-lp (belief-grid LP bound), grid-vi "
                                               "(CBM problem: belief-grid lower bound by value iteration on "
                                               "refining grids), all (pbvi and grid-lp: a gap certified by two "
                                               "methods). See docs/pomdp-solver.md and docs/lp-bounds.md."),
        abs_gap: float = typer.Option(None, "--abs-gap", min=0.0,
                                      help="With --pomdp: stop when upper - lower <= ABS_GAP at the start belief, "
                                           "in the file's units (default 1e-3)."),
        rel_gap: float = typer.Option(None, "--rel-gap", min=0.0,
                                      help="CBM problem: stop when (upper - lower) / upper <= REL_GAP (default "
                                           "1e-3, i.e. 0.1 % of the cost rate)."),
        gap: float = deprecated_option("--gap", "--abs-gap (with --pomdp) or --rel-gap"),
        time_limit: float = typer.Option(60.0, "--time-limit", min=0.0, help="Wall-time limit of the command in "
                                         "seconds: start-up and reading the inputs count against it, the solver "
                                         "gets the rest (at least one round), less a reserve for writing."),
        resolution: int = typer.Option(None, "--resolution", min=1,
                                       help="Grid resolution m of grid-lp/all (CBM: default 30; --pomdp: "
                                            "adds a Freudenthal grid to the reachable beliefs)."),
        persistent: bool = PersistentOpt,
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of the solver's random choices."),
        discount: float = typer.Option(None, "--discount", min=0.0, max=1.0,
                                       help="With --pomdp: the discount of a file without a 'discount:' line "
                                            "(a line in the file wins); also accepts 'values: rewards'."),
        out: Path = typer.Option(None, "--out", dir_okay=False,
                                 help="Save the policy (pomdp-solve .alpha format for --pomdp; JSON for the CBM "
                                      "pbvi/hsvi/sarsop policy, default ./cbm_pomdp_policy.json); written "
                                      "atomically."),
        horizon: int = typer.Option(None, "--horizon", min=1,
                                    help="With --pomdp and --solver auto: the best value over N decisions (exact "
                                         "belief tree, or point-based bounds when it is too large); the route for "
                                         "files with 'discount: 1'."),
        max_memory: float = typer.Option(None, "--max-memory", min=0.0,
                                         help="GiB a .POMDP file's dense model may take (default 4; never more "
                                              "than the memory available); larger declared sizes are refused."),
        fmt: Format = FormatOpt,
    ) -> None:
        """Solve a POMDP (--pomdp FILE) or the CBM problem; print the value with lower and upper bounds.

        Examples: `cbm solve --pomdp tiger.95.POMDP --abs-gap 1e-3 --out tiger.alpha --format json`;
        `cbm solve --solver pbvi --format json`; `cbm solve --solver hsvi --format json`.
        """
        with handle_errors():
            import time

            started = command_started(time.perf_counter())
            if time_limit <= 0:
                fail(f"--time-limit: must be > 0 (got {time_limit!r})")
            # options that the chosen path would ignore are refused, not dropped silently
            if resolution is not None and solver not in (SolverName.grid_lp, SolverName.all):
                fail(f"--resolution: only applies to --solver grid-lp or all (got {resolution} with {solver.value})")
            if out is not None and solver in (SolverName.lp_mdp, SolverName.grid_lp, SolverName.grid_vi):
                fail(f"--out: the {solver.value} result has no savable policy; use --solver pbvi or all "
                     f"(got {str(out)!r})")
            if pomdp is not None and rel_gap is not None:
                fail(f"--rel-gap: applies to the CBM problem; with --pomdp use --abs-gap (got {rel_gap!r})")
            if pomdp is None and abs_gap is not None:
                fail(f"--abs-gap: applies with --pomdp; the CBM problem stops at --rel-gap (got {abs_gap!r})")
            if pomdp is not None:
                stop_gap = renamed(abs_gap, gap, "--abs-gap", "--gap", 1e-3)
            else:
                stop_gap = renamed(rel_gap, gap, "--rel-gap", "--gap", 1e-3)
            if pomdp is None and discount is not None:
                fail(f"--discount: only applies with --pomdp (got {discount!r})")
            if pomdp is not None and persistent:
                fail("--persistent: only applies to the CBM problem (a .POMDP file has no posterior bank)")
            if persistent:
                fail("--persistent: the POMDP assumes i.i.d. observations given the state; solve without it and "
                     "evaluate its policy with `cbm evaluate --persistent`")
            if out is not None:
                from cbm_common import check_writable

                check_writable(out, "--out")
            if pomdp is not None and (config is not None or bank is not None):
                fail("--pomdp cannot be combined with --config or --bank")
            from cbm_pomdp import solve as solve_model
            from cbm_pomdp import solver_settings

            kind = "finite" if pomdp is not None else "maintenance"
            if horizon is not None and (kind != "finite" or solver.value != "auto"):
                fail(f"--horizon: applies to a .POMDP file with --solver auto (got {horizon!r})")
            settings = {"time_limit": time_limit, "seed": seed, "resolution": resolution, "horizon": horizon,
                        "progress": True}  # a progress bar shows only on a terminal (cbm_common.progress)
            if kind == "finite":  # files stop at the absolute gap alone (rel_gap 0: never met before it)
                settings.update(abs_gap=stop_gap, rel_gap=0.0)
            else:
                settings["rel_gap"] = stop_gap
            # the options every method is offered; each solver takes its own (the method is checked before
            # any file is read)
            solver_settings(solver.value, kind)
            if pomdp is None and max_memory is not None:
                fail(f"--max-memory: only applies with --pomdp (got {max_memory!r})")
            model, head = _model(pomdp, config, bank, discount, max_memory)
            if kind == "maintenance" and model.problem.discount is not None:
                kind = "discounted"  # the config's objective: its flat discounted POMDP's solver
            own = solver_settings(solver.value, model)
            if kind == "finite" and model.discount >= 1.0 and horizon is None:
                from cbm_pomdp.finite.finite_horizon import undiscounted_message

                fail(f"--pomdp: {undiscounted_message(model)}; e.g. --solver auto --horizon 50 (got {str(pomdp)!r})")
            # the limit is the command's: what start-up and reading took is the solver's no more, and a reserve
            # (a tenth of the limit, at most 1 s) is kept for saving the policy, printing and exiting
            left = time_limit - (time.perf_counter() - started) - min(1.0, 0.1 * time_limit)
            settings["time_limit"] = max(left, MIN_SOLVER_S)
            result = solve_model(model, solver.value, **{k: v for k, v in settings.items() if k in own})
            if result.status.value == "time_limit":
                import dataclasses

                result = dataclasses.replace(result, message=f"time limit {time_limit:g} s reached (the solver "
                                             f"had {settings['time_limit']:.3g} s of it after start-up)")
            if (pomdp is None and out is None and kind == "maintenance"
                    and solver in (SolverName.pbvi, SolverName.hsvi, SolverName.sarsop, SolverName.auto)):
                from cbm_pomdp.policies.belief_policy import DEFAULT_POLICY_PATH

                out = DEFAULT_POLICY_PATH  # the CBM policy is always saved (docs/pomdp-cbm.md)
            if out is not None and result.policy is not None:
                save = getattr(result.policy, "save", None)
                if save is None:
                    fail(f"--out: the {result.method} result has no savable policy")
                save(out)
            d = result.to_dict()
            if fmt == Format.json:
                echo_json(d)
            elif fmt == Format.csv:
                import pandas as pd

                typer.echo(pd.DataFrame([{k: v for k, v in d.items() if not isinstance(v, (dict, list))}])
                           .to_csv(index=False), nl=False)
            else:
                typer.echo("\n".join([*head, *([""] if head else []), render(d)]))
            if head and fmt != Format.table:
                echo_err("\n".join(head))
            if out is not None:
                echo_err(f"policy written to {out}")
            if not result.success:
                if result.failed:  # an LP failed: no result
                    fail(f"{result.method}: solver status {result.status.value}: {result.message}", code=2)
                echo_err(f"note: not converged ({result.status.value}): {result.message}")
                raise typer.Exit(1)
