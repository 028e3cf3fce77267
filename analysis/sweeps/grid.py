"""Cost sensitivity sweeps: grids of problem parameters and the CBM figures computed at each point.

A sweep evaluates :func:`evaluate_point` at every point of a grid (the Cartesian product of axes
``NAME=start:stop:count``, :func:`numpy.linspace` with both ends included) over :data:`PARAMETERS`
(:func:`parameter_names`: for the paper's states the three costs and the six free probabilities of
eq. (14); for any config its costs, per-state C_P, transition entries ``P[from][to]``, detection
probabilities and discount, named by the user's states). Each point computes the optimised cost
rate of every policy, the POMDP optimum with its bounds and the information bounds
(:data:`ROW_COLUMNS`). Running the points (executors, the resumable Parquet store) is
:mod:`analysis.sweeps.runner`; the core calls are in :mod:`analysis.sweeps.decision_calls`.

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

from analysis.sweeps import decision_calls as core
from analysis.sweeps.runner import (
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
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_pomdp import CBMProblem, PosteriorBank, default_bank

__all__ = [
    "CONNECT_TIMEOUT_S",
    "GridAxis",
    "HEURISTICS",
    "PARAMETERS",
    "PARAMETER_HELP",
    "ROW_COLUMNS",
    "SCHEMA_VERSION",
    "STORE_FORMAT",
    "SerialExecutor",
    "SweepResult",
    "SweepSettings",
    "VOLATILE_COLUMNS",
    "apply_params",
    "bank_digest",
    "check_parameter",
    "evaluate_point",
    "grid_points",
    "is_parameter",
    "open_executor",
    "param_values",
    "parameter_names",
    "parse_grid",
    "point_seed",
    "read_store",
    "run_points",
    "run_sweep",
    "sweep_points",
]

_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
_SPEC = re.compile(rf"^\s*([^=\s](?:[^=]*[^=\s])?)\s*=\s*({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d{{1,30}})\s*$")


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
    """Parse ``NAME=start:stop:count`` (for example ``C_I=0.5:8:16`` or ``P[worn][severe]=0.05:0.2:4``).

    The name is checked against ``allowed`` when given; against a problem by :func:`check_parameter`.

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
#: The paper's parameter names: the three costs and the six free probabilities of eq. (14). They
#: stay the parameters of the paper's states; every problem also takes :func:`parameter_names`'s.
PARAMETERS: tuple[str, ...] = ("C_I", "C_P", "C_C", "p_HO", "p_HI", "p_HB", "p_OF", "p_IF", "p_BF")
_COST_FIELD = {"C_I": "c_i", "C_P": "c_p", "C_C": "c_c"}
_PROB_INDEX = {"p_HO": (0, 1), "p_HI": (0, 2), "p_HB": (0, 3), "p_OF": (1, 4), "p_IF": (2, 4), "p_BF": (3, 4)}
_ENTRY = re.compile(r"^P\[(?P<a>[^\]]+)\]\[(?P<b>[^\]]+)\]$")
PARAMETER_HELP = ("C_I, C_C; C_P (every state's preventive cost, scaled together: the value is the largest) or "
                  "C_P.<state>; C_O.<state> (operating cost per step); P[<from>][<to>] (a transition entry, "
                  "the row's self-loop absorbs the change); detection.<state> or detection (every degraded "
                  "state); false_alarm; discount (a discounted problem). The paper's states also take p_HO, "
                  "p_HI, p_HB, p_OF, p_IF, p_BF (= P[H][O], ...)")


def _entry(problem: CBMProblem, name: str) -> tuple[int, int] | None:
    """Canonical ``(i, j)`` of a transition parameter (``p_HO`` or ``P[from][to]``), else None."""
    if name in _PROB_INDEX and problem.is_paper_layout:
        return _PROB_INDEX[name]
    m = _ENTRY.match(name)
    if m is None:
        return None
    a, b = m.group("a"), m.group("b")
    for s in (a, b):
        if s not in problem.states:
            raise InputError("--grid", name, f"unknown state {s!r} (states: {', '.join(problem.states)})")
    i, j = problem.states.index(a), problem.states.index(b)
    if i >= problem.n_alive:
        raise InputError("--grid", name, f"{a} is a failed state (absorbing: its row is fixed)")
    if i == j:
        raise InputError("--grid", name, "a self-loop is not a parameter: it absorbs the change of its row's "
                         f"other entries (sweep P[{a}][<to>] instead)")
    return i, j


