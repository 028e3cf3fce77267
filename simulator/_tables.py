"""Helpers shared by the frozen input dataclasses (:class:`~simulator.geometry.BearingGeometry`,
:class:`~simulator.config.Operation`, :class:`~simulator.defects.Defect`, the machine tables of
:mod:`simulator.machine`): the number check, reading a TOML file, and building a dataclass from a
TOML table with unknown keys rejected.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from cbm_common import InputError

__all__ = ["from_table", "is_finite_number", "read_toml"]

T = TypeVar("T")


def is_finite_number(value: Any) -> bool:
    """True for a finite ``int`` or ``float`` (``bool`` excluded)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def from_table(cls: type[T], data: Any, section: str) -> T:
    """``cls(**data)`` for the ``[section]`` table; missing keys take the defaults, unknown keys are errors."""
    if not isinstance(data, dict):
        raise InputError(section, data, "must be a table")
    allowed = {f.name for f in fields(cls)}
    for key in data:
        if key not in allowed:
            raise InputError(f"{section}.{key}", data[key], f"unknown key (allowed: {', '.join(sorted(allowed))})")
    return cls(**data)


def read_toml(path: str | Path, field: str = "config") -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error is an :class:`InputError` naming ``field``."""

    p = Path(path)
    if not p.is_file():
        raise InputError(field, str(p), "file not found")
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(field, str(p), f"not valid TOML: {exc}") from None
