"""The configuration file: one TOML document with a section per stage.

``[model]`` and ``[costs]`` are read by :class:`cbm_pomdp.model.CBMProblem`; later stages add their
own sections (``[bearing]``, ``[operation]``, ...), each read by the stage that owns it. This module
only assembles the embedded default document for ``cbm config show``.
"""

from __future__ import annotations

from typing import Any

import tomli_w

from cbm_pomdp import CBMProblem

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
    """TOML text of a config: one table per section, matrices written one row per line, per-state
    values (mappings) as inline tables ``{new = 15.0, severe = 25.0}``."""
    parts = []
    for section, table in data.items():
        lines = [f"[{section}]"]
        for key, value in table.items():
            if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
                rows = ",\n".join("    " + _inline(r) for r in value)
                lines.append(f"{_key(key)} = [\n{rows},\n]")
            else:
                lines.append(f"{_key(key)} = {_inline(value)}")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def _key(key: str) -> str:
    """A bare key when TOML allows one, else a quoted key (a state named ``"very worn"``)."""
    return tomli_w.dumps({key: 0}).split("=", 1)[0].strip()


def _inline(value: Any) -> str:
    """One value in TOML's inline syntax (lists and mappings on one line)."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_inline(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    return tomli_w.dumps({"x": value}).split("=", 1)[1].strip()
