"""Running a sweep: executors, the resumable Parquet store, and the loop that feeds one to the other.

Executors
---------
Points are submitted to a :class:`concurrent.futures.Executor`: in-process (:class:`SerialExecutor`,
``workers=1``), a local :class:`~concurrent.futures.ProcessPoolExecutor` (``workers=N``, the default
uses every core), or the executor of a :class:`dask.distributed.Client` connected to ``scheduler``
(``tcp://host:8786``; :data:`SCHEMES`). Before a client is built, the port is tried with a plain
socket and one dask ``identity`` request must be answered by a scheduler, all within
:data:`CONNECT_TIMEOUT_S`, so an unreachable, unsupported or wrong address fails fast, with one
:class:`~cbm_common.InputError`, before anything is written. Local pool workers die with the
process that started them (Linux), so a killed sweep leaves none behind. At most ``max_in_flight`` points are
submitted and unfinished at a time, so a large grid does not flood the scheduler.

The store
---------
A directory holding ``_sweep.json`` (``format``, ``schema_version``, the sweep's fingerprint and its
description) and Parquet part files ``part-*.parquet``, nothing else that a Parquet reader would
read: ``pandas.read_parquet(STORE)`` reads the rows as one table (names starting with ``_`` or ``.``
are skipped by it; a sweep's report goes to another directory). Each part is written to a
temporary name and renamed, so a part is either complete or absent; the marker is written before
the first part. Rows are written as soon as their points finish (one part per batch of points that
finish together), so a kill loses no finished point, only those in flight; every
:data:`MERGE_EVERY` parts a run merges its small parts into one (write the merged part, then delete
the small ones; a kill in between leaves duplicate rows, which :func:`read_store` drops and the next
run merges away). Running the same sweep again against the same store reads the ``point_id``
values present and computes only the missing points. A store with another ``schema_version`` or
another fingerprint (other grid, problem, bank or settings) is refused with an
:class:`~cbm_common.InputError` before any work.

One writer: a run holds the lock ``_sweep.lock`` in the store (:func:`analysis.output.staging.exclusive`,
released by the operating system when the process ends, kill -9 included); a second run on the same
store is refused at once, naming the store and the first run's pid.

Why a directory of parts and not one file rewritten atomically: appending a part costs only the new
rows, while rewriting one file would make every flush O(rows so far).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import json
import os
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.staging import exclusive
from cbm_common import InputError
from cbm_common.memory import GIB, require_memory
from cbm_common.progress import progress_bar
from cbm_pomdp import SolverError

__all__ = [
    "BYTES_PER_POINT",
    "CONNECT_TIMEOUT_S",
    "MAX_POINTS",
    "LOCK",
    "MARKER",
    "MERGE_EVERY",
    "SCHEMA_VERSION",
    "STORE_FORMAT",
    "SCHEMES",
    "SerialExecutor",
    "SweepResult",
    "WorkerDied",
    "check_size",
    "check_store",
    "connect",
    "fingerprint",
    "open_executor",
    "read_store",
    "run_points",
]

#: Version of the store layout and of the row schema; a store with another version is refused.
SCHEMA_VERSION = 1
STORE_FORMAT = "cbm-sweep"
MARKER = "_sweep.json"
#: The store's lock file (held by the run that writes the store).
LOCK = "_sweep.lock"
#: A run merges its small part files once it has written this many.
MERGE_EVERY = 32
#: Seconds to wait for a dask scheduler before giving up.
CONNECT_TIMEOUT_S = 5.0
#: Largest number of points a sweep runs unless told otherwise (``cbm sweep --max-points``).
MAX_POINTS = 100_000
#: Memory the driver holds per point (its task, its share of the description, its row), measured:
#: 100,000 points of a two-axis grid take 110 MB before the first point runs, and a row about 0.5 kB.
BYTES_PER_POINT = 2048


# ---------------------------------------------------------------------- executors
class SerialExecutor(cf.Executor):
    """Runs each call at ``submit`` time in this process (``workers=1``); results as futures."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # delivered through the future, like any executor
            if isinstance(exc, KeyboardInterrupt):
                raise
            fut.set_exception(exc)
        return fut


#: Address schemes ``--scheduler`` accepts: plain TCP, and ``inproc://`` (a scheduler in this process).
#: ``tls``/``wss`` need certificates and ``ucx`` a UCX build, which ``cbm sweep`` does not configure.
SCHEMES = ("tcp", "inproc")


