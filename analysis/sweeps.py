"""Cost sensitivity sweeps: grids of problem parameters and the CBM figures computed at each point.

A sweep evaluates :func:`evaluate_point` at every point of a grid (the Cartesian product of axes
``NAME=start:stop:count``, :func:`numpy.linspace` with both ends included) over :data:`PARAMETERS`
(the three costs and the six free probabilities of eq. (14)). Each point computes the optimised cost
rate of every policy, the POMDP optimum with its bounds and the information bounds
(:data:`ROW_COLUMNS`). Running the points (executors, the resumable Parquet store) is
:mod:`analysis.sweep_runner`; the core calls are in :mod:`analysis._sweep_core`.

Reproducibility
---------------
Point ``k`` gets the seed ``SeedSequence(seed, spawn_key=(k,))``, which is child ``k`` of
``SeedSequence(seed).spawn(n)``. Its value therefore depends on the point only, never on the worker
that ran it, the order of completion or the executor; the store sorts rows by ``point_id``.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import itertools
import math
import os
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from analysis import _sweep_core as core
from analysis.sweep_runner import (
    CONNECT_TIMEOUT_S,
    SCHEMA_VERSION,
    STORE_FORMAT,
    SerialExecutor,
    SweepResult,
    open_executor,
    read_store,
    run_points,
)
from cbm_common import InputError, as_seed_sequence
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, default_bank

__all__ = [
    "CONNECT_TIMEOUT_S",
    "SCHEMA_VERSION",
    "STORE_FORMAT",
    "HEURISTICS",
    "PARAMETERS",
    "ROW_COLUMNS",
    "VOLATILE_COLUMNS",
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

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_SPEC = re.compile(rf"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d{{1,30}})\s*$")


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


# ---------------------------------------------------------------------- the CBM point
#: The heuristic policies of every sweep row, in tie-break order (the cheapest wins, ties to the first).
HEURISTICS: tuple[str, ...] = ("TBR", "TBI", "CBR0", "CBR1", "CBR2")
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
    kw = {"c_i": problem.c_i, "c_p": problem.c_p, "c_c": problem.c_c, "name": problem.name, **costs}
    try:
        return CBMProblem.from_rates(P[0, 1:4], P[1:4, 4], **kw)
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

    ``g_<P>`` (``P`` in :data:`HEURISTICS`) is the exact cost rate of policy ``P`` at its optimised
    parameter ``param_<P>`` (tau for TBR/TBI, eta for CBR1/CBR2). ``g_pomdp`` is the POMDP policy's
    achievable cost (the solver's upper bound), ``pomdp_lower`` its certified lower bound and
    ``pomdp_rel_gap`` their relative gap; ``g_oracle`` is the full-information optimum and
    ``g_no_diag`` the optimum with inspections but no diagnostics. ``best_heuristic`` is the cheapest
    of TBR*, TBI*, CBR0, CBR1*, CBR2*; ``winner`` is ``"POMDP"`` when the POMDP policy beats it.
    """

    t0 = time.perf_counter()
    prob = apply_params(problem, params)
    row: dict[str, Any] = {k: float(v) for k, v in param_values(prob).items()}
    for kind in HEURISTICS:
        param, g = core.optimised(prob, bank, kind, settings.tau_max, settings.persistent)
        row[f"param_{kind}"], row[f"g_{kind}"] = float(param), float(g)
    g_heur = np.array([row[f"g_{k}"] for k in HEURISTICS])
    best = int(np.argmin(g_heur))
    row["best_heuristic"] = HEURISTICS[best]
    row["g_best_heuristic"] = float(g_heur[best])
    row["g_oracle"] = row["g_no_diag"] = math.nan
    if settings.info:
        row["g_oracle"], row["g_no_diag"] = core.information_bounds(prob, bank, settings, seed)
    row["g_pomdp"] = row["pomdp_lower"] = row["pomdp_rel_gap"] = math.nan
    row["pomdp_status"], row["pomdp_iter"] = "skipped", 0
    if settings.pomdp:
        res = core.pomdp(prob, bank, settings, seed)
        row["g_pomdp"], row["pomdp_lower"] = float(res.upper), float(res.lower)
        row["pomdp_rel_gap"] = float(res.rel_gap)
        row["pomdp_status"], row["pomdp_iter"] = str(res.status.value), int(res.n_iter)
    better = math.isfinite(row["g_pomdp"]) and row["g_pomdp"] < row["g_best_heuristic"] - 1e-9
    row["winner"] = "POMDP" if better else row["best_heuristic"]
    row["seconds"] = time.perf_counter() - t0
    return row


#: Columns of a sweep row besides ``point_id`` (the schema of :data:`SCHEMA_VERSION`).
ROW_COLUMNS: tuple[str, ...] = (
    *PARAMETERS,
    *(f"{p}_{k}" for k in HEURISTICS for p in ("param", "g")),
    "best_heuristic", "g_best_heuristic", "g_oracle", "g_no_diag", "g_pomdp", "pomdp_lower", "pomdp_rel_gap",
    "pomdp_status", "pomdp_iter", "winner", "seconds",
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
                     workers=workers, scheduler=scheduler, progress=progress,
                     desc="sweep" if label == "grid" else label)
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
    # every constraint of eq. (14) is linear in the parameters, so checking the 2^d corners of the grid
    # refuses an invalid grid before any work
    for corner in itertools.product(*((a.start, a.stop) for a in parsed)):
        apply_params(prob, dict(zip((a.name for a in parsed), corner, strict=True)))
    return sweep_points(points, prob, bank, store, settings, extra={"axes": [a.spec for a in parsed]}, **options)
