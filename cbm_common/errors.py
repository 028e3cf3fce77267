"""The one error type for bad user input (config fields, file columns, CLI arguments).

``InputError`` subclasses :class:`ValueError`, so library callers can catch either. Its message is
one line that names the field and the offending value, for example::

    model.transition[1]: row must sum to 1 (got 0.9)

The ``cbm`` command prints exactly that line to stderr and exits with code 2.
"""

from __future__ import annotations

from typing import Any

__all__ = ["InputError"]


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


class InputError(ValueError):
    """Invalid user input.

    Parameters
    ----------
    field:
        Dotted name of the offending field (``"costs.preventive"``, ``"time_limit"``, ``"bank.p_H"``);
        the command line shows a parameter name as its flag (``--time-limit``).
    value:
        The value that was given; it is shown with ``repr`` (shortened to one line).
    problem:
        What is wrong, phrased as the rule that was broken (``"must be >= 0"``).
    """

    def __init__(self, field: str, value: Any, problem: str) -> None:
        self.field = field
        self.value = value
        self.problem = problem
        super().__init__(f"{field}: {problem} (got {_short(value)})")
