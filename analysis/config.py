"""The configuration file: one TOML document with a section per stage.

``[model]`` and ``[costs]`` are read by :class:`cbm_pomdp.model.CBMProblem`; later stages add their
own sections (``[bearing]``, ``[operation]``, ...), each read by the stage that owns it. This module
only assembles the embedded default document for ``cbm config show``.
"""

from __future__ import annotations

from typing import Any

import tomli_w

from cbm_pomdp.model import CBMProblem

__all__ = ["default_config", "default_config_toml"]


def default_config() -> dict[str, Any]:
    """The embedded default configuration as nested dicts (the paper's case)."""
    return CBMProblem.paper().to_dict()


def default_config_toml() -> str:
    """The embedded default configuration as TOML text."""
    header = (
        "# cbm-pomdp configuration: the embedded default (the paper's case).\n"
        "# model.transition: rows and columns H, O, I, B, F (eq. 14 of the paper).\n"
    )
    return header + tomli_w.dumps(default_config(), multiline_strings=False)
