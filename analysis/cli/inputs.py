"""The inputs that several commands read: the config of ``--config``, its case and the bank of ``--bank``.

A command reads its ``--config`` once (:func:`read_config`) and hands the document to every stage
that reads a section of it (:func:`load_case`, :func:`simulator.config.load_config`, ...).

Library imports sit inside the functions: commands import this module when ``cbm`` starts, and
pandas/scipy should load only when a command runs (start-up time of ``cbm --help``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["SCHEMA_OF", "config_schema", "config_schemas", "load_case", "read_config"]


#: Section name -> (module, constant) of its :class:`~cbm_common.config.Section`, in the stage that owns it.
#: Imported only for the sections a file has: a decision config does not load the simulator.
SCHEMA_OF = {
    "model": ("cbm_pomdp.model", "MODEL"),
    "costs": ("cbm_pomdp.model", "COSTS"),
    "inspection": ("cbm_pomdp.model", "INSPECTION"),
    "objective": ("cbm_pomdp.model", "OBJECTIVE"),
    "observation": ("cbm_pomdp.observe.source", "OBSERVATION"),
    "bearing": ("simulator.geometry", "BEARING"),
    "operation": ("simulator.config", "OPERATION"),
    "transfer": ("simulator.machine", "TRANSFER"),
    "background": ("simulator.machine", "BACKGROUND"),
    "fit": ("cbm_pomdp.observe.fit", "FIT"),
    "psa": ("analysis.psa.draws", "PSA"),
    "diagnosis": ("diagnostics.envelope", "DIAGNOSIS"),
}


def config_schema(name: str) -> Any:
    """The :class:`~cbm_common.config.Section` of the section ``name`` (a :data:`cbm_common.config.SECTIONS` key)."""
    import importlib

    module, constant = SCHEMA_OF[name]
    return getattr(importlib.import_module(module), constant)


def config_schemas() -> tuple:
    """Every section's schema, in the order of :data:`cbm_common.config.SECTIONS`."""
    return tuple(config_schema(name) for name in SCHEMA_OF)


def read_config(config: Path | str | None) -> Any:
    """The document of ``--config`` (``None`` when not given), parsed once: the file, its TOML and the
    names of its sections and of every key in them are checked here; each stage checks its values."""
    if config is None:
        return None
    from cbm_common.config import read_config as _read

    doc = _read(config)
    return doc.check(*(config_schema(name) for name in doc))


def load_case(config: Any, bank: Path | None = None) -> Any:
    """The case of ``--config`` (a file name, or the document :func:`read_config` gave) with the bank of
    ``--bank`` if given (it overrides the config's bank); without ``--config`` the paper's case."""
    from cbm_pomdp import PosteriorBank
    from cbm_pomdp import load_case as _load_case

    doc = read_config(config) if isinstance(config, (str, Path)) else config
    return _load_case(doc, None if bank is None else PosteriorBank.read(bank))