def check_parameter(problem: CBMProblem, name: str, spec: str | None = None) -> str:
    """``name`` if it is a sweep parameter of ``problem`` (:data:`PARAMETER_HELP`), else InputError on
    ``--grid`` (its value the whole ``spec`` when given, e.g. ``"X=1:2:3"``)."""
    if spec is None:
        return _check_parameter(problem, name)
    try:
        return _check_parameter(problem, name)
    except InputError as exc:
        raise InputError(exc.field, spec, exc.problem) from None


def _check_parameter(problem: CBMProblem, name: str) -> str:
    if name in _COST_FIELD or name == "false_alarm" or name == "detection":
        return name
    if name == "discount":
        if problem.discount is None:
            raise InputError("--grid", name, 'the problem\'s objective is the long-run average; set [objective] '
                             'kind = "discounted" to sweep its discount')
        return name
    if _entry(problem, name) is not None:
        return name
    head, dot, state = name.partition(".")
    if dot and head in ("C_P", "C_O", "detection"):
        pool = problem.degraded if head == "detection" else problem.alive
        if state not in pool:
            what = "degraded" if head == "detection" else "non-failed"
            raise InputError("--grid", name, f"unknown {what} state {state!r} (states: {', '.join(pool)})")
        return name
    raise InputError("--grid", name, f"unknown parameter (allowed: {PARAMETER_HELP})")


def _uniform(values: np.ndarray) -> bool:
    """One value for every state (a per-state cost that is a single parameter)."""
    return bool(np.all(values == values[0]))


def parameter_names(problem: CBMProblem) -> tuple[str, ...]:
    """The default parameters of ``problem`` (those of its tornado; independent coordinates).

    The paper's states: :data:`PARAMETERS`. Any other problem: ``C_I``, ``C_C``; ``C_P`` or, when the
    preventive cost differs between states, ``C_P.<state>`` per state; ``C_O.<state>`` for each state
    with an operating cost; ``P[from][to]`` for every non-zero off-diagonal entry of a non-failed row;
    ``false_alarm`` and ``detection.<state>`` under imperfect inspection; ``discount`` when discounted.
    """
    if problem.is_paper_layout and problem.perfect_inspection and problem.discount is None \
            and not np.any(problem.operating != 0) and _uniform(problem.c_p):
        return PARAMETERS
    names = ["C_I"]
    names += ["C_P"] if _uniform(problem.c_p) else [f"C_P.{s}" for s in problem.alive]
    names.append("C_C")
    names += [f"C_O.{s}" for s, v in zip(problem.alive, problem.operating, strict=True) if v != 0]
    P, st = problem.transition, problem.states
    names += [f"P[{st[i]}][{st[j]}]" for i in range(problem.n_alive) for j in range(len(st))
              if i != j and P[i, j] > 0]
    if not problem.perfect_inspection:
        names += ["false_alarm", *(f"detection.{s}" for s in problem.degraded)]
    if problem.discount is not None:
        names.append("discount")
    return tuple(names)


def param_values(problem: CBMProblem, names: Sequence[str] | None = None) -> dict[str, float]:
    """The values of ``names`` (default :func:`parameter_names`) in ``problem``."""
    out: dict[str, float] = {}
    for n in names or parameter_names(problem):
        check_parameter(problem, n)
        ij = _entry(problem, n)
        if ij is not None:
            out[n] = float(problem.transition[ij])
        elif n == "C_P":
            out[n] = float(np.max(problem.c_p))
        elif n in _COST_FIELD:
            out[n] = float(getattr(problem, _COST_FIELD[n]))
        elif n == "false_alarm":
            out[n] = float(problem.detection[0])
        elif n == "detection":
            out[n] = float(np.max(problem.detection[1:])) if problem.n_alive > 1 else 1.0
        elif n == "discount":
            out[n] = float(problem.discount)
        else:
            head, _, state = n.partition(".")
            k = problem.alive.index(state)
            out[n] = float({"C_P": problem.c_p, "C_O": problem.operating, "detection": problem.detection}[head][k])
    return out


