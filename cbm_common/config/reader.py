"""Reading a config file: once per command, into a :class:`ConfigDocument` that every stage reads.

:func:`read_config` turns a file into a document or raises one :class:`~cbm_common.InputError`;
nothing else escapes it, whatever the bytes. Its checks, in order (``field`` is the caller's name
of the file, ``config`` by default, which the command line shows as ``--config``):

* the file: missing, a directory or another non-regular file, unreadable (permissions);
* the bytes: TOML is UTF-8 text. A byte that is not UTF-8 (a Latin-1 ``é``, a binary file) or a
  control character TOML forbids (NUL, ...; tab, LF and CR are text) is named with its **byte
  offset** from the start of the file (0-based) and its line and column (1-based, in characters).
  A UTF-8 byte-order mark at the start is accepted and skipped (editors on Windows write one);
* the syntax (:mod:`tomllib`): the line and column (1-based) where the parser stopped;
* the top level: every name is a section of :data:`~cbm_common.config.sections.SECTIONS` and
  holds a table (an unknown name is refused with the nearest known one: ``[cost]`` -> ``[costs]``).

The keys and values inside a section belong to the stage that owns it: :meth:`ConfigDocument.table`
checks a section's keys against the stage's :class:`~cbm_common.config.sections.Section`, and the
stage checks the values. A :class:`ConfigDocument` is a read-only mapping of the parsed sections, so
code that took the parsed TOML (``data["model"]``) takes a document unchanged; each access hands out
a fresh copy, so no reader can change what the next one sees.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cbm_common.config.sections import SECTIONS, Section, hint
from cbm_common.errors import InputError

__all__ = ["ConfigDocument", "parse_config", "read_config"]

_BOM = b"\xef\xbb\xbf"
#: Characters TOML allows nowhere, not even in strings and comments (tab, LF and CR are allowed).
_FORBIDDEN = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
_AT = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")


@dataclass(frozen=True, eq=False)
class ConfigDocument(Mapping):
    """A parsed config file: section name -> table (a read-only mapping; each access copies).

    Attributes
    ----------
    tables:
        The parsed sections (what :func:`tomllib.load` gave).
    path:
        The file it came from (``None`` for text parsed directly).
    """

    tables: Mapping[str, Any]
    path: Path | None = None

    def __getitem__(self, name: str) -> Any:
        return copy.deepcopy(self.tables[name])

    def __iter__(self) -> Iterator[str]:
        return iter(self.tables)

    def __len__(self) -> int:
        return len(self.tables)

    def __repr__(self) -> str:
        return f"ConfigDocument({str(self.path) if self.path else '<text>'!r}, sections={list(self.tables)})"

    @property
    def name(self) -> str:
        """The config's name: the file's stem (``"config"`` for text)."""
        return self.path.stem if self.path is not None else "config"

    @property
    def base_dir(self) -> Path | None:
        """The file's folder, from which relative file names in it are read (``None`` for text)."""
        return self.path.parent if self.path is not None else None

    def table(self, section: Section) -> dict[str, Any]:
        """The ``[section]`` table (a copy; ``{}`` when absent) after checking its keys."""
        if section.name not in self.tables:
            return {}
        return section.check(self[section.name])

    def check(self, *sections: Section) -> ConfigDocument:
        """Check the keys of every present section among ``sections``; return the document."""
        for s in sections:
            if s.name in self.tables:
                s.check(self.tables[s.name])
        return self


def read_config(path: str | Path | ConfigDocument, field: str = "config") -> ConfigDocument:
    """Read and parse a config file (module docstring); ``field`` names the file in errors.

    A :class:`ConfigDocument` is returned as it is, so a function that takes "a config" takes either
    a file name or the document a command has already read.
    """
    if isinstance(path, ConfigDocument):
        return path
    p = Path(path)
    if p.is_dir():
        raise InputError(field, str(p), "is a directory, expected a TOML file")
    if not p.exists():
        raise InputError(field, str(p), "file not found")
    if not p.is_file():
        raise InputError(field, str(p), "is not a regular file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(field, str(p), f"cannot be read ({exc.strerror or exc})") from None
    return parse_config(raw, field=field, path=p)


def parse_config(content: str | bytes, field: str = "config", path: Path | None = None) -> ConfigDocument:
    """Parse config text (or the bytes of a file) into a :class:`ConfigDocument` (module docstring)."""
    source = str(path) if path is not None else "<text>"
    start = 0
    if isinstance(content, bytes):
        if content.startswith(_BOM):
            start = len(_BOM)
        try:
            text = content[start:].decode("utf-8")
        except UnicodeDecodeError as exc:
            off = start + exc.start
            line, col = _line_col(content[start:off].decode("utf-8"))
            raise InputError(field, source, f"not UTF-8 text (TOML is UTF-8; a Latin-1 or binary file?): byte "
                             f"0x{content[off]:02x} at offset {off} (line {line}, column {col})") from None
    else:
        text = content
        if text.startswith("\ufeff"):
            text, start = text[1:], len(_BOM)
    bad = _FORBIDDEN.search(text)
    if bad is not None:
        off = start + len(text[: bad.start()].encode("utf-8"))
        line, col = _line_col(text[: bad.start()])
        raise InputError(field, source, f"not a text file: control character 0x{ord(bad.group()):02x} at byte "
                         f"offset {off} (line {line}, column {col})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        at = _AT.search(msg)
        where = f" at line {at.group(1)}, column {at.group(2)}" if at else ""
        msg = msg[: at.start()] if at else msg.replace(" (at end of document)", "")
        if not at:
            where = f" at the end of the file (line {text.count(chr(10)) + 1})"
        raise InputError(field, source, f"invalid TOML{where}: {msg[:1].lower()}{msg[1:]}") from None
    except RecursionError:
        raise InputError(field, source, "invalid TOML: arrays or tables nested too deeply") from None
    except ValueError as exc:  # an integer beyond Python's digit limit for str -> int
        raise InputError(field, source, f"invalid TOML: {str(exc).split(';')[0]}") from None
    for name, table in data.items():
        if name not in SECTIONS:
            raise InputError(name, table, hint(name, SECTIONS, "section", brackets=True))
        if not isinstance(table, dict):
            raise InputError(name, table, f"must be a table ([{name}]), not a single value")
    return ConfigDocument(data, path)


def _line_col(before: str) -> tuple[int, int]:
    """1-based line and column of the character after ``before``."""
    return before.count("\n") + 1, len(before) - (before.rfind("\n") + 1) + 1
