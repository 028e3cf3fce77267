"""The embedded default configuration that ``cbm config show`` prints (the paper's case).

One TOML document holds a section per stage (``docs/configuration.md``); each stage gives the
default of its own sections (:meth:`cbm_pomdp.model.CBMProblem.to_dict`,
:func:`simulator.config.default_sections`), and :func:`cbm_common.config.dumps` writes them.
"""

from __future__ import annotations

from typing import Any

from cbm_pomdp import CBMProblem

__all__ = ["default_config", "default_config_toml"]


def default_config() -> dict[str, Any]:
    """The embedded default configuration as nested dicts (the paper's case)."""
    from simulator.config import default_sections

    return {**CBMProblem.paper().to_dict(), **default_sections()}


def default_config_toml() -> str:
    """The embedded default configuration as TOML text."""
    from cbm_common.config import dumps

    header = ("cbm-pomdp configuration: the embedded default (the paper's case).\n"
              "model.transition: rows and columns H, O, I, B, F (eq. 14 of the paper).")
    return dumps(default_config(), header)