def apply_params(problem: CBMProblem, params: dict[str, float]) -> CBMProblem:
    """``problem`` with some parameters changed (:func:`check_parameter`).

    A transition entry moves the self-loop of its row (p_HH absorbs a change of p_HO, p_OO one of
    p_OF); ``C_P`` scales every state's preventive cost so that the largest becomes the value (the
    paper's single C_P is set); ``C_P.<state>``, ``C_O.<state>``, ``detection.<state>`` set one
    state's value, ``detection`` every degraded state's. Raises :class:`InputError` on ``--grid``
    naming the parameters when the result is not a valid problem (a self-loop outside [0, 1], ...).
    """
    for k in params:
        check_parameter(problem, k)
    P = problem.transition.copy()
    cp, op, det = problem.c_p.copy(), problem.operating.copy(), problem.detection.copy()
    kw: dict[str, Any] = {}
    rows = set()
    for k, v in params.items():
        v = float(v)
        ij = _entry(problem, k)
        if ij is not None:
            P[ij] = v
            rows.add(ij[0])
        elif k == "C_P":
            top = float(np.max(cp))
            cp = np.full_like(cp, v) if top == 0 else cp * (v / top)
        elif k in _COST_FIELD:
            kw[_COST_FIELD[k]] = v
        elif k == "false_alarm":
            det[0] = v
        elif k == "detection":
            det[1:] = v
        elif k == "discount":
            kw["discount"] = v
    for k, v in params.items():  # one state's values after the scalings above
        head, dot, state = k.partition(".")
        if dot and head in ("C_P", "C_O", "detection") and not k.startswith("P["):
            {"C_P": cp, "C_O": op, "detection": det}[head][problem.alive.index(state)] = float(v)
    for i in sorted(rows):
        others = np.delete(P[i], i)
        P[i, i] = 1.0 - others.sum()
        if not 0.0 <= P[i, i] <= 1.0:
            s = problem.states[i]
            raise InputError("--grid", params, f"gives an invalid problem: P[{s}][{s}] = {P[i, i]:.6g}, outside "
                             "[0, 1] (the self-loop absorbs the row's changes)")
    try:
        if problem.is_paper_layout and not rows - {0, 1, 2, 3} and _eq14(P):
            out = CBMProblem.from_rates(P[0, 1:4], P[1:4, 4], c_i=kw.get("c_i", problem.c_i),
                                        c_p=cp if np.any(cp != cp[0]) else float(cp[0]),
                                        c_c=kw.get("c_c", problem.c_c), name=problem.name)
            same = (np.array_equal(op, out.operating) and np.array_equal(det, out.detection)
                    and kw.get("discount", problem.discount) is None)
            return out if same else out.replace(operating=op, detection=det,
                                                discount=kw.get("discount", problem.discount))
        return problem.replace(transition=P, c_p=cp, operating=op, detection=det, **kw)
    except InputError as exc:
        raise InputError("--grid", params, f"gives an invalid problem: {exc}") from None


def _eq14(P: np.ndarray) -> bool:
    """The structure of eq. (14): H moves to O, I, B; each fault only stays or fails."""
    mask = np.zeros((5, 5), dtype=bool)
    mask[0, :4] = True
    mask[[1, 2, 3], [1, 2, 3]] = True
    mask[1:, 4] = True
    return not np.any(P[~mask] != 0)


