"""Cost sensitivity sweeps: grids of problem parameters, run on any executor, stored resumably.

A sweep evaluates one *point function* at every point of a grid (the Cartesian product of axes
``NAME=start:stop:count``, :func:`numpy.linspace` with both ends included). The default point
function, :func:`analysis.sweep_point.evaluate_point`, computes the optimised cost rate of every
policy, the POMDP optimum with its bounds and the information bounds at one cost combination.

Executors
---------
Points are submitted to a :class:`concurrent.futures.Executor`: in-process (``workers=1``), a local
:class:`~concurrent.futures.ProcessPoolExecutor` (``workers=N``, the default uses every core), or
the executor of a :class:`dask.distributed.Client` connected to ``scheduler`` (``tcp://host:8786``).
The client connects with a short timeout (:data:`CONNECT_TIMEOUT_S`), so an unreachable scheduler
fails fast, before anything is written.

Reproducibility
---------------
Point ``k`` gets the seed ``SeedSequence(seed, spawn_key=(k,))``, which is child ``k`` of
``SeedSequence(seed).spawn(n)``. Its value therefore depends on the point only, never on the worker
that ran it, the order of completion or the executor; the store sorts rows by ``point_id``.

The store
---------
A directory holding ``_sweep.json`` (``format``, ``schema_version``, the sweep's fingerprint and its
description) and Parquet part files ``part-*.parquet``. Each part is written to a temporary name and
renamed, so a part is either complete or absent; the marker is written before the first part. Rows
are flushed every few points (and when the run stops, by error or Ctrl-C), so an interrupted sweep
loses at most the points in flight. Running the same sweep again against the same store reads the
``point_id`` values present and computes only the missing points. A store with another
``schema_version`` or another fingerprint (other grid, problem, bank or settings) is refused with an
:class:`~cbm_common.InputError` before any work. Read a store with :func:`read_store` (or
``pandas.read_parquet(STORE)``, which reads the parts as one table).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError, as_seed_sequence
from cbm_pomdp.bank import PosteriorBank
from cbm_pomdp.model import CBMProblem

__all__ = [
    "CONNECT_TIMEOUT_S",
    "SCHEMA_VERSION",
    "STORE_FORMAT",
    "PARAMETERS",
    "ROW_COLUMNS",
    "GridAxis",
    "SerialExecutor",
    "SweepResult",
    "SweepSettings",
    "apply_params",
    "evaluate_point",
    "grid_points",
    "open_executor",
    "param_values",
    "parse_grid",
    "point_seed",
    "read_store",
    "run_points",
    "run_sweep",
    "sweep_points",
]

#: Version of the store layout and of the row schema; a store with another version is refused.
SCHEMA_VERSION = 1
STORE_FORMAT = "cbm-sweep"
MARKER = "_sweep.json"
#: Seconds to wait for a dask scheduler before giving up.
CONNECT_TIMEOUT_S = 5.0

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_SPEC = re.compile(rf"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d+)\s*$")


# ---------------------------------------------------------------------- grids
@dataclass(frozen=True)
class GridAxis:
    """One axis of a sweep grid: ``count`` values from ``start`` to ``stop``, both included."""

    name: str
    start: float
    stop: float
    count: int

    @property
    def values(self) -> np.ndarray:
        """``(count,)`` grid values (``numpy.linspace``; a single value is ``start``)."""
        return np.linspace(self.start, self.stop, self.count)

    @property
    def spec(self) -> str:
        return f"{self.name}={self.start:g}:{self.stop:g}:{self.count}"


def parse_grid(spec: str, allowed: Sequence[str] | None = None) -> GridAxis:
    """Parse ``NAME=start:stop:count`` (for example ``C_I=0.5:8:16``).

    Raises
    ------
    InputError
        Naming ``--grid`` and the spec: not of that form, ``count < 1``, non-finite bounds,
        ``start == stop`` with ``count > 1``, or a name outside ``allowed``.
    """
    m = _SPEC.match(spec) if isinstance(spec, str) else None
    if m is None:
        raise InputError("--grid", spec, "expected NAME=start:stop:count, for example C_I=0.5:8:16")
    name, start, stop, count = m.group(1), float(m.group(2)), float(m.group(3)), int(m.group(4))
    if allowed is not None and name not in allowed:
        raise InputError("--grid", spec, f"unknown parameter {name!r} (allowed: {', '.join(allowed)})")
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise InputError("--grid", spec, "start and stop must be finite")
    if count < 1:
        raise InputError("--grid", spec, "count must be >= 1")
    if count > 1 and start == stop:
        raise InputError("--grid", spec, "start equals stop: use count 1 for a single value")
    return GridAxis(name, start, stop, count)


def grid_points(axes: Sequence[GridAxis]) -> pd.DataFrame:
    """All grid points: one row per point, ``point_id`` 0..n-1 in C order (last axis fastest).

    Raises :class:`InputError` when an axis name repeats.
    """
    names = [a.name for a in axes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError("--grid", dup[0], "the same parameter is given twice")
    if not axes:
        return pd.DataFrame({"point_id": [0]})
    combos = list(itertools.product(*(a.values for a in axes)))
    frame = pd.DataFrame(combos, columns=names)
    frame.insert(0, "point_id", np.arange(len(frame), dtype=np.int64))
    return frame


def point_seed(seed: int, point_id: int) -> np.random.SeedSequence:
    """The seed of point ``point_id``: child ``point_id`` of ``SeedSequence(seed)``."""
    root = as_seed_sequence(seed)
    return np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, int(point_id)))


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


def connect(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S):
    """A :class:`dask.distributed.Client` for ``scheduler``, or :class:`InputError` within ``timeout_s``."""
    from distributed import Client

    try:
        return Client(scheduler, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        why = " ".join(str(exc).split())[:120] or type(exc).__name__
        problem = f"cannot reach the dask scheduler within {timeout_s:g} s: {why}"
        raise InputError("--scheduler", scheduler, problem) from None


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
    with cf.ProcessPoolExecutor(max_workers=n) as ex:
        yield ex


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
    p = Path(path)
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
        if any(p.iterdir()):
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
    parts = [pd.read_parquet(f) for f in _part_files(p)]
    if not parts:
        return pd.DataFrame({"point_id": pd.Series([], dtype=np.int64)})
    frame = pd.concat(parts, ignore_index=True)
    frame = frame.drop_duplicates("point_id", keep="first").sort_values("point_id", kind="stable")
    return frame.reset_index(drop=True)


def store_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The marker of a store (format, schema_version, fingerprint, description)."""
    return _read_marker(Path(path))


