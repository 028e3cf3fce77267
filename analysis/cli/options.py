"""Shared pieces of the ``cbm`` command line: common options and the error contract.

Every command body runs inside :func:`handle_errors`, which turns bad input into one line on stderr
and exit code 2 (no traceback unless ``--debug`` was given to ``cbm``). Options that several
commands share are defined once here so that their names, defaults and help text match.
"""

from __future__ import annotations

import contextlib
import json
import sys
import traceback
from collections.abc import Iterator
from enum import Enum
from pathlib import Path
from typing import Any

import typer

from cbm_common import InputError
from cbm_pomdp import SolverError

__all__ = [
    "BankOpt",
    "ConfigOpt",
    "Format",
    "FormatOpt",
    "PersistentOpt",
    "SeedOpt",
    "debug_enabled",
    "deprecated_option",
    "echo_json",
    "fail",
    "argument_values",
    "command_started",
    "flag_of",
    "given_twice_note",
    "handle_errors",
    "jsonable",
    "renamed",
    "reported",
    "set_argv",
    "set_debug",
]

_DEBUG = {"on": False}


def set_debug(on: bool) -> None:
    """Switch tracebacks on for the rest of this process (``cbm --debug``)."""
    _DEBUG["on"] = bool(on)


def debug_enabled() -> bool:
    return _DEBUG["on"]


class Format(str, Enum):
    """Output format of a result-printing command."""

    table = "table"
    json = "json"
    csv = "csv"


def fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on one line to stderr and exit with ``code``."""
    text = " ".join(str(message).split())
    typer.echo(f"error: {text}", err=True)
    _DEBUG["reported"] = True
    raise typer.Exit(code)


def reported(clear: bool = False) -> bool:
    """Whether :func:`fail` printed an error since the last ``reported(clear=True)`` (one line, never two)."""
    was = bool(_DEBUG.get("reported"))
    if clear:
        _DEBUG["reported"] = False
    return was


#: Library parameter names whose command-line option is named otherwise (parameter -> option name).
PARAMETER_ALIASES = {"method": "solver", "spec": "policy", "family": "policy", "fs_hz": "fs", "hop_s": "hop",
                     "k": "mc", "data": "healthy"}

BUG_HINT = ("this is a bug in cbm-pomdp, not a problem with your input: rerun with `cbm --debug ...` and "
            "report the traceback")


#: The command line of the running ``cbm`` (set by :func:`analysis.cli.app.main`), for :func:`given_twice_note`.
_ARGV: list[str] = []


def set_argv(args: list[str]) -> None:
    """Remember the command line, so that a refusal can say when its option was given several times, and
    when the command began (:func:`command_started`; an empty list forgets both)."""
    _ARGV[:] = [str(a) for a in args]
    _STARTED[:] = [_process_start()] if args else []


#: ``time.perf_counter()`` when the running ``cbm`` process began (set with the command line).
_STARTED: list[float] = []


def _process_start() -> float:
    """``time.perf_counter()`` at this process's start (Linux: ``/proc/self/stat``), else now."""
    import os
    import time

    now = time.perf_counter()
    try:
        with open("/proc/self/stat") as fh:
            ticks = float(fh.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime: clock ticks since boot
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - age if 0 <= age < 10 else now  # a process older than its command (a caller of main()): from now


def command_started(fallback: float) -> float:
    """``time.perf_counter()`` at which the running ``cbm`` command began: the process's start when run as
    the console script (its imports count), else ``fallback`` (the command body's own start, in-process)."""
    return min(_STARTED[0], fallback) if _STARTED else fallback


def argument_values(param_opts: list[str], argv: list[str]) -> list[str]:
    """Every raw value given on the command line for an option, in order (``--opt V``, ``--opt=V``, ``-oV``).

    Click keeps the last one of an option given several times, so that is the one an error is about.
    """
    values = []
    for i, tok in enumerate(argv):
        if tok == "--":  # the rest are arguments
            break
        for opt in param_opts:
            if tok == opt and i + 1 < len(argv):
                values.append(argv[i + 1])
            elif opt.startswith("--") and tok.startswith(opt + "="):
                values.append(tok[len(opt) + 1:])
            elif len(opt) == 2 and not tok.startswith("--") and tok.startswith(opt) and len(tok) > 2:
                values.append(tok[2:])
    return values


def given_twice_note(opts: list[str], multiple: bool = False, argv: list[str] | None = None) -> str:
    """``"; --cycles was given 2 times, the last value counts"`` when a single-valued option (one of its
    spellings ``opts``) appears more than once on the command line, else ``""``."""
    values = argument_values(opts, _ARGV if argv is None else argv)
    if len(values) > 1 and not multiple and opts:
        return f"; {max(opts, key=len)} was given {len(values)} times, the last value counts"
    return ""


def _current_option(field: str) -> Any:
    """The current command's option that a library parameter name (or a flag) stands for, else ``None``."""
    try:  # Typer >= 0.16 vendors Click: its context is the active one
        from typer._click.globals import get_current_context
    except ImportError:  # older Typer runs on Click itself
        from click import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is None:
        return None
    head = field.partition(".")[0]
    for p in ctx.command.params:
        opts = getattr(p, "opts", None) or []
        if opts and opts[0].startswith("-") and (p.name in (head, PARAMETER_ALIASES.get(head)) or head in opts):
            return p
    return None


def flag_of(field: str) -> str:
    """The command-line option of a library parameter name (``time_limit`` -> ``--time-limit``).

    Looks the name up among the current command's options (by their Python name, then through
    :data:`PARAMETER_ALIASES`); a field that is no option of the command (``costs.preventive``) is
    returned unchanged, and so is a field inside an option the user did not give (``bank.p_H`` of a
    bank that the config's ``[observation]`` named rather than ``--bank``). The one place where
    parameter names become flags.
    """
    try:  # Typer >= 0.16 vendors Click: its context is the active one
        from typer._click.globals import get_current_context
    except ImportError:  # older Typer runs on Click itself
        from click import get_current_context

    ctx = get_current_context(silent=True)
    if ctx is None or field.startswith("-"):
        return field
    head, dot, rest = field.partition(".")
    by_name = {p.name: p for p in ctx.command.params if getattr(p, "opts", None) and p.opts[0].startswith("-")}
    for name in (head, PARAMETER_ALIASES.get(head)):
        opt = by_name.get(name) if name else None
        if opt is not None:
            if rest and ctx.params.get(opt.name) is None:
                return field  # "bank.p_H" of a bank the config named, not one given as --bank
            flag = max(opt.opts, key=len)
            return flag + (dot + rest if rest else "")
    return field


@contextlib.contextmanager
def handle_errors() -> Iterator[None]:
    """Map exceptions from the library onto the CLI's exit codes (:func:`_map_errors`), and hold back the
    warnings raised meanwhile: a refused command prints its one line and nothing else (a numpy
    ``RuntimeWarning`` on the way to a refusal is not for the user; ``cbm --debug`` shows them), one
    that ends otherwise shows them at its end, through the filters in force."""
    import warnings

    reported(clear=True)
    try:
        with warnings.catch_warnings(record=True) as held:
            with _map_errors():
                yield
    except typer.Exit as exc:
        if not (exc.exit_code and reported()) or debug_enabled():
            _show(held)
        raise
    except BaseException:  # with --debug the traceback of a bug: its warnings too
        _show(held)
        raise
    _show(held)


def _show(held: list) -> None:
    import warnings

    for w in held:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


@contextlib.contextmanager
def _map_errors() -> Iterator[None]:
    """Map exceptions from the library onto the CLI's exit codes.

    * :class:`InputError` (its field named as the command's flag, :func:`flag_of`) and ``OSError``
      (a file that cannot be read or written): bad input, one line, exit code 2;
    * :class:`~cbm_pomdp.results.SolverError` (a computation that cannot give a result): one line,
      exit code 1;
    * :class:`typer.Exit` raised by a command: its own code;
    * ``KeyboardInterrupt``: "interrupted", exit code 130;
    * anything else (``KeyError``, ``ValueError``, ...) is a bug, not bad input: one line with a
      bug-report hint, exit code 1, and the traceback with ``cbm --debug``.
    """
    try:
        yield
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        fail("interrupted", code=130)
    except InputError as exc:
        if debug_enabled():
            traceback.print_exc()
        msg, flag = str(exc), flag_of(str(exc.field))
        if flag != exc.field and msg.startswith(str(exc.field)):
            msg = flag + msg[len(str(exc.field)):]
        opt = _current_option(flag)  # the value refused by the command, given twice: say which one counted
        if opt is not None:
            msg += given_twice_note(list(opt.opts), bool(getattr(opt, "multiple", False)))
        fail(msg, code=2)
    except SolverError as exc:  # a computation that cannot give a result (not a bug, not bad input)
        if debug_enabled():
            traceback.print_exc()
        fail(str(exc), code=1)
    except OSError as exc:
        if debug_enabled():
            traceback.print_exc()
        msg = str(exc)
        if exc.filename is not None and str(exc.filename) not in msg:
            msg = f"{exc.filename}: {msg}"
        fail(msg or type(exc).__name__, code=2)
    except Exception as exc:
        if debug_enabled():
            raise
        fail(f"internal error ({type(exc).__name__}: {exc}); {BUG_HINT}", code=1)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (NaN becomes null)."""
    typer.echo(json.dumps(jsonable(obj), indent=2, allow_nan=False))


def jsonable(obj: Any) -> Any:
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Enum):
        return obj.value
    return obj


ConfigOpt = typer.Option(
    None,
    "--config",
    help="Problem configuration (TOML). Default: the embedded paper case (see `cbm config show`).",
    exists=False,
    dir_okay=False,
)
BankOpt = typer.Option(
    None,
    "--bank",
    help="Posterior bank (CSV or Parquet with columns state, p_H, p_O, p_I, p_B[, defect_id]). "
    "Default: the embedded bank.",
    dir_okay=False,
)
PersistentOpt = typer.Option(
    False,
    "--persistent/--iid",
    help="Defect-persistent draws (one defect per fault episode) instead of i.i.d. draws given the state.",
)
SeedOpt = typer.Option(0, "--seed", min=0, help="Seed of every random draw (results are reproducible).")
FormatOpt = typer.Option(Format.table, "--format", help="Output format.", case_sensitive=False)


def echo_err(message: str) -> None:
    """Print a line to stderr (progress notes, warnings), keeping stdout clean for data."""
    print(message, file=sys.stderr)


#: The release that drops the option spellings this one renamed (until then they work, with a note).
RENAMED_OPTIONS_REMOVED_IN = "0.2.0"


def deprecated_option(old: str, new: str) -> Any:
    """A hidden option ``old``: the spelling of ``new`` before this release, kept for one release
    (read it with :func:`renamed`)."""
    return typer.Option(None, old, hidden=True,
                        help=f"Deprecated spelling of {new}; removed in {RENAMED_OPTIONS_REMOVED_IN}.")


def renamed(value: Any, old_value: Any, new: str, old: str, default: Any) -> Any:
    """The value given as ``new`` or, with a note on stderr, as its deprecated spelling ``old``; ``default``
    when neither was given. Both at once is refused (one line naming ``old``)."""
    if old_value is None:
        return default if value is None else value
    if value is not None:
        raise InputError(old, old_value, f"give {new} only ({old} is its deprecated spelling)")
    from cbm_common.deprecation import deprecation_message

    echo_err(f"note: {deprecation_message(old, new, RENAMED_OPTIONS_REMOVED_IN)}")
    return old_value
