"""A maintenance case: a problem and where its observations come from, read from one config.

:func:`load_case` reads a TOML config (``docs/configuration.md``): the decision sections
(``[model]``, ``[costs]``, ``[inspection]``, ``[objective]``, :class:`~cbm_pomdp.model.CBMProblem`) and
``[observation]`` (:class:`~cbm_pomdp.observe.source.ObservationSource`). Without a config it is the
paper's case with the embedded bank. :func:`example` loads one of the shipped examples
(:data:`EXAMPLES`), which ``cbm config show --example NAME`` prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from cbm_common import InputError
from cbm_common.config import ConfigDocument, read_config
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.source import OBSERVATION, ObservationSource

__all__ = ["EXAMPLES", "MaintenanceCase", "example", "example_text", "load_case"]

#: The shipped examples: the paper's bearing, a sequential-wear pump, two competing failure modes.
EXAMPLES = ("paper", "pump", "competing")


@dataclass(frozen=True, eq=False)
class MaintenanceCase:
    """A problem and its observations.

    Attributes
    ----------
    problem:
        The validated maintenance problem.
    source:
        Its observations (the bank the policies draw from, bound to the problem).
    name:
        The config's name (its file stem, or the example's name).
    """

    problem: CBMProblem
    source: ObservationSource
    name: str = "paper"

    @property
    def bank(self) -> PosteriorBank:
        return self.source.bank

    def pomdp(self, **options) -> MaintenancePOMDP:
        """The maintenance POMDP (``options`` go to the observation model's estimation from a bank)."""
        return MaintenancePOMDP(self.problem, self.source.observation_model(**options))


def load_case(config: str | Path | ConfigDocument | None = None, bank: PosteriorBank | None = None) -> MaintenanceCase:
    """The case of a config file, or of a document already read (:func:`cbm_common.config.read_config`);
    ``None``: the paper's case. ``bank`` overrides the config's bank."""
    if config is None:
        problem = CBMProblem.paper()
        return MaintenanceCase(problem, ObservationSource.from_config(problem, None, bank=bank), "paper")
    doc = read_config(config)
    problem = CBMProblem.from_dict(doc, name=doc.name)
    table = doc.table(OBSERVATION) if OBSERVATION.name in doc else None
    source = ObservationSource.from_config(problem, table, base_dir=doc.base_dir, bank=bank)
    return MaintenanceCase(problem, source, doc.name)


def _example_ref(name: str):
    if name not in EXAMPLES:
        raise InputError("example", name, f"unknown example (examples: {', '.join(EXAMPLES)})")
    return resources.files("cbm_pomdp") / "data" / "examples" / f"{name}.toml"


def example_text(name: str) -> str:
    """The TOML text of a shipped example."""
    return _example_ref(name).read_text(encoding="utf-8")


def example(name: str) -> MaintenanceCase:
    """A shipped example as a case."""
    with resources.as_file(_example_ref(name)) as path:
        case = load_case(path)
    return MaintenanceCase(case.problem, case.source, name)
