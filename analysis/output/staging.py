"""Output directories that are never half-written, and one writer per output.

Several commands write a whole directory: ``cbm reproduce``, ``cbm report``, ``cbm explain``, ``cbm psa``
(their ``--out``), ``cbm sweep`` and ``cbm fit`` (their report directory; a sweep or PSA store itself is
appended part by part, :mod:`analysis.sweeps.runner`). Each validates the directory before any work with
:func:`check_output_dir` and writes it by the same protocol, :func:`staged_dir`:

* **One writer.** The run holds an exclusive lock on ``.<name>.lock`` beside the output (a POSIX
  record lock, :func:`exclusive`). A second run on the same output is refused at once with an
  :class:`~cbm_common.InputError` naming the output and the holder's pid. The operating system
  releases the lock when its process ends, by kill -9 too, so a lock file left by a dead process
  is simply taken over.
* **Build beside, publish with one rename.** The new output is built in a container
  ``.<name>.tmp-XXXX/`` beside the target (``new/`` is the output, ``scratch/`` the run's working
  files). On success ``new/`` and the target are swapped with one ``renameat2(RENAME_EXCHANGE)``
  (:func:`exchange`): at every instant the target is either the previous output or the new one.
  Where the kernel or the file system has no exchange, the previous output is first moved into
  ``.<name>.old-XXXX/previous`` and then the new one renamed onto the target (two renames).
* **Links are followed.** An output given as a symbolic link (to a folder elsewhere, empty, missing or a
  previous output) is written where the link points (:func:`resolve_output`): the staging container is
  built beside that target, on its file system, so the publishing rename works and the link is kept. A
  loop of links is refused up front.
* **Recover on the next run.** Under the lock every ``.<name>.tmp-*`` and ``.<name>.old-*`` beside
  the target belongs to a run that died (a live run would hold the lock): a previous output found
  in ``.old-*/previous`` while the target is missing (a kill between the two renames) is renamed
  back, then every leftover is removed.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from cbm_common import InputError
from cbm_common.atomic import default_mode

try:  # POSIX only; elsewhere outputs are not locked (one writer is then the user's business)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["OutputKind", "check_output_dir", "exchange", "exclusive", "recover", "resolve_output", "staged_dir"]

# lock files held by this process: path -> [fd, depth] (a POSIX lock is per process, and closing any
# descriptor of the file would drop it, so a nested request for the same lock reuses the first one)
_HELD: dict[str, list[int]] = {}


def _holder(fd: int) -> dict:
    """What the holder of a lock wrote into it (it may not have written yet: a short retry)."""
    for _ in range(20):
        with contextlib.suppress(OSError, ValueError):
            info = json.loads(os.pread(fd, 4096, 0).decode() or "null")
            if isinstance(info, dict):
                return info
        time.sleep(0.02)
    return {}


def _acquire(lock: Path, field: str, value: str, what: str) -> int:
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(field, value, f"cannot create the lock file {str(lock)!r} ({exc.strerror})") from None
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EACCES, errno.EAGAIN):
                os.close(fd)
                raise InputError(field, value, f"cannot lock {str(lock)!r} ({exc.strerror})") from None
            info = _holder(fd)
            os.close(fd)
            pid = info.get("pid", "unknown")
            host = f" on {info['host']}" if info.get("host") and info["host"] != socket.gethostname() else ""
            since = f", since {info['started']}" if info.get("started") else ""
            raise InputError(
                field, value, f"is in use by another {what} (pid {pid}{host}{since}); wait for it to end or use "
                f"another {field}",
            ) from None
        try:  # the holder before us may have unlinked the file between our open and our lock: retry
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    info = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(info).encode(), 0)
    return fd


@contextlib.contextmanager
def exclusive(lock: str | os.PathLike, field: str, value: str, what: str) -> Iterator[None]:
    """Hold an exclusive lock on the file ``lock`` (created if missing) for the ``with`` block.

    Raises :class:`InputError` ``(field, value, "is in use by another <what> (pid N, since T) ...")``
    at once when another process holds it. The file records the holder (pid, host, start time); it
    is removed on release. A lock file whose process has died is not locked, so it is taken over.
    Nested requests from this process for the same file share the first lock.
    """
    path = Path(lock)
    key = os.path.realpath(path)
    if fcntl is None:
        yield
        return
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    fd = _acquire(path, field, value, what)
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        del _HELD[key]
        with contextlib.suppress(OSError):  # unlink first, then unlock: see _acquire's inode check
            path.unlink()
        os.close(fd)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def exchange(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Swap the two existing paths ``a`` and ``b`` atomically (Linux ``renameat2(RENAME_EXCHANGE)``).

    Returns False, changing nothing, where the kernel, the C library or the file system cannot.
    """
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), os.fspath(b))


def _siblings(out: Path, kind: str) -> list[Path]:
    parent = out.parent
    prefix = f".{out.name}.{kind}-"
    with contextlib.suppress(OSError):
        return sorted((p for p in parent.iterdir() if p.name.startswith(prefix) and p.is_dir()),
                      key=lambda p: p.stat().st_mtime, reverse=True)
    return []


