"""Posterior banks: the hand-off from diagnostics to the decision layer.

A posterior bank is a table of diagnostic posteriors with their true state. It is the observation
source of every diagnostics-driven policy: in a simulated step with true state ``s`` the evaluator
draws one row of state ``s`` and shows its posterior to the policy.

File format (CSV or Parquet, chosen by extension; ``docs/formats.md``)

========== ======== ==============================================================
column     type     meaning
========== ======== ==============================================================
state      str      true state, one of ``H``, ``O``, ``I``, ``B``
p_H..p_B   float    posterior over H, O, I, B; each in [0, 1], rows sum to 1 (1e-6)
defect_id  int/str  optional: which physical defect produced the row (fault rows);
                    healthy rows leave it empty. Required for defect-persistent draws.
========== ======== ==============================================================

Other columns (entropy, mutual_info, ...) are kept in :attr:`PosteriorBank.extra` and ignored by
the decision layer.

Sampling modes
--------------
* i.i.d. (default): every step draws a row uniformly among the rows of the current state.
* defect-persistent: a fault episode draws one ``defect_id`` at its onset (uniformly among the
  defects of that fault mode) and then only that defect's rows. Physically a defect keeps its
  position and size, so consecutive observations are correlated; the POMDP assumes they are not.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from cbm_common import InputError, as_generator
from cbm_common.bank_format import (
    UNKNOWN_LABEL,
    check_labels,
    labels_from_columns,
    prob_column,
    read_bank_table,
    required_columns,
    write_bank_table,
)
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_pomdp.model import STATE_NAMES

__all__ = ["BANK_COLUMNS", "PROB_COLUMNS", "PosteriorBank", "default_bank", "synthetic_bank"]

#: The posterior columns the decision layer reads: the paper's four labels (cbm_common.bank_format).
PROB_COLUMNS: tuple[str, ...] = tuple(prob_column(v) for v in DIAGNOSTIC_LABELS)
BANK_COLUMNS: tuple[str, ...] = required_columns(DIAGNOSTIC_LABELS)
#: Tolerance on the row sum of a posterior.
SUM_TOL = 1e-6
_OBS_STATES = STATE_NAMES[:4]


@dataclass(frozen=True, eq=False)
class PosteriorBank:
    """A validated posterior bank.

    Attributes
    ----------
    states:
        ``(N,)`` int array, true state of each row as an index into :attr:`state_names`.
    probs:
        ``(N, n_labels)`` float array, posteriors over :attr:`labels` (rows sum to 1).
    defect_ids:
        ``(N,)`` int array of defect indices (``-1`` for rows without a defect id), or ``None``.
    source:
        Where the bank comes from (a path, ``"synthetic"``, ...); shown in every report.
    synthetic:
        True for banks that do not come from the diagnostics model; reports label them.
    labels:
        The diagnostic labels, in posterior-column order (default the paper's H, O, I, B).
    state_names:
        The states the indices of :attr:`states` refer to. A bank bound to a problem
        (:meth:`for_problem`) uses the problem's non-failed states in canonical order, so index 0 is
        the new state.
    label_states:
        ``(n_labels,)`` the state (index into :attr:`state_names`) each label stands for, or
        ``None`` when not yet mapped. By default a label maps to the state of the same name.
    weights:
        ``(N,)`` row weights (``None``: every row of a state equally likely). Within each state they
        sum to 1; a bank built from a confusion matrix has one one-hot row per (state, label) with
        weight ``Z[state, label]`` (:meth:`from_confusion`).
    """

    states: np.ndarray
    probs: np.ndarray
    defect_ids: np.ndarray | None = None
    source: str = ""
    synthetic: bool = False
    extra: pd.DataFrame | None = field(default=None, repr=False)
    defect_labels: tuple = ()
    labels: tuple[str, ...] = DIAGNOSTIC_LABELS
    state_names: tuple[str, ...] = _OBS_STATES
    label_states: np.ndarray | None = None
    weights: np.ndarray | None = None
    #: Internal: the posteriors come from a validated bank (re-normalising is not idempotent in floating
    #: point, and a bound bank must hold exactly the posteriors it was given).
    _validated: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        labels = check_labels(self.labels, "bank.labels")
        names = tuple(str(v) for v in self.state_names)
        if not names or len(set(names)) != len(names):
            raise InputError("bank.state_names", list(names), "must be distinct names")
        states = np.asarray(self.states)
        probs = np.asarray(self.probs, dtype=float)
        if probs.ndim != 2 or probs.shape[1] != len(labels):
            cols = ", ".join(prob_column(v) for v in labels)
            raise InputError("bank", list(probs.shape), f"posteriors must have {len(labels)} columns {cols}")
        if states.shape != (probs.shape[0],):
            raise InputError("bank.state", states.shape, "must have one state per row")
        if probs.shape[0] == 0:
            raise InputError("bank", 0, "must have at least one row")
        states = states.astype(np.int64)
        if states.min() < 0 or states.max() >= len(names):
            raise InputError("bank.state", int(states.max()), f"state index must be in 0..{len(names) - 1} "
                             f"({', '.join(names)})")
        if not self._validated:
            _check_probs(probs, lambda i: i)
            probs = probs / probs.sum(axis=1, keepdims=True)
        ids = None
        if self.defect_ids is not None:
            ids = np.asarray(self.defect_ids, dtype=np.int64).copy()
            if ids.shape != states.shape:
                raise InputError("bank.defect_id", ids.shape, "must have one entry per row")
            for d in np.unique(ids[ids >= 0]):
                owners = np.unique(states[ids == d])
                if len(owners) > 1:
                    raise InputError(
                        "bank.defect_id", self._label(int(d)),
                        f"one defect must belong to one state, found {[names[o] for o in owners]}",
                    )
            if np.all(ids < 0):
                ids = None
            else:
                ids.setflags(write=False)
        ls = self.label_states
        if ls is None and set(labels) <= set(names):
            ls = np.array([names.index(v) for v in labels])
        if ls is not None:
            ls = np.asarray(ls, dtype=np.int64).reshape(-1)
            if ls.shape != (len(labels),) or ls.min() < 0 or ls.max() >= len(names):
                raise InputError("observation.map", ls.tolist(), f"must give one state of {', '.join(names)} "
                                 f"per label {', '.join(labels)}")
            ls.setflags(write=False)
        w = self.weights
        if w is not None:
            w = np.asarray(w, dtype=float).reshape(-1)
            if w.shape != states.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise InputError("bank.weight", w.shape, "must be one finite weight >= 0 per row")
            tot = np.bincount(states, weights=w, minlength=len(names))
            present = np.bincount(states, minlength=len(names)) > 0
            if np.any(tot[present] <= 0):
                bad = names[int(np.flatnonzero(present & (tot <= 0))[0])]
                raise InputError("bank.weight", bad, "the rows of each state need a positive total weight")
            w = w / np.where(tot > 0, tot, 1.0)[states]
            w.setflags(write=False)
        for arr in (states, probs):
            arr.setflags(write=False)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "probs", probs)
        object.__setattr__(self, "defect_ids", ids)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "state_names", names)
        object.__setattr__(self, "label_states", ls)
        object.__setattr__(self, "weights", w)

    def _label(self, d: int):
        return self.defect_labels[d] if 0 <= d < len(self.defect_labels) else d

    def _with(self, **changes) -> PosteriorBank:
        kw = {k: getattr(self, k) for k in ("states", "probs", "defect_ids", "source", "synthetic", "extra",
                                            "defect_labels", "labels", "state_names", "label_states", "weights")}
        kw.update(changes)
        if "probs" not in changes:
            kw["_validated"] = True
        return PosteriorBank(**kw)

    # ------------------------------------------------------------------ views
    @property
    def n(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_labels(self) -> int:
        return len(self.labels)

    @property
    def has_defects(self) -> bool:
        """Whether defect-persistent sampling is possible (every fault row, i.e. every row of a state
        other than index 0, the new state, has a defect id)."""
        return self.defect_ids is not None and not np.any(self.defect_ids[self.states > 0] < 0)

    @property
    def fault_labels(self) -> np.ndarray:
        """``(n_labels,)`` bool: the label stands for a degraded state (not the new state, index 0)."""
        if self.label_states is None:
            raise InputError("observation.map", list(self.labels),
                             "the labels do not name states: map each label to a state ([observation] map)")
        return self.label_states != 0

    def rows_of(self, state: int) -> np.ndarray:
        """Row indices of true state ``state``."""
        return np.flatnonzero(self.states == int(state))

    def row_weights(self, rows: np.ndarray) -> np.ndarray:
        """Draw probabilities of ``rows`` (all rows of one state): uniform unless the bank has weights."""
        rows = np.asarray(rows)
        if self.weights is None:
            return np.full(len(rows), 1.0 / max(len(rows), 1))
        return self.weights[rows]

    def defects_of(self, state: int) -> np.ndarray:
        """Distinct defect ids of fault state ``state`` (requires defect ids)."""
        self.require_defects()
        return np.unique(self.defect_ids[self.states == int(state)])

    def require_defects(self) -> None:
        if not self.has_defects:
            raise InputError(
                "bank.defect_id", self.source or "bank",
                "defect-persistent mode needs a defect_id on every fault row",
            )

    def argmax(self) -> np.ndarray:
        """``(N,)`` most likely label of each row (eq. 12), ties broken towards the lower index."""
        return np.argmax(self.probs, axis=1)

    def confusion(self, normalize: bool = True) -> np.ndarray:
        """``(n_states, n_labels)`` confusion matrix, rows = true state, columns = argmax label
        (weighted by the row weights; a state without rows gets a zero row)."""
        m = np.zeros((len(self.state_names), self.n_labels))
        w = np.ones(self.n) if self.weights is None else self.weights
        np.add.at(m, (self.states, self.argmax()), w)
        if normalize:
            m = m / np.maximum(m.sum(axis=1, keepdims=True), 1e-300)
        return m

    # ------------------------------------------------------------------ binding to a problem
    def for_problem(self, problem, label_map: dict[str, str] | None = None) -> PosteriorBank:
        """This bank with its states re-indexed to ``problem``'s non-failed states (canonical order)
        and its labels mapped to states.

        ``label_map`` maps each label to a state name; by default a label maps to the state of the
        same name. Refused, naming the field: a row whose state is not a non-failed state of the
        problem; a state the chain can reach from new that has no rows; a label that maps to no
        (non-failed) state; a map entry for a label the bank does not have.
        """
        alive = tuple(problem.alive)
        failed = set(problem.failed)
        remap = np.empty(len(self.state_names), dtype=np.int64)
        present = np.bincount(self.states, minlength=len(self.state_names)) > 0
        for k, s in enumerate(self.state_names):
            if s in alive:
                remap[k] = alive.index(s)
            elif present[k]:
                why = "is a failed state (failures are observed directly, not diagnosed)" if s in failed else \
                    f"is not a state of the config (non-failed states: {', '.join(alive)})"
                raise InputError("bank.state", s, why)
            else:
                remap[k] = 0
        states = remap[self.states]
        has = np.bincount(states, minlength=len(alive)) > 0
        reach = _reachable(problem)
        missing = [alive[k] for k in range(len(alive)) if reach[k] and not has[k]]
        if missing:
            raise InputError("bank.state", missing[0], "the chain can reach this state but the bank has no rows of it")
        if label_map is not None:
            for lab in label_map:
                if lab not in self.labels:
                    raise InputError(f"observation.map.{lab}", label_map[lab],
                                     f"label not in the bank (labels: {', '.join(self.labels)})")
        ls = []
        for lab in self.labels:
            target = (label_map or {}).get(lab, lab if lab in alive else None)
            if target is None and self.label_states is not None and label_map is None:
                old = self.state_names[int(self.label_states[self.labels.index(lab)])]
                target = old if old in alive else None
            if target is None or target not in alive:
                raise InputError(f"observation.map.{lab}", target,
                                 f"label {lab!r} maps to no non-failed state (states: {', '.join(alive)}); "
                                 "map it in [observation] map")
            ls.append(alive.index(target))
        ids = self.defect_ids
        return self._with(states=states, state_names=alive, label_states=np.array(ls, dtype=np.int64),
                          defect_ids=None if ids is None else np.asarray(ids))

    def bind(self, problem) -> PosteriorBank:
        """This bank bound to ``problem`` (:meth:`for_problem` with the default label map), or the bank
        itself when it already is: its states are the problem's non-failed states and its labels mapped."""
        if tuple(self.state_names) == tuple(problem.alive) and self.label_states is not None:
            return self
        return self.for_problem(problem)

    @classmethod
    def from_confusion(cls, Z: np.ndarray, labels: tuple[str, ...], state_names: tuple[str, ...],
                       label_states: np.ndarray, source: str = "confusion matrix") -> PosteriorBank:
        """The bank equivalent of a confusion matrix ``Z[state, label] = P(label | state)``: a hard
        label is a one-hot posterior, drawn with probability ``Z[state, label]``."""
        Z = np.asarray(Z, dtype=float)
        s_idx, l_idx = np.nonzero(Z > 0)
        probs = np.eye(len(labels))[l_idx]
        return cls(s_idx, probs, source=source, labels=tuple(labels), state_names=tuple(state_names),
                   label_states=np.asarray(label_states), weights=Z[s_idx, l_idx])

    @classmethod
    def perfect(cls, state_names: tuple[str, ...], source: str = "true state (oracle)") -> PosteriorBank:
        """The bank of a perfect diagnostic: one one-hot row per state, labels = the states."""
        m = len(state_names)
        ids = np.arange(-1, m - 1)
        return cls(np.arange(m), np.eye(m), ids, source=source, labels=_safe_labels(state_names),
                   state_names=tuple(state_names), label_states=np.arange(m))

    def to_frame(self) -> pd.DataFrame:
        """The bank as a DataFrame in the file layout."""
        df = pd.DataFrame({"state": [self.state_names[s] for s in self.states]})
        for j, lab in enumerate(self.labels):
            df[prob_column(lab)] = self.probs[:, j]
        if self.defect_ids is not None:
            ids = pd.array(
                [pd.NA if d < 0 else self._label(int(d)) for d in self.defect_ids],
                dtype="string" if self.defect_labels else "Int64",
            )
            df["defect_id"] = ids
        if self.weights is not None:
            df["weight"] = self.weights
        if self.extra is not None:
            for c in self.extra.columns:
                if c not in df.columns:
                    df[c] = self.extra[c].to_numpy()
        return df

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_frame(cls, df: pd.DataFrame, source: str = "", synthetic: bool = False) -> PosteriorBank:
        """Validate a DataFrame in the file layout (see the module docstring).

        The labels come from the ``p_<label>`` columns, the states from the ``state`` column. The
        state indices follow the labels that name states, then the other states in order of
        appearance; :meth:`for_problem` re-indexes them to a problem.
        """
        labels = labels_from_columns(df.columns)
        pcols = [prob_column(v) for v in labels]
        if "state" not in df.columns:
            raise InputError("bank.state", source or "bank", "missing column(s) ['state']")
        raw = df["state"].astype("string").str.strip()
        bad = raw.isna() | (raw == "")
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(f"bank.state[row {i}]", df["state"].iloc[i], "must name the true state")
        seen = list(dict.fromkeys(raw.tolist()))
        names = tuple([v for v in labels if v in seen] + [v for v in seen if v not in labels])
        if set(labels) <= set(DIAGNOSTIC_LABELS) and set(seen) <= set(_OBS_STATES):
            names = _OBS_STATES  # the paper's layout keeps its fixed indices
        states = raw.map({s: k for k, s in enumerate(names)}).to_numpy(dtype=np.int64)
        probs = np.empty((len(df), len(labels)))
        for j, c in enumerate(pcols):
            col = pd.to_numeric(df[c], errors="coerce")
            bad_rows = col.isna().to_numpy()
            if bad_rows.any():
                i = int(np.flatnonzero(bad_rows)[0])
                v = df[c].iloc[i]
                raise InputError(f"bank.{c}[row {i}]", v.item() if isinstance(v, np.generic) else v,
                                 "must be a number (no NaN)")
            probs[:, j] = col.to_numpy(dtype=float)
        _check_probs(probs, lambda i: f"row {i}")
        ids, id_labels = None, ()
        if "defect_id" in df.columns:
            rawid = df["defect_id"]
            present = rawid.notna().to_numpy()
            codes, uniques = pd.factorize(rawid.astype("string"), use_na_sentinel=True)
            ids = np.where(present, codes, -1).astype(np.int64)
            id_labels = tuple(str(u) for u in uniques)
        weights = None
        if "weight" in df.columns:
            weights = pd.to_numeric(df["weight"], errors="coerce").to_numpy(dtype=float)
            if np.any(~np.isfinite(weights)):
                i = int(np.flatnonzero(~np.isfinite(weights))[0])
                raise InputError(f"bank.weight[row {i}]", df["weight"].iloc[i], "must be a number >= 0")
        known = {"state", *pcols, "defect_id", "weight"}
        extra_cols = [c for c in df.columns if c not in known]
        extra = df[extra_cols].reset_index(drop=True) if extra_cols else None
        return cls(states, probs, ids, source=source, synthetic=synthetic, extra=extra, defect_labels=id_labels,
                   labels=labels, state_names=names, weights=weights)

    @classmethod
    def read(cls, path: str | Path) -> PosteriorBank:
        """Read a CSV (``.csv``) or Parquet (``.parquet``/``.pq``) bank."""
        p = Path(path)
        df, _version = read_bank_table(p, "bank")
        synthetic = bool("synthetic" in df.columns and df["synthetic"].astype(bool).any())
        return cls.from_frame(df, source=str(p), synthetic=synthetic)

    def write(self, path: str | Path) -> Path:
        """Write atomically as CSV or Parquet (by extension)."""
        p = Path(path)
        df = self.to_frame()
        if self.synthetic and "synthetic" not in df.columns:
            df["synthetic"] = True
        write_bank_table(df, p, "out")
        return p


def _safe_labels(names: tuple[str, ...]) -> tuple[str, ...]:
    """State names usable as labels (letters, digits, _): other characters become ``_``."""
    out = tuple(re.sub(r"[^A-Za-z0-9_]", "_", s) or "s" for s in names)
    if len(set(out)) != len(out) or UNKNOWN_LABEL in out:
        out = tuple(f"s{k}" for k in range(len(names)))
    return out


def _reachable(problem) -> np.ndarray:
    """``(m,)`` bool: non-failed states the chain can reach from the new state."""
    m = problem.n_alive
    adj = problem.transition[:m, :m] > 0
    reach = np.zeros(m, dtype=bool)
    reach[0] = True
    while True:
        more = reach | adj[reach].any(axis=0)
        if np.array_equal(more, reach):
            return reach
        reach = more


def _check_probs(probs: np.ndarray, where) -> None:
    if not np.all(np.isfinite(probs)):
        i = int(np.flatnonzero(~np.all(np.isfinite(probs), axis=1))[0])
        raise InputError(f"bank.p[{where(i)}]", probs[i].tolist(), "posterior must be finite (no NaN)")
    if np.any(probs < -SUM_TOL) or np.any(probs > 1 + SUM_TOL):
        i = int(np.flatnonzero(np.any((probs < -SUM_TOL) | (probs > 1 + SUM_TOL), axis=1))[0])
        raise InputError(f"bank.p[{where(i)}]", probs[i].tolist(), "probabilities must lie in [0, 1]")
    sums = probs.sum(axis=1)
    bad = np.abs(sums - 1.0) > SUM_TOL
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"bank.p[{where(i)}]", probs[i].tolist(), f"row must sum to 1 (sums to {sums[i]:.8g})")


