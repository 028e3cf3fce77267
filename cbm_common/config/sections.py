"""The sections of a config file, and the schema a stage gives for each of its own.

:data:`SECTIONS` is the table of contents of the one config format (``docs/configuration.md``):
every section name the reader accepts, in the order the writers put them, with the stage that
reads it. The reader refuses any other top-level name (with the nearest known one).

A stage describes each of its sections with a :class:`Section`, a module constant next to the
code that reads the section's values (``MODEL`` in :mod:`cbm_pomdp.model`, ``OPERATION`` in
:mod:`simulator.config`, ...). A :class:`Section` knows the section's keys and the keys of its
fixed-key sub-tables; it registers nothing anywhere when its module is imported. Whoever reads a
file passes the schemas of the sections it reads (:meth:`ConfigDocument.table
<cbm_common.config.reader.ConfigDocument.table>`); the command line passes every stage's at once.

Errors are :class:`~cbm_common.InputError` naming the dotted path of the offending key, the
section's own name first (``operation.speed``, ``transfer.resonances[1].gain``,
``psa.costs.corrective``), and the value that was found.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from cbm_common.errors import InputError, nearest

__all__ = ["SECTIONS", "Section", "hint"]

#: Every section of a config file, in the order written, with the stage (module) that reads it.
SECTIONS: Mapping[str, str] = {
    "model": "the degradation chain (cbm_pomdp.model)",
    "costs": "maintenance costs (cbm_pomdp.model)",
    "inspection": "inspection quality (cbm_pomdp.model)",
    "objective": "what is minimised (cbm_pomdp.model)",
    "observation": "where the observations come from (cbm_pomdp.observe.source)",
    "bearing": "bearing geometry and contact stiffness (simulator.geometry)",
    "operation": "operating conditions and numerical settings (simulator.config)",
    "transfer": "structural transfer path to the sensor (simulator.machine)",
    "background": "healthy-machine vibration besides the bearing (simulator.machine)",
    "fit": "the record of `cbm fit`: counts, intervals, likelihood (cbm_pomdp.observe.fit)",
    "psa": "the uncertain inputs of `cbm psa` (analysis.psa.draws)",
    "diagnosis": "the envelope method fitted by `cbm calibrate` (diagnostics.envelope)",
}


def hint(name: str, known: Iterable[str], what: str, brackets: bool = False, context: str = "") -> str:
    """``"unknown <what><context>; did you mean <nearest>? (<what>s: a, b, c)"``; the nearest name by
    :func:`cbm_common.errors.nearest`, omitted when none is near (every name is listed anyway)."""
    names = list(known)
    near = nearest(str(name), names)
    fmt = "[{}]" if brackets else "{}"
    mean = f"; did you mean {fmt.format(near)}?" if near else ""
    return f"unknown {what}{context}{mean} ({what}s: {', '.join(names) or 'none'})"


@dataclass(frozen=True)
class Section:
    """The keys of one config section (or of a fixed-key sub-table of one).

    Parameters
    ----------
    name:
        The section's name (a :data:`SECTIONS` key), or the dotted path of a sub-table
        (``"psa.costs"``, ``"transfer.resonances"``).
    keys:
        The keys the table may have, in the order documented.
    nested:
        Key -> schema of its value when that value is a table (or a list of tables, as
        ``[[transfer.resonances]]``); a key not named here holds values the stage checks itself.
    """

    name: str
    keys: tuple[str, ...]
    nested: Mapping[str, Section] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.name.partition(".")[0] not in SECTIONS:
            raise ValueError(f"section {self.name!r} is not in cbm_common.config.SECTIONS")
        object.__setattr__(self, "keys", tuple(self.keys))
        unknown = set(self.nested) - set(self.keys)
        if unknown:
            raise ValueError(f"nested schema for {sorted(unknown)} of [{self.name}], which are not its keys")

    def check(self, table: Any, where: str | None = None) -> dict[str, Any]:
        """``table`` itself after checking that it is a table with known keys only (recursively).

        ``where`` is the table's name in an error (default :attr:`name`; ``transfer.resonances[2]``
        for the items of a list).
        """
        path = self.name if where is None else where
        if not isinstance(table, dict):
            raise InputError(path, table, "must be a table")
        for key, value in table.items():
            if key not in self.keys:
                raise InputError(f"{path}.{key}", value, hint(key, self.keys, "key"))
            sub = self.nested.get(key)
            if sub is None:
                continue
            if isinstance(value, dict):
                sub.check(value, f"{path}.{key}")
            elif isinstance(value, list):
                for k, item in enumerate(value):
                    if isinstance(item, dict):
                        sub.check(item, f"{path}.{key}[{k}]")
        return table
