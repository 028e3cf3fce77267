"""Validation of the stopping settings every solver shares (a light module: the command line checks a
solver's settings before it loads the solver's numerical stack)."""

from __future__ import annotations

import math

from cbm_common import InputError

__all__ = ["check_limits"]


def check_limits(rel_gap: float | None = None, time_limit: float | None = None, abs_gap: float | None = None) -> None:
    """Refuse a gap that is not a finite number >= 0 or a time limit that is not > 0 (naming the parameter)."""
    for name, v in (("rel_gap", rel_gap), ("abs_gap", abs_gap)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InputError(name, v, "must be a number >= 0")
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise InputError("time_limit", time_limit, "must be > 0 (seconds)")
