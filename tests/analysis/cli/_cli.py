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


class _QuietBar:
    """A progress bar that shows nothing (it iterates ``iterable`` when given one)."""

    def __init__(self, iterable=None):
        self.iterable = iterable

    def __iter__(self):
        return iter(self.iterable)

    def update(self, n=1):
        pass

    def set_postfix_str(self, *a, **k):
        pass

    def close(self):
        pass


def spy_progress(monkeypatch) -> list[tuple[str | None, bool]]:
    """Replace ``cbm_common.progress.progress_bar`` by a quiet bar that records each request: the returned
    list fills with ``(desc, enabled)`` for every bar a command asks for."""
    from cbm_common import progress

    asked: list[tuple[str | None, bool]] = []

    def bar(iterable=None, *, enabled=True, **options):
        asked.append((options.get("desc"), enabled))
        return _QuietBar(iterable)

    monkeypatch.setattr(progress, "progress_bar", bar)
    return asked
