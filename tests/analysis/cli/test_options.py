"""The options every command shares: renamed spellings kept for one release, and their refusals."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.cli.options import RENAMED_OPTIONS_REMOVED_IN, renamed
from cbm_common import InputError
from cbm_pomdp.case import example_text

from ._cli import one_line_error

runner = CliRunner()
OLD = ("--gap", "--pomdp-gap", "--pomdp-time-limit")


def test_renamed_takes_either_spelling_and_refuses_both(capsys):
    assert renamed(None, None, "--rel-gap", "--gap", 1e-3) == 1e-3
    assert renamed(0.02, None, "--rel-gap", "--gap", 1e-3) == 0.02
    assert capsys.readouterr().err == ""
    assert renamed(None, 0.05, "--rel-gap", "--gap", 1e-3) == 0.05
    err = capsys.readouterr().err
    assert "--gap is deprecated" in err and RENAMED_OPTIONS_REMOVED_IN in err and "--rel-gap" in err
    with pytest.raises(InputError) as exc:
        renamed(0.02, 0.05, "--rel-gap", "--gap", 1e-3)
    assert exc.value.field == "--gap" and "--rel-gap" in str(exc.value)


@pytest.mark.parametrize("argv", [
    ["report", "--gap", "0.01", "--rel-gap", "0.01"],
    ["sweep", "--grid", "C_I=1:2:2", "--pomdp-gap", "0.01", "--rel-gap", "0.01"],
    ["sweep", "--grid", "C_I=1:2:2", "--pomdp-time-limit", "5", "--time-limit", "5"],
    ["psa", "--pomdp-gap", "0.01", "--rel-gap", "0.01"],
    ["solve", "--gap", "0.01", "--rel-gap", "0.01"],
])
def test_an_old_and_a_new_spelling_together_are_one_line_errors(tmp_path, argv):
    if argv[0] == "psa":
        (tmp_path / "pump.toml").write_text(example_text("pump"))
        argv = [*argv, "--config", str(tmp_path / "pump.toml"), "--draws", "2"]
    res = runner.invoke(app, [*argv, "--out", str(tmp_path / "out")] if argv[0] != "solve" else argv)
    one_line_error(res, next(a for a in argv if a in OLD), "deprecated spelling")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["report", "sweep", "psa"])
def test_the_old_spellings_are_hidden_from_help(command):
    res = runner.invoke(app, [command, "--help"])
    assert res.exit_code == 0
    assert "--rel-gap" in res.output and "--time-limit" in res.output
    assert "--pomdp-gap" not in res.output and "--gap " not in res.output


def test_an_old_spelling_alone_works_with_a_note(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the CBM policy is saved in the working folder, not in the repository's
    res = runner.invoke(app, ["solve", "--gap", "0.5", "--time-limit", "5", "--format", "json"])
    assert res.exit_code == 0, res.output
    assert "--gap is deprecated" in res.stderr and "use --rel-gap" in res.stderr


def _warning_app():
    """A command that meets a numpy RuntimeWarning, then is refused (or not): handle_errors as every command."""
    import numpy as np
    import typer

    from analysis.cli.options import handle_errors

    tiny = typer.Typer()

    @tiny.command()
    def run(refuse: bool = typer.Option(False, "--refuse")) -> None:
        with handle_errors():
            with np.errstate(divide="warn", invalid="warn"):
                rate = np.float64(1.0) / np.zeros(1)  # RuntimeWarning: divide by zero
                np.array([np.nan]).astype(np.int64)  # RuntimeWarning: invalid value encountered in cast
            if refuse:
                raise InputError("rate", float(rate[0]), "must be finite")
            typer.echo("done")

    return tiny


def _invoke_printing_warnings(args):
    """Invoke the command with warnings printed to its stderr, as in a terminal (pytest records them instead)."""
    import sys
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        return runner.invoke(_warning_app(), args)


def test_warnings_on_the_way_to_a_refusal_are_not_shown_only_the_one_line():
    res = _invoke_printing_warnings(["--refuse"])
    one_line_error(res, "rate: must be finite", "inf")
    assert "Warning" not in res.stderr


def test_warnings_of_a_command_that_succeeds_are_still_shown():
    res = _invoke_printing_warnings([])
    assert res.exit_code == 0 and res.stdout == "done\n"
    assert "RuntimeWarning: divide by zero" in res.stderr and "RuntimeWarning: invalid value encountered in cast" \
        in res.stderr