# ---------------------------------------------------------------------- synthetic banks
#: Mean posterior of the *confident* rows of the synthetic bank, rows = true state H, O, I, B.
SYNTHETIC_CONFUSION = np.array(
    [
        [0.80, 0.12, 0.04, 0.04],
        [0.25, 0.65, 0.05, 0.05],
        [0.03, 0.03, 0.78, 0.16],
        [0.03, 0.03, 0.16, 0.78],
    ]
)
#: Share of *unsure* rows per true state H, O, I, B (before the per-defect spread).
SYNTHETIC_UNSURE = np.array([0.88, 0.75, 0.40, 0.40])
#: Mean posterior of the unsure rows: ambiguous between H and O (rows H, O) or I and B (rows I, B),
#: with a maximum near 0.34, below the thresholds eta = 0.4 of the paper's CBR1/CBR2.
UNSURE_MEAN = np.array(
    [
        [0.34, 0.34, 0.16, 0.16],
        [0.34, 0.34, 0.16, 0.16],
        [0.16, 0.16, 0.34, 0.34],
        [0.16, 0.16, 0.34, 0.34],
    ]
)
UNSURE_CONCENTRATION = 300.0


def synthetic_bank(
    confusion: np.ndarray = SYNTHETIC_CONFUSION,
    n_defects: int = 15,
    rows_per_defect: int = 20,
    n_healthy: int = 300,
    concentration: float = 8.0,
    defect_spread: float = 0.5,
    seed: int | np.random.Generator | None = 0,
    unsure: np.ndarray | None = SYNTHETIC_UNSURE,
) -> PosteriorBank:
    """A synthetic bank resembling the paper's diagnostics (Fig. 6 and 7); labelled ``synthetic=True``.

    Each row is either *confident* (a Dirichlet draw of precision ``concentration`` around its
    defect's centre; the centres scatter around ``confusion``) or, with probability ``unsure[s]``,
    *unsure*: a tight draw around :data:`UNSURE_MEAN` (posterior split between H and O, or between I
    and B, with maximum about 0.34). Each fault defect also gets its own unsure share (a Beta draw
    around ``unsure[s]`` with spread ``defect_spread``), so that a defect's rows are correlated as in
    the simulator: an outer-race defect outside the load zone keeps looking healthy. ``unsure=None``
    gives the pure Dirichlet bank whose mean posterior per state is ``confusion``.

    With the defaults (seed 0) the argmax is right for 56 % of the H rows (the rest read as O: the
    (H, O) ambiguity of Fig. 7), for 60 % of the O rows (40 % read as H) and for 68 % and 79 % of the
    I and B rows (the rest read as B and I), which puts the paper's policies in its order: CBR0
    costs more than TBR, CBR1(0.4) and CBR2(0.4) less than TBI. The H accuracy is lower than the
    paper's Fig. 6 suggests; it has to be, for CBR0 to lose against TBR as in the paper's Table 3
    (``docs/formats.md``).

    Parameters
    ----------
    confusion:
        ``(4, 4)`` row-stochastic matrix with positive entries, rows = true state H, O, I, B; mean of
        the confident rows.
    n_defects, rows_per_defect:
        Defects per fault mode and rows per defect.
    n_healthy:
        Rows of state H (no defect id).
    unsure:
        ``(4,)`` shares of unsure rows in [0, 1), or ``None``.
    """
    conf = np.asarray(confusion, dtype=float)
    if conf.shape != (4, 4) or np.any(conf <= 0) or np.any(np.abs(conf.sum(axis=1) - 1) > 1e-9):
        raise InputError("confusion", conf.tolist(), "must be a 4x4 row-stochastic matrix with positive entries")
    for name, v in (("n_defects", n_defects), ("rows_per_defect", rows_per_defect), ("n_healthy", n_healthy)):
        if int(v) < 1:
            raise InputError(name, v, "must be >= 1")
    u_share = np.zeros(4) if unsure is None else np.asarray(unsure, dtype=float)
    if u_share.shape != (4,) or np.any(u_share < 0) or np.any(u_share >= 1):
        raise InputError("unsure", u_share.tolist(), "must be 4 shares in [0, 1)")
    rng = as_generator(seed)

    def rows(centre: np.ndarray, share: float, s: int, n: int) -> np.ndarray:
        out = rng.dirichlet(centre * concentration, size=n)
        if share > 0:
            mask = rng.random(n) < share
            out[mask] = rng.dirichlet(UNSURE_MEAN[s] * UNSURE_CONCENTRATION, size=int(mask.sum()))
        return out

    states, probs, ids = [], [], []
    probs.append(rows(conf[0], u_share[0], 0, n_healthy))
    states.append(np.zeros(n_healthy, dtype=np.int64))
    ids.append(np.full(n_healthy, -1))
    did = 0
    for s in (1, 2, 3):
        for _ in range(n_defects):
            share = u_share[s]
            if defect_spread > 0:
                centre = rng.dirichlet(conf[s] / defect_spread * 4.0)
                centre = 0.5 * centre + 0.5 * conf[s] if defect_spread < 1 else centre
                if 0 < share:
                    k = 2.0 / defect_spread
                    share = rng.beta(share * k, (1 - share) * k)
            else:
                centre = conf[s]
            centre = np.clip(centre, 1e-3, None)
            centre /= centre.sum()
            probs.append(rows(centre, share, s, rows_per_defect))
            states.append(np.full(rows_per_defect, s, dtype=np.int64))
            ids.append(np.full(rows_per_defect, did))
            did += 1
    p = np.clip(np.vstack(probs), 1e-12, None)
    p /= p.sum(axis=1, keepdims=True)
    return PosteriorBank(
        np.concatenate(states), p, np.concatenate(ids), source="synthetic", synthetic=True
    )


@functools.lru_cache(maxsize=1)
def default_bank() -> PosteriorBank:
    """The embedded default bank (built once per process; banks are immutable).

    ``cbm_pomdp/data/default_bank.parquet`` when it exists (written from the diagnostics model by
    ``cbm diagnose``; see ``docs/``), otherwise the synthetic bank of :func:`synthetic_bank` with
    seed 0, labelled synthetic.
    """
    ref = resources.files("cbm_pomdp") / "data" / "default_bank.parquet"
    if ref.is_file():
        with resources.as_file(ref) as path:
            bank = PosteriorBank.read(path)
        return bank._with(source="embedded default bank (diagnostics)")
    return synthetic_bank(seed=0)