class _Writer:
    """Buffers finished rows and writes them as atomic part files."""

    def __init__(self, path: Path, flush_every: int, flush_s: float) -> None:
        self.path, self.flush_every, self.flush_s = path, max(1, int(flush_every)), float(flush_s)
        self.rows: list[dict[str, Any]] = []
        self.last = time.monotonic()

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if len(self.rows) >= self.flush_every or time.monotonic() - self.last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if not self.rows:
            return
        frame = pd.DataFrame(self.rows).sort_values("point_id", kind="stable")
        first = int(frame["point_id"].iloc[0])
        name = f"part-{first:08d}-{uuid.uuid4().hex[:12]}.parquet"
        tmp = self.path / f".{name}.tmp"
        frame.to_parquet(tmp, index=False)
        os.replace(tmp, self.path / name)
        self.rows = []
        self.last = time.monotonic()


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
    flush_every: int = 8,
    flush_s: float = 10.0,
    max_in_flight: int | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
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
        Write a part file after this many rows or seconds, whichever comes first.
    max_in_flight:
        At most this many submitted, unfinished points (default ``4 * workers``, at least 8).
    connect_timeout_s:
        Timeout to reach ``scheduler``.
    """
    t0 = time.perf_counter()
    fp = fingerprint(description)
    path = Path(store) if store is not None else None
    exists = check_store(path, fp) if path is not None else False
    ids = [int(k) for k, _ in tasks]
    if len(set(ids)) != len(ids):
        raise ValueError("run_points: point ids must be unique")

    done = set()
    if exists:
        done = set(read_store(path)["point_id"].astype(int).tolist())
        for stale in path.glob(".part-*.tmp"):
            with contextlib.suppress(OSError):
                stale.unlink()
    todo = [(k, a) for k, a in tasks if k not in done]

    with contextlib.ExitStack() as stack:
        if executor is None and todo:
            executor = stack.enter_context(open_executor(workers, scheduler, connect_timeout_s))
        if path is not None and not exists:
            path.mkdir(exist_ok=True)
            _write_json_atomic(
                path / MARKER,
                {"format": STORE_FORMAT, "schema_version": SCHEMA_VERSION, "fingerprint": fp,
                 "description": description, "n_points": len(tasks)},
            )
        rows: list[dict[str, Any]] = []
        writer = _Writer(path, flush_every, flush_s) if path is not None else None
        if todo:
            _drive(executor, fn, todo, rows, writer, progress, len(tasks), len(tasks) - len(todo), max_in_flight,
                   workers)
    if path is not None:
        frame = read_store(path)
    else:
        frame = pd.DataFrame(rows).sort_values("point_id", kind="stable").reset_index(drop=True)
    return SweepResult(frame, path, len(todo), len(tasks) - len(todo), time.perf_counter() - t0, description)


def _drive(executor, fn, todo, rows, writer, progress, total, initial, max_in_flight, workers) -> None:
    from tqdm.auto import tqdm

    limit = max_in_flight or max(8, 4 * int(workers or os.cpu_count() or 1))
    bar = tqdm(total=total, initial=initial, desc="sweep", unit="pt", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)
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
                pending.add(executor.submit(_call, fn, args, k))
            if not pending:
                break
            finished, pending = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
            error = None
            for fut in finished:
                if fut.exception() is not None:
                    error = error or fut.exception()
                    continue
                rows.append(fut.result())
                if writer is not None:
                    writer.add(fut.result())
                bar.update(1)
            if error is not None:  # a failed point stops the sweep; every finished row is kept
                raise error
    finally:
        for fut in pending:
            fut.cancel()
        # keep what finished cleanly among the still-pending futures, then write everything
        for fut in pending:
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                rows.append(fut.result())
                if writer is not None:
                    writer.rows.append(fut.result())
        if writer is not None:
            writer.flush()
        bar.close()


# ---------------------------------------------------------------------- the CBM point
#: Parameters a sweep can vary: the three costs and the six free probabilities of eq. (14).
PARAMETERS: tuple[str, ...] = ("C_I", "C_P", "C_C", "p_HO", "p_HI", "p_HB", "p_OF", "p_IF", "p_BF")
_COST_FIELD = {"C_I": "c_i", "C_P": "c_p", "C_C": "c_c"}
_PROB_INDEX = {"p_HO": (0, 1), "p_HI": (0, 2), "p_HB": (0, 3), "p_OF": (1, 4), "p_IF": (2, 4), "p_BF": (3, 4)}


def param_values(problem: CBMProblem) -> dict[str, float]:
    """The values of :data:`PARAMETERS` in ``problem``."""
    out = {k: float(getattr(problem, f)) for k, f in _COST_FIELD.items()}
    out.update({k: float(problem.transition[i, j]) for k, (i, j) in _PROB_INDEX.items()})
    return out


def apply_params(problem: CBMProblem, params: dict[str, float]) -> CBMProblem:
    """``problem`` with some :data:`PARAMETERS` changed; p_HH and p_OO/p_II/p_BB absorb the change.

    Raises :class:`InputError` naming the parameter when the result is not a valid problem.
    """
    costs = {_COST_FIELD[k]: float(v) for k, v in params.items() if k in _COST_FIELD}
    P = problem.transition.copy()
    for k, v in params.items():
        if k in _PROB_INDEX:
            i, j = _PROB_INDEX[k]
            P[i, j] = float(v)
        elif k not in _COST_FIELD:
            raise InputError("--grid", k, f"unknown parameter (allowed: {', '.join(PARAMETERS)})")
    P[0, 0] = 1.0 - P[0, 1:4].sum()
    for f in (1, 2, 3):
        P[f, f] = 1.0 - P[f, 4]
    try:
        return problem.replace(transition=P, **costs)
    except InputError as exc:
        raise InputError("--grid", params, f"gives an invalid problem: {exc}") from None


@dataclass(frozen=True)
class SweepSettings:
    """What each point computes, and how hard the POMDP solver works there.

    Attributes
    ----------
    pomdp:
        Solve the POMDP at every point (the slow part); otherwise ``g_pomdp`` is NaN.
    pomdp_gap, pomdp_time_limit_s:
        The solver's stopping rule per point: a relative gap and a wall-clock safety limit. Sweeps use
        a looser gap than a single solve (1 % by default) so that they stay feasible; every row keeps
        the solver's status and both bounds. Results are reproducible as long as the gap, not the time
        limit, stops the solver.
    info:
        Compute the information bounds (oracle, no diagnostics).
    tau_max:
        Largest period searched for TBR and TBI (the core's search stops earlier at a proven bound).
    persistent:
        Defect-persistent bank draws in the exact evaluation of the threshold policies.
    seed:
        Root seed; point ``k`` uses :func:`point_seed` ``(seed, k)``.
    """

    pomdp: bool = True
    pomdp_gap: float = 0.01
    pomdp_time_limit_s: float = 20.0
    info: bool = True
    tau_max: int = 30
    persistent: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.pomdp_gap > 0:
            raise InputError("--pomdp-gap", self.pomdp_gap, "must be > 0")
        if not self.pomdp_time_limit_s > 0:
            raise InputError("--pomdp-time-limit", self.pomdp_time_limit_s, "must be > 0")
        if int(self.tau_max) < 1:
            raise InputError("--tau-max", self.tau_max, "must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def evaluate_point(
    problem: CBMProblem, bank: PosteriorBank, params: dict[str, float], settings: SweepSettings,
    seed: np.random.SeedSequence,
) -> dict[str, Any]:
    """Every figure of one sweep point (one row of the store; :data:`ROW_COLUMNS`).

    ``g_<P>`` is the exact cost rate of policy ``P`` at its optimised parameter ``param_<P>`` (tau for
    TBR/TBI, eta for CBR1/CBR2). ``g_pomdp`` is the POMDP policy's achievable cost (the solver's upper
    bound) and ``pomdp_lower`` its certified lower bound; ``g_oracle`` the perfect-information cost;
    ``g_no_diag`` the optimum with inspections but no diagnostics. ``best_heuristic`` is the cheapest
    of TBR*, TBI*, CBR0, CBR1*, CBR2*; ``winner`` is ``"POMDP"`` when the POMDP policy beats it.
    """
    from analysis import _sweep_core as core

    t0 = time.perf_counter()
    prob = apply_params(problem, params)
    row: dict[str, Any] = {k: float(v) for k, v in param_values(prob).items()}
    for kind in ("TBR", "TBI", "CBR0", "CBR1", "CBR2"):
        param, g = core.optimised(prob, bank, kind, settings.tau_max, settings.persistent)
        row[f"param_{kind}"], row[f"g_{kind}"] = float(param), float(g)
    g_heur = np.array([row[f"g_{k}"] for k in ("TBR", "TBI", "CBR0", "CBR1", "CBR2")])
    best = int(np.argmin(g_heur))
    row["best_heuristic"] = ("TBR", "TBI", "CBR0", "CBR1", "CBR2")[best]
    row["g_best_heuristic"] = float(g_heur[best])
    row["g_oracle"] = row["g_no_diag"] = math.nan
    if settings.info:
        row["g_oracle"], row["g_no_diag"] = core.information_bounds(prob, bank, settings, seed)
    row["g_pomdp"] = row["pomdp_lower"] = math.nan
    row["pomdp_status"], row["pomdp_iter"] = "skipped", 0
    if settings.pomdp:
        res = core.pomdp(prob, bank, settings, seed)
        row["g_pomdp"], row["pomdp_lower"] = float(res.upper), float(res.lower)
        row["pomdp_status"], row["pomdp_iter"] = str(res.status.value), int(res.n_iter)
    better = math.isfinite(row["g_pomdp"]) and row["g_pomdp"] < row["g_best_heuristic"] - 1e-9
    row["winner"] = "POMDP" if better else row["best_heuristic"]
    row["seconds"] = time.perf_counter() - t0
    return row


#: Columns of a sweep row besides ``point_id`` (the schema of :data:`SCHEMA_VERSION`).
ROW_COLUMNS: tuple[str, ...] = (
    *PARAMETERS,
    *(f"{p}_{k}" for k in ("TBR", "TBI", "CBR0", "CBR1", "CBR2") for p in ("param", "g")),
    "best_heuristic", "g_best_heuristic", "g_oracle", "g_no_diag", "g_pomdp", "pomdp_lower", "pomdp_status",
    "pomdp_iter", "winner", "seconds",
)
#: Columns that vary between runs of the same point (timings); excluded from reproducibility checks.
VOLATILE_COLUMNS: tuple[str, ...] = ("seconds",)


def _bank_digest(bank: PosteriorBank) -> str:
    h = hashlib.sha256()
    for arr in (bank.states, bank.probs, bank.defect_ids if bank.defect_ids is not None else np.zeros(0)):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


def sweep_points(
    points: pd.DataFrame,
    problem: CBMProblem | None = None,
    bank: PosteriorBank | None = None,
    store: str | os.PathLike | None = None,
    settings: SweepSettings | None = None,
    *,
    label: str = "grid",
    workers: int | None = 1,
    scheduler: str | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    extra: dict[str, Any] | None = None,
) -> SweepResult:
    """Evaluate :func:`evaluate_point` at every row of ``points`` (``point_id`` + parameter columns).

    The result frame holds the point columns (all of them, e.g. ``parameter``/``side`` of a tornado)
    joined with the computed rows. See :func:`run_points` for ``store``, ``workers``, ``scheduler``.
    """
    from cbm_pomdp.bank import default_bank

    prob = problem or CBMProblem.paper()
    bnk = bank or default_bank()
    st = settings or SweepSettings()
    names = [c for c in points.columns if c in PARAMETERS]
    tasks = []
    for rec in points.to_dict("records"):
        pid = int(rec["point_id"])
        params = {n: float(rec[n]) for n in names}
        tasks.append((pid, (prob, bnk, params, st, point_seed(st.seed, pid))))
    description = {
        "kind": label, "points": points.to_dict("list"), "problem": prob.to_dict(), "settings": st.to_dict(),
        "bank": {"source": bnk.source, "synthetic": bnk.synthetic, "n": bnk.n, "digest": _bank_digest(bnk)},
        **(extra or {}),
    }
    res = run_points(evaluate_point, tasks, store=store, description=description, executor=executor,
                     workers=workers, scheduler=scheduler, progress=progress)
    other = [c for c in points.columns if c not in PARAMETERS]
    frame = points[other].merge(res.frame, on="point_id", how="inner")
    return SweepResult(frame, res.store, res.n_computed, res.n_reused, res.wall_time_s, description)


def run_sweep(
    axes: Sequence[GridAxis | str],
    problem: CBMProblem | None = None,
    bank: PosteriorBank | None = None,
    store: str | os.PathLike | None = None,
    settings: SweepSettings | None = None,
    **options: Any,
) -> SweepResult:
    """A cost (or probability) grid sweep: :func:`sweep_points` over the product of ``axes``.

    Parameters
    ----------
    axes:
        :class:`GridAxis` objects or ``NAME=start:stop:count`` specs over :data:`PARAMETERS`.
    options:
        ``workers``, ``scheduler``, ``executor``, ``progress`` (see :func:`run_points`).

    Returns
    -------
    SweepResult
        ``frame``: one row per grid point (:data:`ROW_COLUMNS`), sorted by ``point_id``.
    """
    parsed = [a if isinstance(a, GridAxis) else parse_grid(a, PARAMETERS) for a in axes]
    for a in parsed:
        if a.name not in PARAMETERS:
            raise InputError("--grid", a.spec, f"unknown parameter {a.name!r} (allowed: {', '.join(PARAMETERS)})")
    points = grid_points(parsed)
    prob = problem or CBMProblem.paper()
    for rec in points.head(1).to_dict("records") + points.tail(1).to_dict("records"):
        apply_params(prob, {a.name: rec[a.name] for a in parsed})  # refuse an invalid corner before any work
    return sweep_points(points, prob, bank, store, settings, extra={"axes": [a.spec for a in parsed]}, **options)
