"""The ``cbm`` command line.

A thin Typer app: each command lives in its own module under :mod:`analysis.cli.commands` and exposes
``register(app)``; the module calls the library and renders the result. Commands are discovered at
start-up, so adding a command is adding a module. Errors follow :mod:`analysis.cli.options`: one line on
stderr, exit code 2 for bad input, 1 for an unsuccessful computation, a traceback only with
``cbm --debug``.
"""

from __future__ import annotations

import importlib
import pkgutil
import signal
import sys

import typer

from analysis.cli import commands
from analysis.cli.options import argument_values, given_twice_note, reported, set_argv, set_debug
from cbm_common.version import package_version

__all__ = ["app", "main"]

app = typer.Typer(
    name="cbm",
    help=(
        "cbm-pomdp: from bearing vibration physics to optimal condition-based maintenance.\n\n"
        "Pipeline: simulate (vibration) -> train/diagnose (posterior bank) -> fit (the chain from maintenance "
        "logs) -> evaluate/optimize/solve (maintenance policies) -> report/explain/decide (your problem's "
        "recommendation, the optimal policy read and run on a fleet) -> sweep/psa/study/reproduce (sensitivity, "
        "studies, the paper's case)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"cbm-pomdp {package_version()}")
        raise typer.Exit()


@app.callback()
def _root(
    version_: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
) -> None:
    set_debug(debug)


def _register_all() -> None:
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(app)


_register_all()


def _interrupt_again(previous):
    """A ``sys.unraisablehook``: a Ctrl-C that landed in a C callback (numba's compiler calls back into
    Python through ctypes) is printed as "Exception ignored" and swallowed there, and the command
    went on; raise SIGINT again, so that it arrives as a KeyboardInterrupt in the Python code that
    called the C library. Any other unraisable exception goes to ``previous``."""

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
            return
        previous(unraisable)

    return hook


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``cbm`` console script.

    Click's usage errors (unknown option or command, value out of range, missing option) are printed
    as one line, ``error: <what> (got <value>)``, with exit code 2, like every other input error.
    (Typer vendors Click, so its exceptions are recognised by their interface: ``format_message``
    and ``exit_code``.)
    """
    args = list(sys.argv[1:] if argv is None else argv)
    previous = sys.unraisablehook
    sys.unraisablehook = _interrupt_again(previous)
    try:
        _run(args)
    finally:
        sys.unraisablehook = previous
        set_argv([])


def _run(args: list[str]) -> None:
    reported(clear=True)
    set_argv(args)
    try:
        code = app(args=args, prog_name="cbm", standalone_mode=False)
    except typer.Abort:  # end of input at a prompt
        typer.echo("error: aborted", err=True)
        sys.exit(130)
    except KeyboardInterrupt:
        code = 130
    except Exception as exc:
        if not (hasattr(exc, "format_message") and hasattr(exc, "exit_code")):
            raise
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `cbm`: the help text, as usual
            exc.show()
            sys.exit(0)
        message = " ".join(exc.format_message().split()).rstrip(".")
        param = getattr(exc, "param", None)
        opts = list(getattr(param, "opts", None) or []) if param is not None else []
        values = argument_values(opts, args)
        if values and values[-1] not in message:
            message += f" (got {values[-1]!r})"
        message += given_twice_note(opts, bool(getattr(param, "multiple", False)), args)
        typer.echo(f"error: {message}", err=True)
        sys.exit(2)
    if code == 130 and not reported():  # Typer turns a Ctrl-C outside a command body into a silent 130
        typer.echo("error: interrupted", err=True)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
