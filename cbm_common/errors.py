"""The one error type for bad user input (config fields, file columns, CLI arguments).

``InputError`` subclasses :class:`ValueError`, so library callers can catch either. Its message is
one line that names the field and the offending value, for example::

    model.transition[1]: row must sum to 1 (got 0.9)

The ``cbm`` command prints exactly that line to stderr and exits with code 2.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import Any

__all__ = ["InputError", "nearest"]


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


def nearest(name: str, known: Sequence[str]) -> str | None:
    """The known name that a misspelt ``name`` most likely means, for an "unknown key/column" message:
    the same up to case and spaces (``Inspection``, ``inspection ``), else the closest by
    :func:`difflib.get_close_matches` (``inspected`` -> ``inspection``), else the first known name that
    begins with or contains it (``fs`` -> ``fs_hz``); ``None`` when none is near."""
    key = "".join(str(name).split()).lower()
    lowered = [str(k).lower() for k in known]
    for k, low in zip(known, lowered, strict=True):
        if key == low:
            return k
    hit = difflib.get_close_matches(key, lowered, n=1, cutoff=0.6)
    if hit:
        return known[lowered.index(hit[0])]
    if len(key) >= 2:
        return next((k for k, low in zip(known, lowered, strict=True) if low.startswith(key) or key in low), None)
    return None
