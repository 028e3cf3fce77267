"""The configuration file: one TOML document with a section per stage.

``[model]`` and ``[costs]`` are read by :class:`cbm_pomdp.model.CBMProblem`; later stages add their
own sections (``[bearing]``, ``[operation]``, ...), each read by the stage that owns it. This module
only assembles the embedded default document for ``cbm config show``.
"""

from __future__ import annotations

from typing import Any

import tomli_w

from cbm_pomdp.model import CBMProblem

__all__ = ["default_config", "default_config_toml", "dumps"]


def default_config() -> dict[str, Any]:
    """The embedded default configuration as nested dicts (the paper's case)."""
    from simulator.config import default_sections

    return {**CBMProblem.paper().to_dict(), **default_sections()}


def default_config_toml() -> str:
    """The embedded default configuration as TOML text."""
    header = (
        "# cbm-pomdp configuration: the embedded default (the paper's case).\n"
        "# model.transition: rows and columns H, O, I, B, F (eq. 14 of the paper).\n"
    )
    return header + dumps(default_config())


def dumps(data: dict[str, Any]) -> str:
    """TOML text of a config: one table per section, matrices written one row per line."""
    parts = []
    for section, table in data.items():
        lines = [f"[{section}]"]
        for key, value in table.items():
            if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
                rows = ",\n".join("    " + _inline(r) for r in value)
                lines.append(f"{key} = [\n{rows},\n]")
            else:
                lines.append(tomli_w.dumps({key: value}).rstrip("\n"))
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def _inline(row: list) -> str:
    return "[" + ", ".join(tomli_w.dumps({"x": v}).split("=", 1)[1].strip() for v in row) + "]"