def recover(out: Path) -> list[str]:
    """Undo what runs killed on ``out`` left beside it; call with :func:`exclusive` held.

    A previous output in ``.<name>.old-*/previous`` is renamed back onto a missing ``out`` (a run
    killed between its two renames); every ``.<name>.old-*`` and ``.<name>.tmp-*`` is then removed.
    Returns what was done, one line each.
    """
    done = []
    for old in _siblings(out, "old"):
        previous = old / "previous"
        if not out.exists() and previous.is_dir():
            os.replace(previous, out)
            done.append(f"restored the previous {out} from {old.name}")
        shutil.rmtree(old, ignore_errors=True)
        done.append(f"removed {old.name}")
    for tmp in _siblings(out, "tmp"):
        shutil.rmtree(tmp, ignore_errors=True)
        done.append(f"removed {tmp.name}")
    return done


def _publish(new: Path, out: Path) -> None:
    os.chmod(new, default_mode(directory=True))
    if out.is_dir() and any(out.iterdir()):
        if exchange(new, out):  # one rename: out is the new output, `new` the previous one
            return
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.replace(out, old / "previous")  # a kill here is undone by recover() on the next run
        os.replace(new, out)
        shutil.rmtree(old, ignore_errors=True)
        return
    os.replace(new, out)  # out is missing or an empty directory, which rename replaces


def resolve_output(out: str | os.PathLike, field: str = "--out") -> Path:
    """The absolute path an output directory is written to: ``out`` itself, or where it points when it
    is a symbolic link (followed to its end, which may be missing). A loop of links is an
    :class:`~cbm_common.InputError` naming ``field``."""
    p = Path(os.path.abspath(out))
    if not p.is_symlink():
        return p
    real = Path(os.path.realpath(p))
    if real.is_symlink():  # realpath stops inside a loop of links
        raise InputError(field, os.fspath(out), "is a loop of symbolic links")
    return real


@contextlib.contextmanager
def staged_dir(out: str | os.PathLike, field: str, what: str) -> Iterator[tuple[Path, Path]]:
    """Build a directory output beside ``out`` and publish it in one step (module docstring).

    Yields ``(new, scratch)``: fill ``new`` with the output; ``scratch`` is for working files. When
    the block succeeds ``new`` replaces ``out``; when it fails (an exception, Ctrl-C) ``out`` is left
    as it was. The caller validates ``out`` (:func:`check_output_dir`) before calling.
    """
    target = resolve_output(out, field)
    with exclusive(target.parent / f".{target.name}.lock", field, str(out), what):
        recover(target)
        try:
            box = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
        except OSError as exc:
            raise InputError(field, str(out), f"cannot create a staging directory beside it ({exc.strerror})") from None
        try:
            (box / "new").mkdir()
            (box / "scratch").mkdir()
            yield box / "new", box / "scratch"
            _publish(box / "new", target)
        finally:
            shutil.rmtree(box, ignore_errors=True)


@dataclass(frozen=True)
class OutputKind:
    """A directory that a command writes, and how a previous one is recognised (and so may be replaced).

    ``what`` names it in messages (``"cbm sweep report"``); its ``marker`` file (written last, inside the
    directory) holds JSON with ``"kind": kind``.
    """

    what: str
    kind: str
    marker: str = "summary.json"


def check_output_dir(out: str | os.PathLike, output: OutputKind, *, field: str = "--out",
                     apart_from: str | os.PathLike | None = None, apart_name: str = "store") -> Path:
    """Validate a directory output before any work, so that a refusal comes before minutes of computing.

    ``out`` may be missing, empty, or a previous ``output`` of the same command: a directory whose
    marker file is JSON with its ``"kind"`` (what :func:`staged_dir` may replace). Anything else
    (a file, a foreign non-empty directory, a missing or unwritable parent, a NUL in the name, a name
    the file system refuses) is an :class:`~cbm_common.InputError` naming ``field`` ("... is a non-empty
    directory that is not a previous cbm sweep report"). With ``apart_from`` (a store of appended parts,
    or another output of the same run), ``out`` must neither lie inside it nor hold it (``apart_name``
    names it in the message). Returns ``out`` as a Path.
    """
    if "\x00" in os.fspath(out):
        raise InputError(field, os.fspath(out), "contains a NUL character")
    try:
        real = resolve_output(out, field)
        if real != Path(os.path.abspath(out)):  # a link: the folder it points to is checked (and written)
            try:
                _check_output_dir(real, field, output.marker, output.kind, output.what, apart_from, apart_name)
            except InputError as exc:
                raise InputError(field, os.fspath(out), f"is a link to {str(real)!r}, which {exc.problem}") from None
            return Path(out)
        return _check_output_dir(Path(out), field, output.marker, output.kind, output.what, apart_from, apart_name)
    except OSError as exc:  # a name too long, a loop of links, a directory that cannot be listed...
        raise InputError(field, os.fspath(out), f"cannot be used ({exc.strerror or exc})") from None


def _check_output_dir(out: Path, field: str, marker: str, kind_wanted: str, what: str,
                      apart_from: str | os.PathLike | None, apart_name: str) -> Path:
    if apart_from is not None:
        r, s = Path(os.path.abspath(out)), Path(os.path.abspath(apart_from))
        if r == s or s in r.parents or r in s.parents:
            raise InputError(field, str(out),
                             f"must lie outside the {apart_name} {str(apart_from)!r} (and not hold it)")
    parent = out.parent if str(out.parent) else Path(".")
    if out.exists() and not out.is_dir():
        raise InputError(field, str(out), "exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        try:
            kind = json.loads((out / marker).read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            kind = None
        if kind != kind_wanted:
            raise InputError(field, str(out), f"is a non-empty directory that is not a previous {what}")
    if not parent.is_dir():
        raise InputError(field, str(out), f"parent directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(field, str(out), f"parent directory {str(parent)!r} is not writable")
    return out
