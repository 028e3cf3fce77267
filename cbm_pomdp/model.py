"""The maintenance decision model: Markov degradation chain plus costs (the paper's section 2, 3.3).

States ``S = {H, O, I, B, F}`` (:class:`State`): healthy, outer-race, inner-race and ball defect,
failed. The transition matrix follows eq. (14) of the paper: H moves to H, O, I or B; each fault
mode stays or moves to F; F is absorbing. Costs are in arbitrary currency units per event:
inspection ``c_i``, preventive replacement ``c_p``, corrective replacement ``c_c``.

The timing of one step (``docs/decision-model.md``): the state moves by P; a failure
announces itself and is replaced correctively (cost ``c_c``, the cycle ends); otherwise a diagnostic
observation arrives and the policy acts (:class:`Action`). The embedded default
(:meth:`CBMProblem.paper`) is the paper's case.

The TOML layout (``docs/configuration.md``)::

    [model]
    transition = [[0.75, 0.10, 0.10, 0.05, 0.0], ...]   # rows and columns H, O, I, B, F
    [costs]
    inspection = 2.0
    preventive = 10.0
    corrective = 50.0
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
    "CONFIG_SECTIONS", "FAULTS", "MAX_COST", "MAX_EXPECTED_CYCLE", "STATE_NAMES", "Action", "CBMProblem", "State",
    "load_toml",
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
#: The sections a cbm-pomdp TOML file may have (each read by the stage that owns it).
CONFIG_SECTIONS = ("model", "costs", "bearing", "operation", "transfer", "background")


class State(IntEnum):
    """Degradation states; the integer value is the row/column index in ``transition``."""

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


STATE_NAMES: tuple[str, ...] = tuple(s.name for s in State)
#: The fault modes, in state order.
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


def _number_matrix(field_name: str, value: Any) -> np.ndarray:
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


@dataclass(frozen=True, eq=False)
class CBMProblem:
    """A validated maintenance problem.

    Parameters
    ----------
    transition:
        ``(5, 5)`` row-stochastic matrix over ``H, O, I, B, F`` with the zero pattern of eq. (14):
        no H->F, no fault->fault, no fault->H, F absorbing, and every fault mode reaches F.
    c_i, c_p, c_c:
        Inspection, preventive and corrective replacement costs (>= 0; ``c_c > 0``).
    """

    transition: np.ndarray
    c_i: float = 2.0
    c_p: float = 10.0
    c_c: float = 50.0
    name: str = field(default="custom")

    def __post_init__(self) -> None:
        P = np.array(self.transition, dtype=float, copy=True)
        field_name = "model.transition"
        if P.shape != (5, 5):
            raise InputError(field_name, list(P.shape), "must be a 5x5 matrix over H, O, I, B, F")
        if not np.all(np.isfinite(P)):
            raise InputError(field_name, P.tolist(), "entries must be finite")
        for i, row in enumerate(P):
            name = f"{field_name}[{STATE_NAMES[i]}]"
            if np.any(row < 0):
                raise InputError(name, row.tolist(), "entries must be >= 0")
            if abs(row.sum() - 1.0) > ROW_SUM_TOL:
                raise InputError(name, row.tolist(), f"row must sum to 1, sums to {row.sum():.12g}")
        H, F = State.H, State.F
        if P[H, F] != 0:
            raise InputError(f"{field_name}[H][F]", float(P[H, F]), "H cannot fail directly (eq. 14)")
        for f in FAULTS:
            for g in (State.H, *FAULTS):
                if g != f and P[f, g] != 0:
                    raise InputError(
                        f"{field_name}[{f.name}][{g.name}]", float(P[f, g]),
                        "must be 0: fault modes only stay or fail (eq. 14)",
                    )
            if P[f, F] <= 0:
                raise InputError(f"{field_name}[{f.name}][F]", float(P[f, F]),
                                 "must be > 0: every fault mode reaches F")
        if P[F, F] != 1:
            raise InputError(f"{field_name}[F][F]", float(P[F, F]), "F must be absorbing")
        if P[H, H] >= 1:
            raise InputError(f"{field_name}[H][H]", float(P[H, H]), "must be < 1: the component must degrade")
        # expected cycle length of run to failure, exactly: 1 / (1 - p_HH) + sum_f P(f | onset) / p_f
        with np.errstate(over="ignore", divide="ignore"):  # an overflow to inf is over the limit, refused below
            onset = P[H, 1:4] / (1.0 - P[H, H])
            mean_life = 1.0 / (1.0 - P[H, H]) + float(onset @ (1.0 / P[1:4, F]))
        if not mean_life <= MAX_EXPECTED_CYCLE:
            raise InputError(field_name, P.tolist(), f"the expected time to failure is {mean_life:.3g} steps, more "
                             f"than the limit of {MAX_EXPECTED_CYCLE:.0e} (a failure probability near 0?)")
        P.setflags(write=False)
        object.__setattr__(self, "transition", P)
        for key, label in (("c_i", "inspection"), ("c_p", "preventive"), ("c_c", "corrective")):
            v = _as_float("costs", label, getattr(self, key))
            if v < 0:
                raise InputError(f"costs.{label}", v, "must be >= 0")
            if v > MAX_COST:
                raise InputError(f"costs.{label}", v, f"must be at most {MAX_COST:.0e} (larger costs overflow)")
            object.__setattr__(self, key, v)
        if self.c_c <= 0:
            raise InputError("costs.corrective", self.c_c, "must be > 0")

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
        """Build the eq.-14 matrix from per-step rates (validated like any problem).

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
        """Build from the ``[model]``/``[costs]`` tables of a config (missing entries: paper values)."""
        base = cls.paper()
        if not isinstance(data, dict):
            raise InputError("config", data, "must be a table")
        model = data.get("model", {})
        costs = data.get("costs", {})
        for sec, tbl in (("model", model), ("costs", costs)):
            if not isinstance(tbl, dict):
                raise InputError(sec, tbl, "must be a table")
        unknown = set(model) - {"transition"}
        if unknown:
            key = sorted(unknown)[0]
            raise InputError(f"model.{key}", model[key], "unknown key (allowed: transition)")
        unknown = set(costs) - {"inspection", "preventive", "corrective"}
        if unknown:
            key = sorted(unknown)[0]
            raise InputError(f"costs.{key}", costs[key], "unknown key (allowed: inspection, preventive, corrective)")
        arr = _number_matrix("model.transition", model.get("transition", base.transition))
        return cls(
            arr,
            c_i=_as_float("costs", "inspection", costs.get("inspection", base.c_i)),
            c_p=_as_float("costs", "preventive", costs.get("preventive", base.c_p)),
            c_c=_as_float("costs", "corrective", costs.get("corrective", base.c_c)),
            name=name,
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> CBMProblem:
        """Load the ``[model]`` and ``[costs]`` sections of a TOML file.

        The other sections (:data:`CONFIG_SECTIONS`) belong to other stages; an unknown section (a typo
        such as ``[cost]``, which would silently leave the defaults in force) is refused.
        """
        data = load_toml(path)
        for section in data:
            if section not in CONFIG_SECTIONS:
                near = difflib.get_close_matches(section, CONFIG_SECTIONS, n=1)
                hint = f"; did you mean [{near[0]}]?" if near else ""
                raise InputError(f"config.{section}", section,
                                 f"unknown section (known: {', '.join(CONFIG_SECTIONS)}){hint}")
        return cls.from_dict({k: data.get(k, {}) for k in ("model", "costs")}, name=Path(path).stem)

    def to_dict(self) -> dict[str, Any]:
        """The ``[model]``/``[costs]`` tables, as read by :meth:`from_dict`."""
        return {
            "model": {"transition": self.transition.tolist()},
            "costs": {"inspection": self.c_i, "preventive": self.c_p, "corrective": self.c_c},
        }

    def replace(self, **changes: Any) -> CBMProblem:
        """A copy with some fields changed (validated again)."""
        kw = {"transition": self.transition, "c_i": self.c_i, "c_p": self.c_p, "c_c": self.c_c, "name": self.name}
        kw.update(changes)
        return CBMProblem(**kw)

    # ------------------------------------------------------------------ derived quantities
    @property
    def p_hh(self) -> float:
        return float(self.transition[State.H, State.H])

    @property
    def onset(self) -> np.ndarray:
        """``(3,)`` probabilities H -> O, I, B per step."""
        return self.transition[State.H, 1:4].copy()

    @property
    def fail_prob(self) -> np.ndarray:
        """``(3,)`` per-step failure probabilities of O, I, B."""
        return self.transition[1:4, State.F].copy()

    def __repr__(self) -> str:
        return f"CBMProblem(name={self.name!r}, c_i={self.c_i}, c_p={self.c_p}, c_c={self.c_c})"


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
