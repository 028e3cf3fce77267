"""A finite POMDP as arrays: the model object that the .pomdp reader builds and the solvers take.

Conventions (those of Cassandra's format and pomdp-solve)
---------------------------------------------------------
* ``T[a, s, s']`` = P(s' | s, a), shape ``(A, S, S)``; every row ``T[a, s, :]`` sums to 1.
* ``Z[a, s', o]`` = P(o | s', a), the observation made *after* the move to ``s'``, shape ``(A, S, O)``.
* ``R[a, s]`` is the expected immediate value of taking ``a`` in ``s``, already folded over ``s'`` and
  ``o`` (``R(s, a) = sum_{s', o} T Z R(s, a, s', o)``), shape ``(A, S)``, in the **file's own sense**:
  a reward to maximise when ``values == "reward"``, a cost to minimise when ``values == "cost"``.
* ``discount`` in [0, 1]; ``start`` the initial belief, shape ``(S,)``.

Solvers work in one sense only (reward maximisation): :attr:`FinitePOMDP.sign` is +1 for reward files
and -1 for cost files, :meth:`FinitePOMDP.rewards` gives ``sign * R`` and :meth:`FinitePOMDP.to_file_sense`
maps a value computed on ``sign * R`` back (it multiplies by ``sign``; a lower bound on the reward is an
upper bound on the cost, so bounds swap: see :meth:`FinitePOMDP.bounds_to_file_sense`).

The belief filter: after action ``a`` and observation ``o``,
``b'(s') = Z[a, s', o] * sum_s b(s) T[a, s, s'] / P(o | b, a)`` with
``P(o | b, a) = sum_{s'} Z[a, s', o] sum_s b(s) T[a, s, s']``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cbm_common import InputError, as_generator

__all__ = ["ROW_TOL", "FinitePOMDP", "MDPArrays"]

#: Tolerance on the row sums of T, Z and on the start belief (the reader renormalises first).
ROW_TOL = 1e-6


class MDPArrays(NamedTuple):
    """The fully observed view of a :class:`FinitePOMDP`: ``T (A,S,S)``, ``R (A,S)`` in the file's sense."""

    T: np.ndarray
    R: np.ndarray
    discount: float
    values: str


def _frozen(x: np.ndarray) -> np.ndarray:
    x = np.array(x, dtype=np.float64, copy=True)
    x.setflags(write=False)
    return x


def _names(given, n: int, field: str) -> tuple[str, ...]:
    if given is None or len(given) == 0:
        return tuple(str(i) for i in range(n))
    names = tuple(str(v) for v in given)
    if len(names) != n:
        raise InputError(field, len(names), f"needs {n} names, one per index")
    if len(set(names)) != n:
        dup = next(v for v in names if names.count(v) > 1)
        raise InputError(field, dup, "names must be unique")
    return names


