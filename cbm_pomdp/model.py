"""The maintenance decision model: a Markov degradation chain with costs (``docs/decision-model.md``).

States
------
Any number ``n >= 2`` of named states in three roles: one **new** state (a new component), any
number of **degraded** states, and one or more **failed** states (absorbing and self-announcing: a
failure is replaced correctively). The transition matrix ``P`` is any row-stochastic ``(n, n)``
matrix in which the failed states are absorbing, every non-failed state has a path to failure (so
every cycle ends) and the new state is not absorbing. Sequential wear, competing modes and a
sudden-failure path from the new state are all allowed.

Internally the states are kept in the **canonical order** new, degraded (in the order given),
failed; :attr:`CBMProblem.states` lists them in that order and :attr:`CBMProblem.transition` is
permuted to match, so index 0 is the new state and indices ``0..m-1`` (``m = n_alive``) are the
non-failed ("alive") states every belief ranges over. Without ``states`` the problem is the paper's
``H, O, I, B, F`` (new ``H``, failed ``F``), already in canonical order.

Costs (currency units) and the timing of one step
-------------------------------------------------
A new component starts in the new state at step 0. In each step ``t = 1, 2, ...``:

1. the state moves by ``P`` from ``s`` to ``s'``;
2. if ``s'`` is failed: corrective replacement ``c_c``, the cycle ends;
3. otherwise the operating cost ``op[s']`` of the step is charged (default 0: lost output in a
   degraded state), an observation arrives and the policy acts (:class:`Action`):
   NONE; PM (``cp[s']``, the cycle ends); IN (``c_i``: the inspection reports a defect with
   probability ``detect[s']``, and a reported defect is replaced in the same step, ``+ cp[s']``, the
   cycle ends; otherwise the component goes on); IN+PM (``c_i + cp[s']``, the cycle ends).

``detect[0]`` is the false-alarm probability of an inspection of a new component, ``detect[k]`` for
a degraded state ``k`` its detection probability; the default (perfect inspection) is 0 and 1.

Objective: the long-run cost per step ``g = ECC / ECL`` (renewal reward, ``discount = None``), or the
expected discounted cost from a new component ``V = E sum_t gamma^(t-1) c_t`` with a per-step discount
``gamma`` in (0, 1) (the costs of step ``t`` weighted by ``gamma^(t-1)``); by the renewal argument
``V = ECC_gamma / (1 - E[gamma^L])``, and ``(1 - gamma) V -> g`` as ``gamma -> 1``.

The TOML layout (``docs/configuration.md``)::

    [model]
    states = ["new", "worn", "severe", "failed"]     # optional; default H, O, I, B, F
    new = "new"                                      # default: the first state
    failed = ["failed"]                              # default: the absorbing states
    transition = [[0.9, 0.1, 0, 0], ...]             # rows and columns in the order of `states`
    [costs]
    inspection = 2.0
    preventive = 15.0                                # or one per non-failed state: {new = 15, severe = 25}
    corrective = 120.0
    operating = {severe = 1.0}                       # optional, per step in a non-failed state
    [inspection]
    detection = {worn = 0.8, severe = 0.95}          # optional; default 1 (perfect)
    false_alarm = 0.02                               # optional; default 0
    [objective]
    kind = "average"                                 # or "discounted" with discount = 0.95
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from cbm_common import InputError

__all__ = [
    "ACTION_NAMES",
    "Action",
    "CBMProblem",
    "CONFIG_SECTIONS",
    "FAULTS",
    "MAX_COST",
    "MAX_EXPECTED_CYCLE",
    "MAX_STATES",
    "OBJECTIVES",
    "STATE_NAMES",
    "State",
    "check_sections",
    "load_toml",
    "number_matrix",
    "readonly",
]

#: Tolerance on row sums of the transition matrix.
ROW_SUM_TOL = 1e-9
#: Largest expected cycle length (steps) of run-to-failure, the longest any policy's cycle can be on
#: average: a chain whose mean time to failure exceeds it (a failure probability near 0, e.g. 1e-300,
#: that passes "> 0") is refused before any evaluation, since a simulated cycle would practically
#: never end. 1e6 steps is about 19,000 years of weekly steps.
MAX_EXPECTED_CYCLE = 1e6
#: Largest cost magnitude: products and sums of costs over a cycle stay far from overflow.
MAX_COST = 1e15
#: Most states of a problem (the exact and belief methods are dense in the state count).
MAX_STATES = 200
#: The objectives: long-run cost per step, or expected discounted cost from a new component.
OBJECTIVES = ("average", "discounted")
#: The sections a cbm-pomdp TOML file may have (each read by the stage that owns it).
CONFIG_SECTIONS = ("model", "costs", "inspection", "objective", "observation", "bearing", "operation", "transfer",
                   "background", "fit", "psa", "diagnosis")


class State(IntEnum):
    """The paper's degradation states; the integer value is the row/column index in ``transition``."""

    H = 0
    O = 1
    I = 2
    B = 3
    F = 4