@dataclass(frozen=True)
class SweepSettings:
    """What each point computes, and how hard the POMDP solver works there.

    Attributes
    ----------
    pomdp:
        Solve the POMDP at every point (the slow part); otherwise ``g_pomdp`` is NaN.
    rel_gap, time_limit:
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
    rel_gap: float = 0.01
    time_limit: float = 20.0
    info: bool = True
    tau_max: int = 30
    persistent: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.rel_gap > 0:
            raise InputError("rel_gap", self.rel_gap, "must be > 0")
        if not self.time_limit > 0:
            raise InputError("time_limit", self.time_limit, "must be > 0")
        if int(self.tau_max) < 1:
            raise InputError("tau_max", self.tau_max, "must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def evaluate_point(
    problem: CBMProblem, bank: PosteriorBank, params: dict[str, float], settings: SweepSettings,
    seed: np.random.SeedSequence, observation: Any = None,
) -> dict[str, Any]:
    """Every figure of one sweep point (one row of the store; :data:`ROW_COLUMNS`).

    ``g_<P>`` (``P`` in :data:`HEURISTICS`) is the exact cost rate of policy ``P`` at its optimised
    parameter ``param_<P>`` (tau for TBR/TBI, eta for CBR1/CBR2). ``g_pomdp`` is the POMDP policy's
    achievable cost (the solver's upper bound), ``pomdp_lower`` its certified lower bound and
    ``pomdp_rel_gap`` their relative gap; ``g_oracle`` is the full-information optimum and
    ``g_no_diag`` the optimum with inspections but no diagnostics. ``best_heuristic`` is the cheapest
    of TBR*, TBI*, CBR0, CBR1*, CBR2*; ``winner`` is ``"POMDP"`` when the POMDP policy beats it.
    The parameter columns come first: :func:`parameter_names` of ``problem`` and the swept ones.
    For a discounted problem every ``g_*`` is the expected discounted cost from a new component.
    ``observation``: the POMDP's observation model (default: estimated from ``bank``; a confusion
    matrix's own model for a ``kind = "confusion"`` config).
    """

    t0 = time.perf_counter()
    prob = apply_params(problem, params)
    names = list(dict.fromkeys([*parameter_names(problem), *params]))
    row: dict[str, Any] = {k: float(v) for k, v in param_values(prob, names).items()}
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
        res = core.pomdp(prob, bank, settings, seed, observation)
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


def bank_digest(bank: PosteriorBank) -> str:
    h = hashlib.sha256()
    for arr in (bank.states, bank.probs, bank.defect_ids if bank.defect_ids is not None else np.zeros(0)):
        h.update(np.ascontiguousarray(arr).tobytes())
    if bank.weights is not None or bank.labels != DIAGNOSTIC_LABELS:  # a general bank (the paper's digest kept)
        h.update(repr((bank.labels, bank.state_names)).encode())
        for arr in (bank.weights, bank.label_states):
            if arr is not None:
                h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


def is_parameter(problem: CBMProblem, name: str) -> bool:
    """Whether ``name`` is a sweep parameter of ``problem`` (:func:`check_parameter` without raising)."""
    try:
        check_parameter(problem, str(name))
    except InputError:
        return False
    return True


def sweep_points(
    points: pd.DataFrame,
    problem: CBMProblem | None = None,
    bank: PosteriorBank | None = None,
    store: str | os.PathLike | None = None,
    settings: SweepSettings | None = None,
    *,
    label: str = "grid",
    observation: Any = None,
    workers: int | None = 1,
    scheduler: str | None = None,
    executor: cf.Executor | None = None,
    progress: bool = True,
    extra: dict[str, Any] | None = None,
) -> SweepResult:
    """Evaluate :func:`evaluate_point` at every row of ``points`` (``point_id`` + parameter columns).

    The result frame holds the point columns (all of them, e.g. ``parameter``/``side`` of a tornado)
    joined with the computed rows. See :func:`run_points` for ``store``, ``workers``, ``scheduler``.
    ``observation``: the POMDP's observation model (see :func:`evaluate_point`; part of the fingerprint).
    """

    prob = problem or CBMProblem.paper()
    bnk = bank or default_bank()
    st = settings or SweepSettings()
    names = [c for c in points.columns if c not in ("point_id", "parameter", "side", "value") and is_parameter(prob, c)]
    tasks = []
    for rec in points.to_dict("records"):
        pid = int(rec["point_id"])
        params = {n: float(rec[n]) for n in names}
        args = (prob, bnk, params, st, point_seed(st.seed, pid))
        tasks.append((pid, args if observation is None else (*args, observation)))
    description = {
        "kind": label, "points": points.to_dict("list"), "problem": prob.to_dict(), "settings": st.to_dict(),
        "bank": {"source": bnk.source, "synthetic": bnk.synthetic, "n": bnk.n, "digest": bank_digest(bnk)},
        **({} if observation is None else {"observation": np.asarray(observation.Z).tolist()}),
        **(extra or {}),
    }
    res = run_points(evaluate_point, tasks, store=store, description=description, executor=executor,
                     workers=workers, scheduler=scheduler, progress=progress,
                     desc="sweep" if label == "grid" else label)
    other = [c for c in points.columns if c not in names]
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
        :class:`GridAxis` objects or ``NAME=start:stop:count`` specs over the problem's parameters
        (:func:`check_parameter`: the paper's :data:`PARAMETERS`, or ``C_P.<state>``, ``P[from][to]``, ...).
    options:
        ``workers``, ``scheduler``, ``executor``, ``progress`` (see :func:`run_points`).

    Returns
    -------
    SweepResult
        ``frame``: one row per grid point (:data:`ROW_COLUMNS`), sorted by ``point_id``.
    """
    prob = problem or CBMProblem.paper()
    parsed = [a if isinstance(a, GridAxis) else parse_grid(a) for a in axes]
    for a, spec in zip(parsed, axes, strict=True):
        check_parameter(prob, a.name, spec if isinstance(spec, str) else a.spec)
    points = grid_points(parsed)
    # every constraint on the parameters (a self-loop in [0, 1], costs >= 0, probabilities in [0, 1]) is
    # linear in them, so checking the 2^d corners of the grid refuses an invalid grid before any work
    for corner in itertools.product(*((a.start, a.stop) for a in parsed)):
        apply_params(prob, dict(zip((a.name for a in parsed), corner, strict=True)))
    return sweep_points(points, prob, bank, store, settings, extra={"axes": [a.spec for a in parsed]}, **options)
