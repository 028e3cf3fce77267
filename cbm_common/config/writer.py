"""Writing a config file: one layout for every TOML file the toolkit writes.

``cbm config show`` (the default and checked configs), ``cbm fit`` (the fitted config) and
``cbm calibrate`` (``machine.toml``) all write through :func:`dumps`, so their files look alike
and read back as written:

* an optional header of ``#`` comment lines, then the top-level sections as ``[name]`` tables in
  the order given (top-level plain values, if any, come first, as TOML requires);
* inside a table, plain keys first, then its sub-tables as ``[name.key]``;
* a matrix (a list of lists) or a list of tables: one row per line, ``[`` and ``]`` on lines of
  their own; any other list on one line;
* a table inside a section (per-state values ``{new = 15.0, severe = 25.0}``, a cost distribution)
  as an inline table when it fits on one line of :data:`LINE_WIDTH` characters and holds no matrix,
  else as a sub-table;
* numbers as Python writes them: the shortest repr of a float that reads back to the same float
  (``0.1``, ``1.129e-05``, ``8375000000.0``), TOML's ``inf``/``-inf``/``nan``, integers in full;
  strings and keys quoted only where TOML requires, by :mod:`tomli_w`;
* ``comments`` may put a ``#`` line above any key or table, named by its dotted path
  (``"transfer.resonances"``).

Why not :mod:`tomli_w` alone: it writes every array one item per line (a 4x4 matrix becomes 24
lines) and cannot write comments; it formats each scalar and quoted key here. Every text is parsed
back (:mod:`tomllib`) and compared with ``data`` before it is returned: a value TOML cannot hold
(``None``, an object) is a :class:`TypeError` naming its key, never a file that reads differently.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from cbm_common.atomic import atomic_output

__all__ = ["LINE_WIDTH", "dumps", "plain", "same_values", "write_config"]

#: Longest line of an inline table before it becomes a sub-table (characters).
LINE_WIDTH = 100
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_INDENT = "    "
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")


def dumps(data: Mapping[str, Any], header: str = "", comments: Mapping[str, str] | None = None) -> str:
    """TOML text of ``data`` (module docstring); ``header`` becomes ``#`` lines at the top."""
    data = plain(data)
    notes = dict(comments or {})
    out = [_comment(line) for line in header.splitlines()]
    if out:
        out.append("")
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    out.extend(_keys(top, (), notes))
    tables = [(k, v) for k, v in data.items() if isinstance(v, dict)]
    if top and tables:
        out.append("")
    for i, (name, table) in enumerate(tables):
        if i:
            out.append("")
        out.extend(_table((name,), table, notes))
    text = "\n".join(out).rstrip("\n") + "\n"
    back = tomllib.loads(text)
    if not same_values(back, data):  # pragma: no cover - every value plain() lets through is written exactly
        raise AssertionError("the written TOML reads back differently")
    return text


def write_config(path: str | Path, data: Mapping[str, Any], header: str = "",
                 comments: Mapping[str, str] | None = None, field: str = "out") -> Path:
    """Write :func:`dumps` text to ``path`` atomically (nothing half-written); ``field`` names it in errors."""
    text = dumps(data, header, comments)
    with atomic_output(path, field) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def plain(value: Any, where: str = "") -> Any:
    """``value`` as TOML's types: dicts with string keys, lists (tuples and numpy arrays too), Python
    numbers (numpy scalars too), strings, booleans, dates. ``None`` or any other object is a
    :class:`TypeError` naming ``where``, the dotted path of the value."""
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where or 'config'}: key {k!r} is not a string")
            out[k] = plain(v, f"{where}.{k}" if where else k)
        return out
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy arrays and scalars
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (bool, int, float, str)) or _is_date(value):
        return value
    raise TypeError(f"{where or 'config'}: {type(value).__name__} {value!r} has no TOML form")


def same_values(a: Any, b: Any) -> bool:
    """Equality of parsed TOML values, with NaN equal to NaN and types kept (``1 != 1.0``, ``True != 1``)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_values(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


# ---------------------------------------------------------------------- layout
def _table(path: tuple[str, ...], table: dict[str, Any], notes: dict[str, str]) -> list[str]:
    dotted = ".".join(path)
    lines = [_comment(c) for c in notes.get(dotted, "").splitlines()]
    lines.append("[" + ".".join(_key(p) for p in path) + "]")
    subs = {k: v for k, v in table.items() if isinstance(v, dict) and not _fits_inline(k, v)}
    lines.extend(_keys({k: v for k, v in table.items() if k not in subs}, path, notes))
    for key, sub in subs.items():
        lines.append("")
        lines.extend(_table((*path, key), sub, notes))
    return lines


def _keys(items: dict[str, Any], path: tuple[str, ...], notes: dict[str, str]) -> list[str]:
    lines = []
    for key, value in items.items():
        lines.extend(_comment(c) for c in notes.get(".".join((*path, key)), "").splitlines())
        if _is_rows(value):
            lines.append(f"{_key(key)} = [")
            lines.extend(f"{_INDENT}{_inline(row)}," for row in value)
            lines.append("]")
        else:
            lines.append(f"{_key(key)} = {_inline(value)}")
    return lines


def _is_rows(value: Any) -> bool:
    """A matrix or a list of tables: written one row per line."""
    return isinstance(value, list) and bool(value) and all(isinstance(v, (list, dict)) for v in value)


def _fits_inline(key: str, table: dict[str, Any]) -> bool:
    if any(_is_rows(v) for v in table.values()):
        return False
    return len(f"{_key(key)} = {_inline(table)}") <= LINE_WIDTH


def _inline(value: Any) -> str:
    """One value in TOML's inline syntax (lists and tables on one line)."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_inline(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return tomli_w.dumps({"x": value}).split(" = ", 1)[1].rstrip("\n")  # strings and dates


def _key(key: str) -> str:
    """A bare key where TOML allows one, else a quoted one (a state named ``"very worn"``)."""
    return key if _BARE_KEY.fullmatch(key) else _inline(key)


def _comment(text: str) -> str:
    """One ``#`` line; control characters, which TOML forbids in comments, are written as ``\\xNN``."""
    return "# " + _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text).rstrip() if text.strip() else "#"


def _is_date(value: Any) -> bool:
    import datetime

    return isinstance(value, (datetime.date, datetime.time))