def _parse_scheduler(scheduler: str) -> str:
    """The normalised address, or :class:`InputError` for a malformed address or another scheme."""
    from distributed.comm import get_address_host_port, normalize_address
    from distributed.comm.addressing import parse_address

    try:  # a malformed address is refused here: a Client that fails on it is noisy and slow to collect
        address = normalize_address(scheduler)
        scheme, location = parse_address(address)
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r} is not supported, only {' and '.join(SCHEMES)}")
        if scheme == "tcp" and not 0 < get_address_host_port(address)[1] < 65536:
            raise ValueError("port out of range 1..65535")
        if scheme == "inproc" and _inproc_listener(location) is None:
            raise ValueError("no scheduler of this process listens there")
    except (TypeError, ValueError) as exc:
        raise InputError("--scheduler", scheduler, f"not a scheduler address (tcp://host:port): {exc}") from None
    return address


def _probe(scheduler: str, address: str, timeout_s: float) -> None:
    """Check within ``timeout_s`` that a dask scheduler answers at ``address`` (a TCP address).

    A refused or unroutable port fails on the plain socket at once; then one ``identity`` request,
    on a private event loop in a helper thread, bounded by what is left of the timeout, tells a
    scheduler from a worker or from any other server (whose bytes are never taken for a reply).
    """
    import asyncio
    import socket

    from distributed.comm import get_address_host_port

    deadline = time.monotonic() + timeout_s
    host, port = get_address_host_port(address)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        raise InputError("--scheduler", scheduler, f"cannot reach the dask scheduler: {why}") from None

    async def identity() -> Any:
        from distributed.core import rpc

        left = max(0.1, deadline - time.monotonic())
        async with rpc(address, timeout=left) as remote:
            return await asyncio.wait_for(remote.identity(), left)

    pool = cf.ThreadPoolExecutor(1, thread_name_prefix="cbm-scheduler-probe")
    try:
        info = pool.submit(asyncio.run, identity()).result(timeout=max(0.1, deadline - time.monotonic()) + 1.0)
    except TimeoutError:
        raise InputError("--scheduler", scheduler, f"no dask scheduler answered within {timeout_s:g} s") from None
    except Exception as exc:  # anything at all that answers wrongly
        why = " ".join(str(exc).split())[:120] or type(exc).__name__
        raise InputError("--scheduler", scheduler, f"does not answer as a dask scheduler ({why})") from None
    finally:
        pool.shutdown(wait=False)
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        what = f"a dask {kind}" if isinstance(kind, str) else "something else"
        raise InputError("--scheduler", scheduler, f"answers as {what}, not as a dask scheduler")


def connect(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S):
    """A :class:`dask.distributed.Client` for ``scheduler``, or :class:`InputError` within ``timeout_s``.

    Only ``tcp://`` (and ``inproc://``) addresses are accepted (:data:`SCHEMES`); the address is
    parsed, never executed.
    """
    from distributed import Client

    address = _parse_scheduler(scheduler)
    if not address.startswith("inproc://"):
        _probe(scheduler, address, timeout_s)
    try:
        return Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except Exception as exc:  # the scheduler answered the probe but went away, or refused the client
        why = " ".join(str(exc).split())[:120] or type(exc).__name__
        raise InputError("--scheduler", scheduler, f"cannot connect a client within {timeout_s:g} s: {why}") from None


def _inproc_listener(location: str) -> Any:
    from distributed.comm.inproc import global_manager

    try:
        return global_manager.get_listener_for(location)
    except (AssertionError, ValueError):  # validate_address asserts the ip/pid/n form
        return None


@contextlib.contextmanager
def open_executor(
    workers: int | None = None, scheduler: str | None = None, timeout_s: float = CONNECT_TIMEOUT_S
) -> Iterator[cf.Executor]:
    """The executor of a sweep; closed (and the client disconnected) on exit.

    Parameters
    ----------
    workers:
        ``1``: in-process; ``N > 1``: a local process pool of N; ``None``: every core.
        Ignored when ``scheduler`` is given (the cluster decides).
    scheduler:
        Address of a running dask scheduler (``tcp://host:port``).
    timeout_s:
        Connection timeout for ``scheduler``.
    """
    if scheduler:
        client = connect(scheduler, timeout_s)
        try:
            with client.get_executor() as ex:
                yield ex
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise InputError("--workers", workers, "must be >= 1")
    if n == 1:
        yield SerialExecutor()
        return
    with cf.ProcessPoolExecutor(max_workers=n, initializer=_worker_init) as ex:
        yield ex


