"""The ``cbm`` command line.

A thin Typer app: each command lives in its own module under :mod:`analysis.commands` and exposes
``register(app)``; the module calls the library and renders the result. Commands are discovered at
start-up, so adding a command is adding a module. Errors follow :mod:`analysis._options`: one line on
stderr, exit code 2 for bad input, 1 for an unsuccessful computation, a traceback only with
``cbm --debug``.
"""

from __future__ import annotations

import importlib
import pkgutil
from importlib.metadata import PackageNotFoundError, version

import typer

from analysis import commands
from analysis._options import set_debug

__all__ = ["app", "main"]

app = typer.Typer(
    name="cbm",
    help=(
        "cbm-pomdp: from bearing vibration physics to optimal condition-based maintenance.\n\n"
        "Pipeline: simulate (vibration) -> train/diagnose (posterior bank) -> evaluate/optimize/solve "
        "(maintenance policies) -> reproduce/sweep (studies and reports)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _package_version() -> str:
    try:
        return version("cbm-pomdp")
    except PackageNotFoundError:  # running from a source tree without installation
        return "0+unknown"


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"cbm-pomdp {_package_version()}")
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


def main() -> None:
    """Entry point of the ``cbm`` console script."""
    app()