@dataclass(frozen=True, eq=False)
class FinitePOMDP:
    """A validated finite POMDP (frozen; arrays are read-only float64 copies).

    Parameters
    ----------
    T : array (A, S, S)
        ``T[a, s, s']`` = P(s' | s, a); rows sum to 1 within :data:`ROW_TOL`.
    Z : array (A, S, O)
        ``Z[a, s', o]`` = P(o | s', a); rows sum to 1 within :data:`ROW_TOL`.
    R : array (A, S)
        Expected immediate reward (or cost, see ``values``) of action ``a`` in state ``s``.
    discount : float
        Discount factor in [0, 1].
    start : array (S,), optional
        Initial belief (default uniform); sums to 1 within :data:`ROW_TOL`.
    states, actions, observations : sequence of str, optional
        Names (default ``"0", "1", ...``); used in messages and by the writer.
    values : {"reward", "cost"}
        Sense of ``R``: rewards are maximised, costs minimised.
    """

    T: np.ndarray
    Z: np.ndarray
    R: np.ndarray
    discount: float
    start: np.ndarray | None = None
    states: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()
    observations: tuple[str, ...] = ()
    values: str = "reward"

    def __post_init__(self) -> None:
        T = np.asarray(self.T, dtype=np.float64)
        Z = np.asarray(self.Z, dtype=np.float64)
        R = np.asarray(self.R, dtype=np.float64)
        if T.ndim != 3 or T.shape[1] != T.shape[2] or T.shape[0] < 1 or T.shape[1] < 1:
            raise InputError("T", T.shape, "must have shape (A, S, S) with A, S >= 1")
        A, S = T.shape[0], T.shape[1]
        if Z.ndim != 3 or Z.shape[:2] != (A, S) or Z.shape[2] < 1:
            raise InputError("Z", Z.shape, f"must have shape (A, S, O) = ({A}, {S}, O) with O >= 1")
        if R.shape != (A, S):
            raise InputError("R", R.shape, f"must have shape (A, S) = ({A}, {S})")
        start = np.full(S, 1.0 / S) if self.start is None else np.asarray(self.start, dtype=np.float64)
        if start.shape != (S,):
            raise InputError("start", start.shape, f"must have shape (S,) = ({S},)")
        if self.values not in ("reward", "cost"):
            raise InputError("values", self.values, "must be 'reward' or 'cost'")
        d = float(self.discount)
        if not (0.0 <= d <= 1.0):
            raise InputError("discount", self.discount, "must lie in [0, 1]")
        if not np.all(np.isfinite(R)):
            raise InputError("R", "non-finite", "must be finite")
        set_ = object.__setattr__
        set_(self, "states", _names(self.states, S, "states"))
        set_(self, "actions", _names(self.actions, A, "actions"))
        set_(self, "observations", _names(self.observations, Z.shape[2], "observations"))
        self._check_stochastic(T, "T", "s", self.states)
        self._check_stochastic(Z, "Z", "s'", self.states)
        if not np.all(np.isfinite(start)) or start.min() < 0 or abs(start.sum() - 1.0) > ROW_TOL:
            raise InputError("start", float(start.sum()), "must be a probability vector (entries >= 0, sum 1)")
        set_(self, "T", _frozen(T))
        set_(self, "Z", _frozen(Z))
        set_(self, "R", _frozen(R))
        set_(self, "start", _frozen(start))
        set_(self, "discount", d)

    def _check_stochastic(self, X: np.ndarray, name: str, row: str, row_names) -> None:
        if not np.all(np.isfinite(X)) or X.min() < 0:
            a, s, _ = np.argwhere(~(X >= 0))[0]
            raise InputError(f"{name}[a={self.actions[a]}][{row}={row_names[s]}]", X[a, s].tolist(),
                             "entries must be probabilities >= 0")
        sums = X.sum(axis=2)
        bad = np.argwhere(np.abs(sums - 1.0) > ROW_TOL)
        if bad.size:
            a, s = bad[0]
            raise InputError(f"{name}[a={self.actions[a]}][{row}={row_names[s]}]", float(sums[a, s]),
                             f"row sums to {sums[a, s]:.9g}, expected 1 (tolerance {ROW_TOL:g})")

    # ------------------------------------------------------------------ sizes and senses
    @property
    def n_states(self) -> int:
        return self.T.shape[1]

    @property
    def n_actions(self) -> int:
        return self.T.shape[0]

    @property
    def n_obs(self) -> int:
        return self.Z.shape[2]

    @property
    def sign(self) -> float:
        """+1.0 for a reward file, -1.0 for a cost file (solvers maximise ``sign * R``)."""
        return 1.0 if self.values == "reward" else -1.0

    def rewards(self) -> np.ndarray:
        """``sign * R``, shape (A, S): the reward that solvers maximise."""
        return self.sign * self.R

    def to_file_sense(self, value):
        """Map a value of the maximisation problem (on ``sign * R``) to the file's sense."""
        return self.sign * value

    def bounds_to_file_sense(self, lower: float, upper: float) -> tuple[float, float]:
        """Map (lower, upper) bounds of the maximisation problem to (lower, upper) in the file's sense."""
        if self.sign > 0:
            return float(lower), float(upper)
        return float(-upper), float(-lower)

    def mdp(self) -> MDPArrays:
        """The fully observed MDP ``(T (A,S,S), R (A,S), discount, values)``; R in the file's sense."""
        return MDPArrays(self.T, self.R, self.discount, self.values)

    # ------------------------------------------------------------------ belief filter
    def predict(self, b: np.ndarray, a: int) -> np.ndarray:
        """Predicted state distribution ``b @ T[a]``; ``b`` has shape (..., S)."""
        return np.asarray(b, dtype=np.float64) @ self.T[a]

    def obs_probs(self, b: np.ndarray, a: int) -> np.ndarray:
        """P(o | b, a) for every o, shape (..., O), for beliefs ``b`` of shape (..., S)."""
        return self.predict(b, a) @ self.Z[a]

    def belief_update(self, b: np.ndarray, a: int, o) -> np.ndarray:
        """The posterior ``b'`` after action ``a`` and observation ``o``.

        ``b`` has shape (S,) or (N, S); ``o`` is an int or an int array of shape (N,) (one observation
        per belief). Returns the same shape as ``b``. Raises :class:`InputError` when the observation
        has probability 0 under a belief.
        """
        pred = self.predict(b, a)
        unnorm = pred * self.Z[a][:, o].T if np.ndim(o) else pred * self.Z[a][:, o]
        p = unnorm.sum(axis=-1, keepdims=True)
        if np.any(p <= 0):
            raise InputError("o", o, f"has probability 0 after action {self.actions[a]} from this belief")
        return unnorm / p

    def sample_step(self, rng, s: int, a: int) -> tuple[int, int, float]:
        """Draw ``(s', o, r)`` from state ``s`` under action ``a``; ``r = R[a, s]`` in the file's sense.

        ``rng`` is a seed or :class:`numpy.random.Generator` (see :func:`cbm_common.as_generator`).
        """
        rng = as_generator(rng)
        s2 = int(rng.choice(self.n_states, p=self.T[a, s]))
        o = int(rng.choice(self.n_obs, p=self.Z[a, s2]))
        return s2, o, float(self.R[a, s])

    # ------------------------------------------------------------------ comparison
    def allclose(self, other: FinitePOMDP, atol: float = 1e-12) -> bool:
        """Same sizes, names, sense and discount, and arrays equal within ``atol``."""
        same = (
            self.T.shape == other.T.shape
            and self.Z.shape == other.Z.shape
            and self.values == other.values
            and self.states == other.states
            and self.actions == other.actions
            and self.observations == other.observations
            and abs(self.discount - other.discount) <= atol
        )
        return bool(
            same
            and np.allclose(self.T, other.T, rtol=0, atol=atol)
            and np.allclose(self.Z, other.Z, rtol=0, atol=atol)
            and np.allclose(self.R, other.R, rtol=0, atol=atol * max(1.0, np.abs(self.R).max()))
            and np.allclose(self.start, other.start, rtol=0, atol=atol)
        )

    def __repr__(self) -> str:
        return (f"FinitePOMDP(S={self.n_states}, A={self.n_actions}, O={self.n_obs}, "
                f"discount={self.discount}, values={self.values!r})")
