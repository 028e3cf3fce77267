"""The observation model of the CBM POMDP: diagnostic posteriors -> finite symbols -> P(o | s).

The POMDP does not see the continuous posterior ``p`` of a step (over the bank's ``n_labels``
diagnostic labels); it sees a symbol ``o = encode(p)`` from a finite alphabet, and its observation
matrix ``Z[s, o] = P(o | s)`` over the ``m`` non-failed states ``s`` (canonical order, new first; H, O,
I, B in the paper) is estimated from a posterior bank or given directly (a vendor's confusion matrix
over hard labels is the ``"argmax"`` model with ``Z`` given). Failure is observed directly (the
belief filter handles it, not ``Z``). Observations are independent given the state (the POMDP
assumption; the simulator's defects are persistent, see :mod:`cbm_pomdp.observe.bank`).

Encoders (``kind``)
-------------------
``"bins"`` (default)
    ``o = argmax(p) * n_bins + j`` (``argmax`` over the labels) with ``j`` = the number of bin edges strictly below
    ``max(p)``, i.e. bin ``j`` is the interval ``(edges[j-1], edges[j]]``. The default edges
    :data:`ETA_GRID` are every threshold that the threshold policies' optimiser uses, so that
    ``max p > eta`` (CBR1) is a union of symbols and every CBR0/CBR1/CBR2 policy with ``eta`` in
    the grid is a policy of the POMDP. (``max p < eta`` of CBR2 differs from "``j`` below eta's bin"
    only when ``max p == eta`` exactly, a null event for continuous posteriors.)
``"argmax"``
    ``o = argmax(p)``: ``Z`` is the row-normalised confusion matrix (states x labels).
``"kmeans"``
    ``o`` = the nearest code of a k-means codebook of the bank's posteriors (Euclidean, seeded
    :func:`scipy.cluster.vq.kmeans2` with k-means++ initialisation).

Argmax ties go to the lower index (towards H), as in :meth:`PosteriorBank.argmax`.

Smoothing
---------
``Z[s, o] = (n[s, o] + alpha) / (n[s] + alpha * n_obs)`` with the bank's counts ``n`` (additive,
Lidstone). The default ``alpha = 1e-3`` keeps every symbol possible in every state (an unseen symbol
in new data must not produce an impossible belief) while moving the model so little that its optimum
stays within the solver's 0.1 % gap of the bank's own i.i.d. law, which is what the Monte Carlo
evaluation draws from (on the default bank, gap 1e-3: bounds [3.2807, 3.2831] with ``alpha = 1e-3``,
[3.2807, 3.2821] with ``alpha = 0``, [3.290, 3.292] with ``alpha = 0.01``, [3.578, 3.580] with
``alpha = 0.5``, while the policies' Monte Carlo costs on the bank are 3.281, 3.281, 3.281 and 3.398).
Smoothing makes the model *less* informative than the bank, so its optimum is pessimistic for i.i.d.
draws from that bank. ``alpha = 0`` gives exactly the bank's i.i.d. observation law.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.cluster.vq import kmeans2, vq

from cbm_common import InputError, as_generator
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_pomdp.observe.bank import PosteriorBank

__all__ = ["DEFAULT_SMOOTHING", "ENCODER_KINDS", "ETA_GRID", "ROW_TOL", "ObservationModel", "check_stochastic_rows",
           "encode_bins"]

#: Posterior thresholds used by the threshold policies' optimiser and the default bin edges.
ETA_GRID: tuple[float, ...] = tuple(float(x) for x in np.round(np.arange(0.30, 0.951, 0.05), 2)) + (0.99,)
#: Default additive smoothing (pseudo-count per cell of ``Z``).
DEFAULT_SMOOTHING = 1e-3
ENCODER_KINDS = ("bins", "argmax", "kmeans")
#: Tolerance on the row sums of an observation (or confusion) matrix.
ROW_TOL = 1e-6


def check_stochastic_rows(Z: Any, field: str = "observation.Z", rows: Any = None) -> np.ndarray:
    """``Z`` as a float matrix after checking that each row is a probability distribution.

    The one check of every observation matrix, a config's confusion matrix included, so that every
    command refuses the same matrix with the same line: entries finite (``field: entries must be
    finite``, NaN and inf included), then >= 0, then each row summing to 1 within :data:`ROW_TOL`.
    ``rows`` names the rows in messages (the states; default their indices): ``field[B]: ...``.
    """
    Z = np.array(Z, dtype=float)
    if Z.ndim != 2 or Z.shape[0] < 1 or Z.shape[1] < 1:
        raise InputError(field, list(Z.shape), "must be an (m, n_obs) matrix, one row per non-failed state")
    names = [str(k) for k in range(Z.shape[0])] if rows is None else [str(r) for r in rows]
    bad = np.flatnonzero(~np.all(np.isfinite(Z), axis=1))
    if len(bad):
        raise InputError(field, Z[bad[0]].tolist(), f"entries must be finite (row {names[bad[0]]})")
    neg = np.flatnonzero(np.any(Z < 0, axis=1))
    if len(neg):
        raise InputError(f"{field}[{names[neg[0]]}]", Z[neg[0]].tolist(), "entries must be >= 0")
    sums = Z.sum(axis=1)
    off = np.flatnonzero(np.abs(sums - 1.0) > ROW_TOL)
    if len(off):
        k = off[0]
        raise InputError(f"{field}[{names[k]}]", Z[k].tolist(), f"row must sum to 1, sums to {sums[k]:.8g}")
    return Z


def encode_bins(probs: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(N,)`` symbols ``argmax * (len(edges) + 1) + #(edges < max p)`` of ``(N, n_labels)`` posteriors."""
    probs = np.atleast_2d(np.asarray(probs, dtype=float))
    s_hat = np.argmax(probs, axis=1)
    m = probs[np.arange(len(probs)), s_hat]
    j = np.searchsorted(np.asarray(edges, dtype=float), m, side="left")
    return (s_hat * (len(edges) + 1) + j).astype(np.int64)