def _worker_init() -> None:
    """In each pool worker: die with the sweep's process (Linux), so kill -9 leaves no idle workers behind,
    and leave Ctrl-C to the parent.

    Without the first a worker whose parent was killed waits on its task queue forever. Ctrl-C reaches
    the whole process group; a worker waiting on its queue would die of it with a traceback on stderr
    (a worker inside a task hands the KeyboardInterrupt back as the task's result). The parent reports
    the interruption: it keeps every finished row, cancels the points not begun and waits for the few in
    flight (their rows are not kept); so workers ignore it.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
        if os.getppid() == 1:  # the parent died before the call: nobody would collect our results
            os._exit(1)


# ---------------------------------------------------------------------- the size of a sweep
def check_size(n_points: int, max_points: int = MAX_POINTS, field: str = "--grid", value: Any = None,
               max_memory: float | None = None) -> None:
    """Refuse a sweep of ``n_points`` before anything is allocated for it.

    Raises :class:`InputError` naming ``field`` and ``value`` (the grid) when ``n_points`` exceeds
    ``max_points`` (``--max-points``: a point takes seconds), or when the driver's memory for it
    (:data:`BYTES_PER_POINT` each) exceeds ``max_memory`` bytes (``--max-memory``; default and
    ceiling: :func:`cbm_common.memory.require_memory`).
    """
    n = int(n_points)
    if n > max_points:
        raise InputError(
            field, value, f"the grid has {n:,} points, more than the limit of {int(max_points):,} (--max-points; "
            f"about {n * BYTES_PER_POINT / GIB:.3g} GiB of memory); raise --max-points to run it",
        )
    require_memory(n * BYTES_PER_POINT, max_memory, field, value, f"a grid of {n:,} points")


# ---------------------------------------------------------------------- the store
def fingerprint(description: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a sweep description (what makes two sweeps the same)."""
    text = json.dumps(description, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _read_marker(path: Path) -> dict[str, Any]:
    try:
        meta = json.loads((path / MARKER).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError("--out", str(path), f"unreadable sweep marker {MARKER}: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != STORE_FORMAT:
        raise InputError("--out", str(path), f"{MARKER} is not a {STORE_FORMAT} marker")
    return meta


def check_store(path: str | os.PathLike, fp: str) -> bool:
    """Check that ``path`` can hold the sweep with fingerprint ``fp``; True when it already exists.

    Raises :class:`InputError` when ``path`` is a file, a non-empty directory that is not a sweep
    store, a store of another ``schema_version`` (an incompatible version wrote it) or a store of a
    different sweep.
    """
    if "\x00" in os.fspath(path):
        raise InputError("--out", os.fspath(path), "contains a NUL character")
    try:
        return _check_store(Path(path), fp)
    except OSError as exc:  # a name too long, a loop of links, a directory that cannot be listed...
        raise InputError("--out", os.fspath(path), f"cannot be used as a store ({exc.strerror or exc})") from None


def _check_store(p: Path, fp: str) -> bool:
    if p.exists() and not p.is_dir():
        raise InputError("--out", str(p), "exists and is not a sweep store directory")
    if not p.exists():
        parent = p.parent if str(p.parent) else Path(".")
        if not parent.is_dir():
            raise InputError("--out", str(p), f"directory {str(parent)!r} does not exist")
        if not os.access(parent, os.W_OK):
            raise InputError("--out", str(p), f"directory {str(parent)!r} is not writable")
        return False
    if not (p / MARKER).exists():
        if any(c.name != LOCK for c in p.iterdir()):  # a lock left by a run killed before its marker
            raise InputError("--out", str(p), f"is a non-empty directory without a {MARKER} sweep marker")
        return False
    meta = _read_marker(p)
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InputError(
            "--out", str(p),
            f"store written by an incompatible version (schema_version {version!r}, this version reads "
            f"{SCHEMA_VERSION}); use a new --out",
        )
    if meta.get("fingerprint") != fp:
        raise InputError(
            "--out", str(p), "store holds a different sweep (grid, problem, bank or settings differ); use a new --out"
        )
    return True


def _write_json_atomic(path: Path, obj: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str))
    os.replace(tmp, path)


def _part_files(path: Path) -> list[Path]:
    return sorted(path.glob("part-*.parquet"))


def _read_parts(path: Path) -> pd.DataFrame | None:
    """Every row of every part (duplicates kept), or None when there is no part yet."""
    for attempt in range(5):
        try:
            parts = [_read_part(f) for f in _part_files(path)]
        except FileNotFoundError:  # a writer merged parts between our listing and our read
            if attempt == 4:
                raise
            time.sleep(0.05)
            continue
        return pd.concat(parts, ignore_index=True) if parts else None
    return None  # pragma: no cover


def read_store(path: str | os.PathLike) -> pd.DataFrame:
    """All rows of a sweep store, one per ``point_id`` (sorted); an empty frame if none yet.

    Raises :class:`InputError` for a directory that is not a store of this schema version.
    """
    p = Path(path)
    if not (p / MARKER).exists():
        raise InputError("store", str(p), f"not a sweep store (no {MARKER})")
    meta = _read_marker(p)
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise InputError("store", str(p), f"incompatible schema_version {meta.get('schema_version')!r}")
    frame = _read_parts(p)
    if frame is None:
        return pd.DataFrame({"point_id": pd.Series([], dtype=np.int64)})
    frame = frame.drop_duplicates("point_id", keep="first").sort_values("point_id", kind="stable")
    return frame.reset_index(drop=True)


def _read_part(path: Path) -> pd.DataFrame:
    with open(path, "rb") as fh:  # a handle, for the reason given in _write_part
        return pd.read_parquet(fh)


def _write_part(path: Path, frame: pd.DataFrame) -> Path:
    """Write ``frame`` (sorted by point_id) as a new part: a temporary name, then one rename."""
    frame = frame.sort_values("point_id", kind="stable")
    name = f"part-{int(frame['point_id'].iloc[0]):08d}-{uuid.uuid4().hex[:12]}.parquet"
    tmp = path / f".{name}.tmp"
    with open(tmp, "wb") as fh:  # a handle: pandas would expand a path such as "~/..." to the home folder
        frame.to_parquet(fh, index=False)
    os.replace(tmp, path / name)
    return path / name


def _merge(path: Path, parts: list[Path]) -> Path:
    """Replace ``parts`` by one part holding their rows (once each): write it, then delete them."""
    frame = pd.concat([_read_part(f) for f in parts], ignore_index=True).drop_duplicates("point_id")
    merged = _write_part(path, frame)
    for f in parts:  # a kill here leaves rows twice: read_store drops them, _repair merges them
        with contextlib.suppress(FileNotFoundError):
            f.unlink()
    return merged


def _repair(path: Path) -> None:
    """Clean what a killed writer left in a store it no longer holds: temporary parts, duplicate rows."""
    for stale in path.glob(".part-*.tmp"):
        with contextlib.suppress(OSError):
            stale.unlink()
    frame = _read_parts(path)
    if frame is not None and frame["point_id"].duplicated().any():
        _merge(path, _part_files(path))


class _Writer:
    """Writes finished rows as atomic part files and merges its parts in levels of :data:`MERGE_EVERY`.

    Level 0 holds the parts of single flushes; :data:`MERGE_EVERY` parts of a level become one part
    of the next level, so a run of n points leaves O(log n) parts per level and rewrites each row
    O(log n) times; :meth:`close` merges what is left into one part.
    """

    def __init__(self, path: Path, flush_every: int, flush_s: float) -> None:
        self.path, self.flush_every, self.flush_s = path, max(1, int(flush_every)), float(flush_s)
        self.rows: list[dict[str, Any]] = []
        self.levels: list[list[Path]] = []
        self.last = time.monotonic()

    def add(self, rows: list[dict[str, Any]]) -> None:
        self.rows.extend(rows)
        if len(self.rows) >= self.flush_every or time.monotonic() - self.last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            self._push(_write_part(self.path, pd.DataFrame(self.rows)), 0)
            self.rows = []
        self.last = time.monotonic()

    def _push(self, part: Path, level: int) -> None:
        if len(self.levels) <= level:
            self.levels.append([])
        self.levels[level].append(part)
        if len(self.levels[level]) >= MERGE_EVERY:
            merged, self.levels[level] = _merge(self.path, self.levels[level]), []
            self._push(merged, level + 1)

    def close(self) -> None:
        self.flush()
        parts = [f for level in self.levels for f in level]
        if len(parts) > 1:
            _merge(self.path, parts)
        self.levels = []


# ---------------------------------------------------------------------- running
@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: every row, and how many points this run computed or found in the store."""

    frame: pd.DataFrame
    store: Path | None
    n_computed: int
    n_reused: int
    wall_time_s: float
    description: dict = field(default_factory=dict)


def _call(fn: Callable[..., dict[str, Any]], args: tuple, point_id: int) -> dict[str, Any]:
    return {"point_id": int(point_id), **{k: v for k, v in fn(*args).items() if k != "point_id"}}


def run_points(
    fn: Callable[..., dict[str, Any]],
    tasks: Sequence[tuple[int, tuple]],
    *,
    store: str | os.PathLike | None,
    description: dict[str, Any],
    executor: cf.Executor | None = None,
    workers: int | None = 1,
    scheduler: str | None = None,
    progress: bool = True,
    flush_every: int = 1,
    flush_s: float = 10.0,
    max_in_flight: int | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    desc: str = "sweep",
) -> SweepResult:
    """Evaluate ``fn(*args)`` for every ``(point_id, args)`` task and keep the rows in ``store``.

    ``fn`` must be a picklable module-level function returning a flat ``dict`` of scalars (one
    row). Points already in ``store`` are not recomputed. Rows come back sorted by ``point_id``.

    Parameters
    ----------
    description:
        JSON-able description of the sweep (grid, problem, bank, settings); its fingerprint
        decides whether an existing store holds this sweep.
    executor:
        An executor to use as is (not closed); otherwise one is opened from ``workers`` and
        ``scheduler`` (:func:`open_executor`).
    flush_every, flush_s:
        Write a part file once this many rows finished (default 1: each point as soon as it
        finishes, with the others that finished at the same moment) or ``flush_s`` seconds passed.
    max_in_flight:
        At most this many submitted, unfinished points (default ``4 * workers``, at least 8).
    connect_timeout_s:
        Timeout to reach ``scheduler``.
    desc:
        Label of the progress bar.
    """
    t0 = time.perf_counter()
    fp = fingerprint(description)
    path = Path(store) if store is not None else None
    exists = check_store(path, fp) if path is not None else False
    ids = [int(k) for k, _ in tasks]
    if len(set(ids)) != len(ids):
        raise ValueError("run_points: point ids must be unique")
    done = _done_ids(path, exists)
    todo = [(k, a) for k, a in tasks if k not in done]

    with contextlib.ExitStack() as stack:
        if executor is None and todo:  # an unreachable scheduler is refused before anything is written
            executor = stack.enter_context(open_executor(workers, scheduler, connect_timeout_s))
        if path is not None:
            path.mkdir(exist_ok=True)
            stack.enter_context(exclusive(path / LOCK, "--out", str(path), "cbm sweep"))
            exists = check_store(path, fp)  # again, holding the lock: another run may have written meanwhile
            if exists:
                _repair(path)
            else:
                _write_json_atomic(
                    path / MARKER,
                    {"format": STORE_FORMAT, "schema_version": SCHEMA_VERSION, "fingerprint": fp,
                     "description": description, "n_points": len(tasks)},
                )
            done = _done_ids(path, exists)
            todo = [(k, a) for k, a in tasks if k not in done]
        rows: list[dict[str, Any]] = []
        writer = _Writer(path, flush_every, flush_s) if path is not None else None
        if todo:
            if executor is None:
                executor = stack.enter_context(open_executor(workers, scheduler, connect_timeout_s))
            _drive(executor, fn, todo, rows, writer, progress, len(tasks), len(tasks) - len(todo), max_in_flight,
                   workers, desc)
        frame = read_store(path) if path is not None else None
    if frame is None:
        frame = pd.DataFrame(rows).sort_values("point_id", kind="stable").reset_index(drop=True)
    return SweepResult(frame, path, len(todo), len(tasks) - len(todo), time.perf_counter() - t0, description)


class WorkerDied(SolverError):
    """A worker process of the sweep's pool died (killed by a signal or exited) while computing points.

    Not a defect of the sweep or of its input: the operating system's out-of-memory killer, or a user's
    ``kill``, ends a worker. The message names the worker (pid, how it ended), the points lost with it
    and, with a store, that rerunning the same command resumes (the finished points are kept)."""

    def __init__(self, dead: list[tuple[int, int | None]], lost: int, done: int, total: int,
                 store: Path | None) -> None:
        how = "; ".join(f"pid {pid} {_ended(code)}" for pid, code in dead) or "a worker process died"
        head = f"sweep worker {how}" if dead else how
        if store is not None:
            tail = (f"{done:,} of {total:,} points are kept in {str(store)!r}: rerun the same command to resume "
                    "(maybe with fewer --workers, if memory ran out)")
        else:
            tail = f"{done:,} of {total:,} points had finished; rerun with fewer workers (nothing was stored)"
        super().__init__(f"{head}, with {lost:,} point(s) in flight; {tail}")
        self.dead, self.lost, self.done, self.total, self.store = dead, lost, done, total, store


def _ended(code: int | None) -> str:
    """How a process ended, from its exit code (``-N``: killed by signal ``N``)."""
    import signal

    if code is None:
        return "died"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        why = " (as the out-of-memory killer does)" if -code == signal.SIGKILL else ""
        return f"was killed by {name}{why}"
    return f"exited with code {code}"


def _dead_workers(executor: Any) -> list[tuple[int, int | None]]:
    """``(pid, exit code)`` of the pool's workers that ended by themselves (not by the pool's own SIGTERM of
    the survivors once it broke). Reads the pool's process table, which the standard library does not
    publish; an executor without one gives ``[]`` (the message then names no pid)."""
    import signal

    procs = getattr(executor, "_processes", None) or {}
    out = []
    for pid, proc in list(procs.items()):
        code = getattr(proc, "exitcode", None)
        if code not in (None, 0, -signal.SIGTERM):
            out.append((int(pid), code))
    return out


def _done_ids(path: Path | None, exists: bool) -> set[int]:
    return set(read_store(path)["point_id"].astype(int).tolist()) if path is not None and exists else set()


class _PoolBroke(Exception):
    """Internal: the process pool broke with ``lost`` points unfinished (:func:`_drive` says why)."""

    def __init__(self, lost: int) -> None:
        super().__init__(lost)
        self.lost = lost


def _drive(executor, fn, todo, rows, writer, progress, total, initial, max_in_flight, workers, desc) -> None:
    try:
        _drive_points(executor, fn, todo, rows, writer, progress, total, initial, max_in_flight, workers, desc)
    except _PoolBroke as broke:  # rows now holds every finished point, the late ones included (all stored)
        raise WorkerDied(_dead_workers(executor), broke.lost, initial + len(rows), total,
                         None if writer is None else writer.path) from None


def _drive_points(executor, fn, todo, rows, writer, progress, total, initial, max_in_flight, workers,
                  desc) -> None:
    limit = max_in_flight or max(8, 4 * int(workers or os.cpu_count() or 1))
    if isinstance(executor, SerialExecutor):  # it runs a point at submit: collect (and write) each at once
        limit = 1
    bar = progress_bar(total=total, initial=initial, enabled=progress, desc=desc, unit="pt", dynamic_ncols=True)
    pending: set[cf.Future] = set()
    queue = iter(todo)
    try:
        exhausted = False
        while pending or not exhausted:
            while not exhausted and len(pending) < limit:
                item = next(queue, None)
                if item is None:
                    exhausted = True
                    break
                k, args = item
                try:
                    pending.add(executor.submit(_call, fn, args, k))
                except BrokenProcessPool:  # the pool broke between two collections
                    raise _PoolBroke(len(pending) + 1) from None
            if not pending:
                break
            finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            error, batch = None, []
            for fut in finished:
                if fut.exception() is not None:
                    error = error or fut.exception()
                    continue
                batch.append(fut.result())
            rows.extend(batch)
            if writer is not None:  # written as soon as they finish: a kill loses none of them
                writer.add(batch)
            bar.update(len(batch))
            if isinstance(error, BrokenProcessPool):  # a worker was killed (the OOM killer, kill -9): not a bug
                raise _PoolBroke(len(pending) + len(finished) - len(batch))
            if error is not None:  # a failed point stops the sweep; every finished row is kept
                raise error
    finally:
        for fut in pending:
            fut.cancel()
        # keep what finished cleanly among the still-pending futures, then write everything
        late = [f.result() for f in pending if f.done() and not f.cancelled() and f.exception() is None]
        rows.extend(late)
        if writer is not None:
            writer.rows.extend(late)
            writer.close()
        bar.close()