class Action(IntEnum):
    """Maintenance actions of one step. ``IN_PM`` is dominated under perfect inspection but kept."""

    NONE = 0
    PM = 1
    IN = 2
    IN_PM = 3


#: Plain names of the actions (indexed by :class:`Action`), for tables a technician reads.
ACTION_NAMES: tuple[str, ...] = ("none", "replace", "inspect", "inspect+replace")

STATE_NAMES: tuple[str, ...] = tuple(s.name for s in State)
#: The paper's fault modes, in state order.
FAULTS: tuple[State, ...] = (State.O, State.I, State.B)

_PAPER_TRANSITION = (
    (0.75, 0.10, 0.10, 0.05, 0.00),
    (0.00, 0.80, 0.00, 0.00, 0.20),
    (0.00, 0.00, 0.70, 0.00, 0.30),
    (0.00, 0.00, 0.00, 0.60, 0.40),
    (0.00, 0.00, 0.00, 0.00, 1.00),
)


def _as_float(section: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"{section}.{key}", value, "must be a number (not a string or a boolean)")
    out = float(value)
    if not np.isfinite(out):
        raise InputError(f"{section}.{key}", value, "must be finite")
    return out


def number_matrix(field_name: str, value: Any) -> np.ndarray:
    """A matrix of plain numbers: strings (``"0.75"``) and booleans are refused, not converted."""
    rows = value.tolist() if isinstance(value, np.ndarray) else value
    if not isinstance(rows, (list, tuple)) or not all(isinstance(r, (list, tuple)) for r in rows):
        raise InputError(field_name, value, "must be a matrix (a list of rows of numbers)")
    for i, row in enumerate(rows):
        for j, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
                raise InputError(f"{field_name}[{i}][{j}]", x, "must be a number (not a string or a boolean)")
    try:
        return np.array(rows, dtype=float)
    except ValueError:  # ragged rows
        raise InputError(field_name, value, "rows must have the same length") from None