@dataclass(frozen=True, eq=False)
class ObservationModel:
    """A finite observation model ``Z[s, o] = P(o | s)`` and the encoder that produced it.

    Attributes
    ----------
    Z:
        ``(m, n_obs)`` row-stochastic matrix, rows the non-failed states (canonical order).
    kind:
        Encoder kind (``"bins"``, ``"argmax"``, ``"kmeans"``) or ``"matrix"`` for a model given
        directly (no encoder; :meth:`encode` then raises).
    edges:
        ``(n_edges,)`` increasing bin edges (``"bins"`` only).
    codebook:
        ``(k, n_labels)`` k-means codes (``"kmeans"`` only).
    smoothing:
        Additive pseudo-count used for ``Z`` (``nan`` for ``"matrix"``).
    labels:
        One display label per symbol, e.g. ``"O|(0.6,0.65]"``.
    label_names:
        The diagnostic labels the encoder reads (the posterior columns; default H, O, I, B).
    """

    Z: np.ndarray
    kind: str = "matrix"
    edges: np.ndarray | None = None
    codebook: np.ndarray | None = None
    smoothing: float = float("nan")
    labels: tuple[str, ...] = field(default=())
    source: str = ""
    label_names: tuple[str, ...] = DIAGNOSTIC_LABELS

    def __post_init__(self) -> None:
        Z = check_stochastic_rows(self.Z, "observation.Z")
        sums = Z.sum(axis=1)
        nl = len(self.label_names)
        object.__setattr__(self, "label_names", tuple(self.label_names))
        Z = Z / sums[:, None]
        Z.setflags(write=False)
        object.__setattr__(self, "Z", Z)
        if self.kind not in (*ENCODER_KINDS, "matrix"):
            raise InputError("observation.kind", self.kind, f"unknown encoder (allowed: {', '.join(ENCODER_KINDS)})")
        if self.kind == "bins":
            e = np.array(self.edges, dtype=float)
            if e.ndim != 1 or np.any(np.diff(e) <= 0) or np.any((e <= 0) | (e >= 1)):
                raise InputError("observation.edges", e.tolist(), "must be strictly increasing values in (0, 1)")
            if Z.shape[1] != nl * (len(e) + 1):
                raise InputError("observation.Z", Z.shape, f"bins need {nl * (len(e) + 1)} symbols")
            e.setflags(write=False)
            object.__setattr__(self, "edges", e)
        if self.kind == "argmax" and Z.shape[1] != nl:
            raise InputError("observation.Z", Z.shape, f"argmax needs {nl} symbols, one per label")
        if self.kind == "kmeans":
            c = np.array(self.codebook, dtype=float)
            if c.ndim != 2 or c.shape != (Z.shape[1], nl):
                raise InputError("observation.codebook", c.shape, f"must be ({Z.shape[1]}, {nl})")
            c.setflags(write=False)
            object.__setattr__(self, "codebook", c)
        if not self.labels:
            object.__setattr__(self, "labels", self._default_labels())

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_bank(
        cls,
        bank: PosteriorBank,
        kind: str = "bins",
        edges: Any = ETA_GRID,
        smoothing: float = DEFAULT_SMOOTHING,
        n_codes: int = 16,
        seed: int | np.random.Generator | None = 0,
    ) -> ObservationModel:
        """Estimate ``Z`` from a bank with the given encoder and additive ``smoothing``.

        The rows of ``Z`` are the bank's :attr:`~PosteriorBank.state_names` (bind the bank to a
        problem first, :meth:`PosteriorBank.for_problem`); a state without rows gets the uniform
        row (it cannot occur). Weighted banks count each row with its weight."""
        if kind not in ENCODER_KINDS:
            raise InputError("observation.kind", kind, f"unknown encoder (allowed: {', '.join(ENCODER_KINDS)})")
        a = float(smoothing)
        if not np.isfinite(a) or a < 0:
            raise InputError("observation.smoothing", smoothing, "must be a finite number >= 0")
        codebook = None
        e = None
        m, nl = len(bank.state_names), bank.n_labels
        if kind == "bins":
            e = np.array(sorted(set(float(x) for x in edges)), dtype=float)
            n_obs = nl * (len(e) + 1)
        elif kind == "argmax":
            n_obs = nl
        else:
            k = int(n_codes)
            if k < 2 or k > bank.n:
                raise InputError("observation.n_codes", n_codes, f"must be in 2..{bank.n}")
            rng = as_generator(seed)
            codebook, _ = kmeans2(bank.probs, k, minit="++", seed=rng)
            n_obs = k
        model = cls(np.full((m, n_obs), 1.0 / n_obs), kind=kind, edges=e, codebook=codebook,
                    label_names=bank.labels)
        sym = model.encode(bank.probs)
        counts = np.zeros((m, n_obs))
        if bank.weights is None:
            np.add.at(counts, (bank.states, sym), 1.0)
        else:  # weights sum to 1 per state: scale to the state's row count, so smoothing means the same
            n_s = np.bincount(bank.states, minlength=m)
            np.add.at(counts, (bank.states, sym), bank.weights * n_s[bank.states])
        Z = counts + a
        empty = Z.sum(axis=1) <= 0
        Z[empty] = 1.0
        Z = Z / Z.sum(axis=1, keepdims=True)
        return cls(Z, kind=kind, edges=e, codebook=codebook, smoothing=a, source=bank.source, label_names=bank.labels)

    @classmethod
    def perfect(cls, m: int = 4, label_names: tuple[str, ...] | None = None) -> ObservationModel:
        """The state is observed (``Z = I``); with the argmax encoder a one-hot posterior maps to its state."""
        names = tuple(label_names) if label_names is not None else (DIAGNOSTIC_LABELS if m == 4 else
                                                                      tuple(f"s{k}" for k in range(m)))
        return cls(np.eye(m), kind="argmax", smoothing=0.0, source="perfect", label_names=names)

    @classmethod
    def uninformative(cls, m: int = 4) -> ObservationModel:
        """A single symbol in every state: only the age (and failures) inform the belief."""
        return cls(np.ones((m, 1)), kind="matrix", smoothing=0.0, source="uninformative")

    @classmethod
    def confusion(cls, Z: Any, label_names: tuple[str, ...], source: str = "confusion matrix") -> ObservationModel:
        """A vendor's confusion matrix ``Z[state, label] = P(label | state)`` over hard labels
        (rows the non-failed states in canonical order): the argmax model, with ``Z`` given."""
        return cls(np.asarray(Z, dtype=float), kind="argmax", smoothing=0.0, source=source,
                   label_names=tuple(label_names))

    @property
    def n_states(self) -> int:
        """``m``: the rows of ``Z`` (the non-failed states)."""
        return int(self.Z.shape[0])

    # ------------------------------------------------------------------ use
    @property
    def n_obs(self) -> int:
        return int(self.Z.shape[1])

    @property
    def n_bins(self) -> int:
        """Bins per argmax state (``"bins"`` only)."""
        return len(self.edges) + 1 if self.edges is not None else 1

    def encode(self, probs: np.ndarray) -> np.ndarray:
        """``(N,)`` int symbols of ``(N, n_labels)`` posteriors (one posterior gives a ``(1,)`` array)."""
        p = np.atleast_2d(np.asarray(probs, dtype=float))
        if self.kind != "matrix" and p.shape[1] != len(self.label_names):
            raise InputError("observation", list(p.shape), f"posteriors must have {len(self.label_names)} columns "
                             f"({', '.join(self.label_names)})")
        if self.kind == "bins":
            return encode_bins(p, self.edges)
        if self.kind == "argmax":
            return np.argmax(p, axis=1).astype(np.int64)
        if self.kind == "kmeans":
            return vq(p, self.codebook)[0].astype(np.int64)
        if self.n_obs == 1:
            return np.zeros(len(p), dtype=np.int64)
        raise InputError("observation.kind", self.kind, "a matrix-only model has no encoder")

    def _default_labels(self) -> tuple[str, ...]:
        if self.kind == "bins":
            lo = np.concatenate([[0.0], self.edges])
            hi = np.concatenate([self.edges, [1.0]])
            return tuple(
                f"{lab}|({lo[j]:g},{hi[j]:g}]" for lab in self.label_names for j in range(len(lo))
            )
        if self.kind == "argmax":
            return self.label_names
        return tuple(f"o{k}" for k in range(self.n_obs))

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (read back by :meth:`from_dict`)."""
        return {
            "kind": self.kind,
            "Z": self.Z.tolist(),
            "edges": None if self.edges is None else self.edges.tolist(),
            "codebook": None if self.codebook is None else self.codebook.tolist(),
            "smoothing": None if not np.isfinite(self.smoothing) else self.smoothing,
            "source": self.source,
            "label_names": list(self.label_names),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObservationModel:
        if not isinstance(d, dict) or "Z" not in d:
            raise InputError("observation", type(d).__name__, "must be a table with Z")
        sm = d.get("smoothing")
        return cls(
            np.asarray(d["Z"], dtype=float), kind=str(d.get("kind", "matrix")),
            edges=None if d.get("edges") is None else np.asarray(d["edges"], dtype=float),
            codebook=None if d.get("codebook") is None else np.asarray(d["codebook"], dtype=float),
            smoothing=float("nan") if sm is None else float(sm), source=str(d.get("source", "")),
            label_names=tuple(d.get("label_names", DIAGNOSTIC_LABELS)),
        )

    def __repr__(self) -> str:
        return f"ObservationModel(kind={self.kind!r}, n_obs={self.n_obs}, smoothing={self.smoothing})"
