"""A maintenance case: a problem and where its observations come from, read from one config.

:func:`load_case` reads a TOML config (``docs/configuration.md``): the decision sections
(``[model]``, ``[costs]``, ``[inspection]``, ``[objective]``, :class:`~cbm_pomdp.model.CBMProblem`) and
``[observation]`` (:class:`~cbm_pomdp.observe.source.ObservationSource`). Without a config it is the
paper's case with the embedded bank. :func:`example` loads one of the shipped examples
(:data:`EXAMPLES`), which ``cbm config show --example NAME`` prints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

from cbm_common import InputError
from cbm_common.config import ConfigDocument, read_config
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.observe.source import OBSERVATION, ObservationSource

__all__ = ["EXAMPLES", "MaintenanceCase", "example", "example_text", "load_case"]

#: The shipped examples: the paper's bearing, a sequential-wear pump, two competing failure modes.
EXAMPLES = ("paper", "pump", "competing")


@dataclass(frozen=True, eq=False)
class MaintenanceCase:
    """The maintenance problem, its observations and its belief model, bound once.

    The one problem object of the API: :func:`cbm_pomdp.solve`, :func:`cbm_pomdp.evaluate` and
    :func:`cbm_pomdp.optimize` take it. The bank is bound to the problem's states when the case is
    built (:meth:`ObservationSource.from_config`, :meth:`from_problem`), and the belief model
    :attr:`pomdp` is built on first use and kept, so no call re-binds or re-estimates anything.

    Attributes
    ----------
    problem:
        The validated maintenance problem.
    source:
        Its observations (the bank the policies draw from, bound to the problem).
    name:
        The config's name (its file stem, or the example's name).
    observation:
        The belief model's observation model when it is not the source's own estimate (a model from
        :meth:`with_observation`); ``None``: ``source.observation_model()``.
    """

    problem: CBMProblem
    source: ObservationSource
    name: str = "paper"
    observation: ObservationModel | None = None

    def __post_init__(self) -> None:
        m = self.problem.n_alive
        if tuple(self.source.bank.state_names) != tuple(self.problem.alive):
            raise InputError("case.source", list(self.source.bank.state_names),
                             f"the observations must be over the problem's states ({', '.join(self.problem.alive)})")
        if self.observation is not None and self.observation.n_states != m:
            raise InputError("case.observation", list(self.observation.Z.shape),
                             f"needs one row per non-failed state ({m}: {', '.join(self.problem.alive)})")

    @property
    def bank(self) -> PosteriorBank:
        """The posterior bank the policies draw from, bound to the problem."""
        return self.source.bank

    @cached_property
    def pomdp(self) -> MaintenancePOMDP:
        """The maintenance POMDP (belief model) of the case: built on first use, then kept."""
        obs = self.observation if self.observation is not None else self.source.observation_model()
        return MaintenancePOMDP(self.problem, obs)

    def with_observation(self, observation: ObservationModel | None = None, **options: Any) -> MaintenanceCase:
        """The same case with another observation model for its belief model (the policies still draw
        from the same bank): ``observation`` itself, or the source's model estimated with ``options``
        (:meth:`ObservationModel.from_bank`: ``kind``, ``edges``, ``smoothing``, ...)."""
        if observation is not None and options:
            raise InputError("options", sorted(options), "give an observation model or estimation options, not both")
        obs = observation if observation is not None else self.source.observation_model(**options)
        return replace(self, observation=obs)

    def with_problem(self, problem: CBMProblem) -> MaintenanceCase:
        """The same observations for another problem over the same states (a sweep's or a draw's)."""
        return replace(self, problem=problem)

    @classmethod
    def from_problem(cls, problem: CBMProblem, bank: PosteriorBank | None = None,
                     observation: ObservationModel | None = None, name: str | None = None) -> MaintenanceCase:
        """A case for ``problem`` observed through ``bank`` (default: the embedded bank), bound here;
        ``observation`` sets the belief model's observation model (default: estimated from the bank)."""
        bound = (default_bank() if bank is None else bank).bind(problem)  # itself when it already is
        return cls(problem, ObservationSource("bank", bound), problem.name if name is None else name, observation)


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
    return replace(case, name=name)