def _names(field_name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise InputError(field_name, value, "must be a list of names")
    out = []
    for k, v in enumerate(value):
        if not isinstance(v, str) or not v.strip() or v != v.strip():
            raise InputError(f"{field_name}[{k}]", v, "must be a non-empty name without surrounding spaces")
        out.append(v)
    if len(set(out)) != len(out):
        dup = next(v for v in out if out.count(v) > 1)
        raise InputError(field_name, dup, "names must be unique")
    return tuple(out)


def _per_state(field_name: str, value: Any, names: tuple[str, ...], default: float,
               lo: float = 0.0, hi: float = MAX_COST) -> np.ndarray:
    """A number per state: a scalar (every state), a list in state order or a table ``{state = x}``
    (missing states take ``default``). Each value is checked against ``[lo, hi]``."""
    if isinstance(value, dict):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise InputError(f"{field_name}.{unknown[0]}", value[unknown[0]],
                             f"unknown state (states here: {', '.join(names)})")
        out = np.full(len(names), float(default))
        for s, v in value.items():
            x = _as_float(field_name.partition(".")[0], f"{field_name.partition('.')[2]}.{s}", v)
            if not lo <= x <= hi:
                raise InputError(f"{field_name}.{s}", x, f"must lie in [{lo:g}, {hi:g}]")
            out[names.index(s)] = x
        return out
    elif isinstance(value, (list, tuple, np.ndarray)):
        vals = list(np.asarray(value, dtype=object).reshape(-1)) if isinstance(value, np.ndarray) else list(value)
        if len(vals) != len(names):
            raise InputError(field_name, list(value), f"needs {len(names)} values, one per state {', '.join(names)}")
        keys = [f"{field_name}.{s}" for s in names]
    else:
        vals = [value] * len(names)
        keys = [field_name] * len(names)
    out = np.empty(len(names))
    for k, (key, v) in enumerate(zip(keys, vals, strict=True)):
        sec, _, rest = key.partition(".")
        x = _as_float(sec, rest, v)
        if not lo <= x <= hi:
            raise InputError(key, x, f"must lie in [{lo:g}, {hi:g}]")
        out[k] = x
    return out


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous read-only array (the arrays of frozen models and tables)."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class CBMProblem:
    """A validated maintenance problem (module docstring: roles, canonical order, timing, costs).

    Parameters
    ----------
    transition:
        ``(n, n)`` row-stochastic matrix, rows and columns in the order of ``states``.
    c_i, c_c:
        Inspection and corrective replacement costs (>= 0; ``c_c > 0``).
    c_p:
        Preventive replacement cost: a number, or one per non-failed state (a list in the order of
        ``states`` without the failed ones, or a mapping ``{state: cost}`` naming every non-failed
        state). After validation a float when all are equal, else a read-only ``(m,)`` array in
        canonical order; :attr:`cp` is always the array.
    states:
        State names (default the paper's ``H, O, I, B, F``).
    new:
        The new state (default: the first of ``states``).
    failed:
        The failed states (default: ``F`` for the paper's names, else every absorbing state).
    operating:
        Operating cost per step in each non-failed state (a number, a list or a mapping; default 0).
    detection:
        Per non-failed state, the probability that an inspection reports a defect: the false-alarm
        probability for the new state, the detection probability for a degraded one. ``None``:
        perfect inspection (0 and 1). A number applies to every degraded state; a mapping may name
        only some states (missing degraded states 1, the new state 0).
    discount:
        ``None`` for the long-run cost per step, or a per-step discount factor in (0, 1).
    step:
        The length of one step in words (``"1 week"``), for reports; ``""`` when not stated.
    """

    transition: np.ndarray
    c_i: float = 2.0
    c_p: Any = 10.0
    c_c: float = 50.0
    name: str = field(default="custom")
    states: tuple[str, ...] = ()
    new: str = ""
    failed: tuple[str, ...] = ()
    operating: Any = 0.0
    detection: Any = None
    discount: float | None = None
    step: str = ""

    def __post_init__(self) -> None:
        fn = "model.transition"
        P = np.array(self.transition, dtype=float, copy=True)
        if P.ndim != 2 or P.shape[0] != P.shape[1]:
            raise InputError(fn, list(P.shape), "must be a square matrix, one row and column per state")
        paper_names = not self.states
        if paper_names:
            if P.shape != (5, 5):
                raise InputError("model.states", [], f"name the {P.shape[0]} states of this {P.shape[0]}x"
                                 f"{P.shape[0]} chain (only a 5x5 chain defaults to H, O, I, B, F)")
            names = STATE_NAMES
        else:
            names = _names("model.states", list(self.states))
        n = len(names)
        if n < 2:
            raise InputError("model.states", list(names), "needs at least 2 states (a new and a failed one)")
        if n > MAX_STATES:
            raise InputError("model.states", n, f"at most {MAX_STATES} states")
        if P.shape != (n, n):
            raise InputError(fn, list(P.shape), f"must be {n}x{n}, one row and column per state {', '.join(names)}")
        if not np.all(np.isfinite(P)):
            raise InputError(fn, P.tolist(), "entries must be finite")
        for i, row in enumerate(P):
            rname = f"{fn}[{names[i]}]"
            if np.any(row < 0):
                raise InputError(rname, row.tolist(), "entries must be >= 0")
            if abs(row.sum() - 1.0) > ROW_SUM_TOL:
                raise InputError(rname, row.tolist(), f"row must sum to 1, sums to {row.sum():.12g}")
        new = self.new or names[0]
        if new not in names:
            raise InputError("model.new", new, f"unknown state (states: {', '.join(names)})")
        if self.failed:
            failed = _names("model.failed", list(self.failed))
        elif paper_names:
            failed = ("F",)
        else:
            failed = tuple(s for i, s in enumerate(names) if P[i, i] == 1.0 and s != new)
            if not failed:
                raise InputError("model.failed", [], "no failed state given and no state is absorbing")
        for f in failed:
            if f not in names:
                raise InputError("model.failed", f, f"unknown state (states: {', '.join(names)})")
        if new in failed:
            raise InputError("model.new", new, "the new state cannot be a failed state")
        idx = {s: i for i, s in enumerate(names)}
        for f in failed:
            if abs(P[idx[f], idx[f]] - 1.0) > ROW_SUM_TOL:
                raise InputError(f"{fn}[{f}][{f}]", float(P[idx[f], idx[f]]),
                                 "a failed state must be absorbing (1)")
        if P[idx[new], idx[new]] >= 1:
            raise InputError(f"{fn}[{new}][{new}]", float(P[idx[new], idx[new]]),
                             "must be < 1: the new state cannot be absorbing")
        # canonical order: new, degraded (as given), failed (as given)
        order = [idx[new]] + [i for i, s in enumerate(names) if s != new and s not in failed] + [idx[f] for f in failed]
        P = P[np.ix_(order, order)]
        canon = tuple(names[i] for i in order)
        m = n - len(failed)
        # every non-failed state reaches failure: backward reachability from the failed set
        reach = np.zeros(n, dtype=bool)
        reach[m:] = True
        adj = P > 0
        while True:
            more = reach | adj[:, reach].any(axis=1)
            if np.array_equal(more, reach):
                break
            reach = more
        if not reach.all():
            bad = canon[int(np.flatnonzero(~reach)[0])]
            raise InputError(f"{fn}[{bad}]", P[canon.index(bad)].tolist(),
                             "this state has no path to a failed state (every cycle must end)")
        with np.errstate(all="ignore"):  # an overflow to inf is over the limit, refused below
            try:
                # I - Q with the diagonal as the sum of the outflows (exact for a tiny failure probability,
                # where 1 - P[s, s] rounds to 0)
                A = -P[:m, :m].copy()
                off = P[:m].copy()
                off[np.arange(m), np.arange(m)] = 0.0
                np.fill_diagonal(A, off.sum(axis=1))
                life = np.linalg.solve(A, np.ones(m))
                mean_life = float(life[0]) if np.all(np.isfinite(life)) else np.inf
            except np.linalg.LinAlgError:
                mean_life = np.inf
        if not 0 < mean_life <= MAX_EXPECTED_CYCLE:
            raise InputError(fn, P.tolist(), f"the expected time to failure is {mean_life:.3g} steps, more "
                             f"than the limit of {MAX_EXPECTED_CYCLE:.0e} (a failure probability near 0?)")
        object.__setattr__(self, "transition", readonly(P))
        object.__setattr__(self, "states", canon)
        object.__setattr__(self, "given_states", names)  # the user's order (per-state lists follow it)
        object.__setattr__(self, "new", canon[0])
        object.__setattr__(self, "failed", tuple(failed))
        object.__setattr__(self, "_mean_life", mean_life)
        alive = canon[:m]
        for key, label in (("c_i", "inspection"), ("c_c", "corrective")):
            v = _as_float("costs", label, getattr(self, key))
            if v < 0:
                raise InputError(f"costs.{label}", v, "must be >= 0")
            if v > MAX_COST:
                raise InputError(f"costs.{label}", v, f"must be at most {MAX_COST:.0e} (larger costs overflow)")
            object.__setattr__(self, key, v)
        if self.c_c <= 0:
            raise InputError("costs.corrective", self.c_c, "must be > 0")
        given_alive = tuple(s for s in names if s not in failed)  # the order of a user's per-state list
        perm = [given_alive.index(s) for s in alive]

        def per_state(field_name: str, value: Any, default: float, hi: float) -> np.ndarray:
            if isinstance(value, (list, tuple, np.ndarray)) and not isinstance(value, dict):
                v = _per_state(field_name, value, given_alive, default, 0.0, hi)
                return v[perm]
            return _per_state(field_name, value, alive, default, 0.0, hi)

        cp = per_state("costs.preventive", self.c_p, np.nan, MAX_COST)
        if isinstance(self.c_p, dict) and np.any(np.isnan(cp)):
            miss = alive[int(np.flatnonzero(np.isnan(cp))[0])]
            raise InputError(f"costs.preventive.{miss}", None,
                             "missing: give a preventive cost for every non-failed state")
        object.__setattr__(self, "cp", readonly(cp))
        object.__setattr__(self, "c_p", float(cp[0]) if np.all(cp == cp[0]) else self.cp)
        op = per_state("costs.operating", self.operating, 0.0, MAX_COST)
        object.__setattr__(self, "op", readonly(op))
        object.__setattr__(self, "operating", float(op[0]) if np.all(op == op[0]) else self.op)
        det = self.detection
        if det is None:
            d = np.ones(m)
            d[0] = 0.0
        elif isinstance(det, dict):
            d = per_state("inspection.detection", det, np.nan, 1.0)
            d[0] = 0.0 if np.isnan(d[0]) else d[0]
            d[np.isnan(d)] = 1.0
        elif isinstance(det, (list, tuple, np.ndarray)):
            d = per_state("inspection.detection", det, 1.0, 1.0)
        else:
            x = _as_float("inspection", "detection", det)
            if not 0.0 <= x <= 1.0:
                raise InputError("inspection.detection", x, "must lie in [0, 1]")
            d = np.full(m, x)
            d[0] = 0.0
        object.__setattr__(self, "detection", readonly(d))
        object.__setattr__(self, "detect", self.detection)
        if not isinstance(self.step, str):
            raise InputError("model.step", self.step, 'must be a string such as "1 week"')
        if self.discount is not None:
            g = _as_float("objective", "discount", self.discount)
            if not 0.0 < g < 1.0:
                raise InputError("objective.discount", g, "must lie in (0, 1) (for the long-run average, "
                                 "kind = \"average\")")
            object.__setattr__(self, "discount", g)

    # ------------------------------------------------------------------ construction
    @classmethod
    def paper(cls) -> CBMProblem:
        """The paper's case (section 4.2): the embedded default."""
        return cls(np.array(_PAPER_TRANSITION), c_i=2.0, c_p=10.0, c_c=50.0, name="paper")

    @classmethod
    def from_rates(
        cls,
        onset: Any,
        fail: Any,
        c_i: float = 2.0,
        c_p: float = 10.0,
        c_c: float = 50.0,
        name: str = "custom",
    ) -> CBMProblem:
        """The paper's structure (eq. 14) from per-step rates (validated like any problem).

        Parameters
        ----------
        onset:
            ``(3,)`` probabilities H -> O, I, B per step (``p_HH = 1 - sum(onset)``).
        fail:
            ``(3,)`` per-step failure probabilities of O, I, B (``p_OO = 1 - p_OF``, ...).
        """
        onset = np.asarray(onset, dtype=float).reshape(-1)
        fail = np.asarray(fail, dtype=float).reshape(-1)
        if onset.shape != (3,) or fail.shape != (3,):
            raise InputError("model.rates", (onset.tolist(), fail.tolist()), "need 3 onset and 3 failure rates")
        P = np.zeros((5, 5))
        P[State.H, 1:4] = onset
        P[State.H, State.H] = 1.0 - onset.sum()
        for k, f in enumerate(FAULTS):
            P[f, f], P[f, State.F] = 1.0 - fail[k], fail[k]
        P[State.F, State.F] = 1.0
        return cls(P, c_i=c_i, c_p=c_p, c_c=c_c, name=name)

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str = "custom") -> CBMProblem:
        """Build from the ``[model]``, ``[costs]``, ``[inspection]`` and ``[objective]`` tables of a
        config (missing entries: the paper's values; a chain with ``states`` needs its ``transition``)."""
        if not isinstance(data, dict):
            raise InputError("config", data, "must be a table")
        tables = {}
        for sec in ("model", "costs", "inspection", "objective"):
            tbl = data.get(sec, {})
            if not isinstance(tbl, dict):
                raise InputError(sec, tbl, "must be a table")
            tables[sec] = tbl
        allowed = {"model": ("states", "new", "failed", "transition", "step"),
                   "costs": ("inspection", "preventive", "corrective", "operating"),
                   "inspection": ("detection", "false_alarm"),
                   "objective": ("kind", "discount")}
        for sec, keys in allowed.items():
            unknown = sorted(set(tables[sec]) - set(keys))
            if unknown:
                raise InputError(f"{sec}.{unknown[0]}", tables[sec][unknown[0]],
                                 f"unknown key (allowed: {', '.join(keys)})")
        model, costs, insp, obj = (tables[k] for k in ("model", "costs", "inspection", "objective"))
        base = cls.paper()
        if "states" in model and "transition" not in model:
            raise InputError("model.transition", None, "required when [model] names its states")
        arr = number_matrix("model.transition", model.get("transition", base.transition))
        states = _names("model.states", model["states"]) if "states" in model else ()
        new = model.get("new", "")
        if not isinstance(new, str):
            raise InputError("model.new", new, "must be a state name")
        failed = _names("model.failed", model["failed"]) if "failed" in model else ()
        if "step" in model and not isinstance(model["step"], str):
            raise InputError("model.step", model["step"], 'must be a string such as "1 week"')
        detection = insp.get("detection")
        if "false_alarm" in insp:
            fa = _as_float("inspection", "false_alarm", insp["false_alarm"])
            if not 0.0 <= fa <= 1.0:
                raise InputError("inspection.false_alarm", fa, "must lie in [0, 1]")
            new_name = new or (states[0] if states else "H")
            if isinstance(detection, dict):
                if new_name in detection:
                    raise InputError(f"inspection.detection.{new_name}", detection[new_name],
                                     "give the new state's false-alarm probability once, as false_alarm")
                detection = {new_name: fa, **detection}
            elif detection is None:
                detection = {new_name: fa}
            elif isinstance(detection, (list, tuple)):
                raise InputError("inspection.false_alarm", fa, "with a detection list, give the new state's "
                                 "false-alarm probability as its entry of the list")
            else:
                detection = {new_name: fa, **{s: detection for s in (states or STATE_NAMES)
                                             if s != new_name and s not in (failed or ("F",))}}
        kind = obj.get("kind", "average")
        if kind not in OBJECTIVES:
            raise InputError("objective.kind", kind, f"must be one of {', '.join(OBJECTIVES)}")
        discount = None
        if kind == "discounted":
            if "discount" not in obj:
                raise InputError("objective.discount", None, "required for kind = \"discounted\"")
            discount = obj["discount"]
        elif "discount" in obj:
            raise InputError("objective.discount", obj["discount"], "only with kind = \"discounted\"")
        prob = cls(
            arr,
            c_i=_as_float("costs", "inspection", costs.get("inspection", base.c_i)),
            c_p=costs.get("preventive", base.c_p),
            c_c=_as_float("costs", "corrective", costs.get("corrective", base.c_c)),
            name=name, states=states, new=new, failed=failed,
            operating=costs.get("operating", 0.0), detection=detection, discount=discount,
            step=model.get("step", ""),
        )
        return prob

    @classmethod
    def from_toml(cls, path: str | Path) -> CBMProblem:
        """Load the decision sections of a TOML file (see :meth:`from_dict`).

        The other sections (:data:`CONFIG_SECTIONS`) belong to other stages; an unknown section (a typo
        such as ``[cost]``, which would silently leave the defaults in force) is refused.
        """
        data = load_toml(path)
        check_sections(data)
        return cls.from_dict(data, name=Path(path).stem)

    def to_dict(self) -> dict[str, Any]:
        """The decision tables, as read by :meth:`from_dict` (states in canonical order)."""
        alive = self.alive

        def per_state(v: np.ndarray) -> Any:
            return float(v[0]) if np.all(v == v[0]) else {s: float(x) for s, x in zip(alive, v, strict=True)}

        model: dict[str, Any] = {}
        if not self.is_paper_layout:
            model.update(states=list(self.states), new=self.new, failed=list(self.failed))
        model["transition"] = self.transition.tolist()
        if self.step:
            model["step"] = self.step
        costs: dict[str, Any] = {"inspection": self.c_i, "preventive": per_state(self.cp), "corrective": self.c_c}
        if np.any(self.op != 0):
            costs["operating"] = per_state(self.op)
        out: dict[str, Any] = {"model": model, "costs": costs}
        if not self.perfect_inspection:
            out["inspection"] = {"detection": {s: float(x) for s, x in zip(alive[1:], self.detect[1:], strict=True)},
                                 "false_alarm": float(self.detect[0])}
        if self.discount is not None:
            out["objective"] = {"kind": "discounted", "discount": self.discount}
        return out

    def replace(self, **changes: Any) -> CBMProblem:
        """A copy with some fields changed (validated again)."""
        kw = {"transition": self.transition, "c_i": self.c_i, "c_p": self.cp, "c_c": self.c_c, "name": self.name,
              "states": () if self.is_paper_layout else self.states, "new": self.new, "failed": self.failed,
              "operating": self.op, "detection": self.detect, "discount": self.discount, "step": self.step}
        if "states" in changes and "transition" in changes and "failed" not in changes:
            kw["failed"] = ()
            kw["new"] = ""
        kw.update(changes)
        return CBMProblem(**kw)

    # ------------------------------------------------------------------ structure
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_alive(self) -> int:
        """``m``: the non-failed states, indices ``0..m-1`` (0 = new)."""
        return len(self.states) - len(self.failed)

    @property
    def alive(self) -> tuple[str, ...]:
        """Names of the non-failed states, canonical order (new first)."""
        return self.states[: self.n_alive]

    @property
    def degraded(self) -> tuple[str, ...]:
        return self.states[1: self.n_alive]

    @property
    def is_paper_layout(self) -> bool:
        """The paper's states H, O, I, B, F (new H, failed F); any transition matrix."""
        return self.states == STATE_NAMES and self.failed == ("F",)

    def state_index(self, name: str) -> int:
        """Canonical index of a state name."""
        if name not in self.states:
            raise InputError("state", name, f"unknown state (states: {', '.join(self.states)})")
        return self.states.index(name)

    @property
    def Pa(self) -> np.ndarray:
        """``(m, m+1)``: transition rows of the non-failed states; columns the non-failed states and,
        last, failure (all failed states merged: a failure is a failure, whatever its mode)."""
        m = self.n_alive
        out = np.empty((m, m + 1))
        out[:, :m] = self.transition[:m, :m]
        out[:, m] = self.transition[:m, m:].sum(axis=1)
        return out

    @property
    def p_fail(self) -> np.ndarray:
        """``(m,)`` per-step failure probability of each non-failed state."""
        return self.transition[: self.n_alive, self.n_alive:].sum(axis=1)

    @property
    def perfect_inspection(self) -> bool:
        return bool(self.detect[0] == 0.0 and np.all(self.detect[1:] == 1.0))

    @property
    def objective(self) -> str:
        return "average" if self.discount is None else "discounted"

    @property
    def mean_life(self) -> float:
        """Expected steps from a new component to failure (run to failure)."""
        return float(self._mean_life)

    # ------------------------------------------------------------------ the paper's structure
    @property
    def p_hh(self) -> float:
        """Probability that a new component stays new in a step."""
        return float(self.transition[0, 0])

    @property
    def onset(self) -> np.ndarray:
        """``(m-1,)`` probabilities new -> each degraded state per step (H -> O, I, B in the paper)."""
        return self.transition[0, 1: self.n_alive].copy()

    @property
    def fail_prob(self) -> np.ndarray:
        """``(m-1,)`` per-step failure probabilities of the degraded states (O, I, B in the paper)."""
        return self.p_fail[1:].copy()

    def __repr__(self) -> str:
        cp = self.c_p if isinstance(self.c_p, float) else self.cp.tolist()
        extra = "" if self.is_paper_layout else f", states={list(self.states)}"
        return f"CBMProblem(name={self.name!r}{extra}, c_i={self.c_i}, c_p={cp}, c_c={self.c_c})"


def check_sections(data: dict[str, Any]) -> None:
    """Refuse an unknown section of a config (with the nearest known one)."""
    for section in data:
        if section not in CONFIG_SECTIONS:
            near = difflib.get_close_matches(section, CONFIG_SECTIONS, n=1)
            hint = f"; did you mean [{near[0]}]?" if near else ""
            raise InputError(f"config.{section}", section,
                             f"unknown section (known: {', '.join(CONFIG_SECTIONS)}){hint}")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes an :class:`InputError` naming the file."""
    p = Path(path)
    if not p.is_file():
        raise InputError("config", str(p), "file not found")
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError("config", str(p), f"invalid TOML: {exc}") from None
