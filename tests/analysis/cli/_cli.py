"""Checks shared by the command-line tests."""

from __future__ import annotations


def one_line_error(res, *needles: str, code: int = 2) -> str:
    """A refused command (a Typer ``CliRunner`` result): exit ``code``, no traceback, exactly one line
    ``error: ...`` on stderr holding every needle, nothing on stdout. Returns that line."""
    assert res.exit_code == code, (res.exit_code, res.output)
    assert "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert res.stdout == "", res.stdout
    return lines[0]
