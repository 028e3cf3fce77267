"""Atomic output files: write to a temporary file in the target directory, then rename.

A command that fails half-way therefore never leaves a partial output file behind: the temporary
file is removed and the target is untouched (an older version of it stays as it was).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cbm_common.errors import InputError

__all__ = ["atomic_output", "check_distinct", "check_once", "check_writable", "default_mode"]


def default_mode(directory: bool = False) -> int:
    """Permission bits a plain ``open``/``mkdir`` would give under the current umask.

    ``tempfile`` creates private files (0600) and folders (0700); results are renamed onto their
    final names, so they get these ordinary modes instead, and can be shared like any other output.
    """
    umask = os.umask(0)
    os.umask(umask)
    return (0o777 if directory else 0o666) & ~umask


def check_writable(path: str | os.PathLike, field: str = "out") -> Path:
    """Return ``path`` as a :class:`Path` after checking that its directory exists and is writable.

    Raises :class:`InputError` naming ``field`` otherwise, before any work is done.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise InputError(field, str(p), "is a directory, expected a file path")
    if not parent.is_dir():
        raise InputError(field, str(p), f"directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise InputError(field, str(p), f"directory {str(parent)!r} is not writable")
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)  # hard links and symbolic links included
    except OSError:  # one of them does not exist (yet): compare where they would resolve
        return os.path.realpath(a) == os.path.realpath(b)


def check_distinct(out: str | os.PathLike, inputs: dict[str, str | os.PathLike | None], field: str = "out") -> None:
    """Refuse an output that is one of the command's input files (``--out f.csv --fleet f.csv``).

    ``inputs`` maps each input's field name (``"--fleet"``) to its path (``None``: not given). The
    same file reached through another spelling, a symbolic or a hard link counts too. Raises
    :class:`InputError` naming ``field`` before any work, so that an input is never overwritten.
    """
    target = Path(out)
    for name, path in inputs.items():
        if path is not None and _same_file(target, Path(path)):
            raise InputError(field, str(out), f"must not overwrite {name} (it is the same file)")


def check_once(paths: list[str | os.PathLike], field: str) -> None:
    """Refuse an input file given twice (``--merge a.npz --merge a.npz``), by any spelling or link.

    Raises :class:`InputError` naming ``field`` and the second spelling, before any file is read.
    """
    seen: list[Path] = []
    for path in paths:
        p = Path(path)
        for q in seen:
            if _same_file(p, q):
                raise InputError(field, str(path), f"is given twice (the same file as {str(q)!r})")
        seen.append(p)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, field: str = "out") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary name keeps the target's suffix (``.npz``, ``.parquet``...), so libraries that
    dispatch on the extension behave the same. On any exception the temporary file is deleted and
    the exception propagates.

    Examples
    --------
    >>> with atomic_output("bank.csv") as tmp:          # doctest: +SKIP
    ...     frame.to_csv(tmp, index=False)
    """
    target = check_writable(path, field)
    try:
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{target.name}.", suffix=".tmp" + "".join(target.suffixes), dir=target.parent
        )
    except OSError as exc:
        raise InputError(field, str(target), f"cannot create a file there ({exc.strerror or exc})") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, default_mode())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
