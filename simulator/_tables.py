"""Helpers shared by the frozen input dataclasses (:class:`~simulator.geometry.BearingGeometry`,
:class:`~simulator.config.Operation`, :class:`~simulator.defects.Defect`, the machine tables of
:mod:`simulator.machine`): the number check and building a dataclass from its config table. Files are
read by :func:`cbm_common.config.read_config`, once per command.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, fields
from typing import Any, TypeVar

from cbm_common import InputError
from cbm_common.config import Section

__all__ = ["from_table", "is_finite_number", "section_of"]

T = TypeVar("T")


def is_finite_number(value: Any) -> bool:
    """True for a finite ``int`` or ``float`` (``bool`` excluded)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def section_of(cls: type, name: str, nested: dict[str, Section] | None = None) -> Section:
    """The config section whose keys are the fields of the dataclass ``cls``."""
    return Section(name, tuple(f.name for f in fields(cls)), nested or {})


def from_table(cls: type[T], data: Any, section: Section | str, where: str | None = None) -> T:
    """``cls(**data)`` for a table of ``section`` (its :class:`Section`, or its name: the keys are then
    ``cls``'s fields); missing keys take the defaults, missing required keys and unknown keys are errors.
    ``where`` names the table in errors (default the section's name)."""
    if isinstance(section, str):
        section = section_of(cls, section)
    table = section.check(data, where)
    for f in fields(cls):
        if f.name not in table and f.default is MISSING and f.default_factory is MISSING:
            raise InputError(f"{where or section.name}.{f.name}", None, "required")
    return cls(**table)
