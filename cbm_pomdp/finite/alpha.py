"""Alpha-vector policies for finite POMDPs.

A set of alpha vectors ``alphas (K, S)`` with actions ``actions (K,)`` represents the piecewise-linear
convex value function ``V(b) = max_k alphas[k] . b`` (for a cost file: ``min_k``, because the vectors
are stored in the file's own sense). The policy takes the action of the maximising (minimising)
vector, ``act(b) = actions[argmax_k alphas[k] . b]``, and tracks the belief with the Bayes filter of
:meth:`cbm_pomdp.finite.model.FinitePOMDP.belief_update`. :meth:`AlphaVectorPolicy.simulate` estimates the
mean discounted return from the model's start belief by Monte Carlo, vectorised over runs.

Saved and loaded in pomdp-solve's ``.alpha`` format (:func:`cbm_pomdp.finite.pomdp_io.write_alpha`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from cbm_common import InputError, as_generator
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.results import Estimate

__all__ = ["AlphaVectorPolicy"]


@dataclass(frozen=True, eq=False)
class AlphaVectorPolicy:
    """A policy given by alpha vectors.

    Parameters
    ----------
    alphas : array (K, S)
        Alpha vectors in the file's sense (rewards, or costs when ``values == "cost"``).
    actions : int array (K,)
        Action index of each vector.
    values : {"reward", "cost"}
        ``"reward"``: the value is the max over vectors; ``"cost"``: the min.
    model : FinitePOMDP, optional
        Needed for :meth:`update`, :meth:`initial_belief` and :meth:`simulate`.
    """

    alphas: np.ndarray
    actions: np.ndarray
    values: str = "reward"
    model: FinitePOMDP | None = None
    name: str = "pomdp-alpha"

    def __post_init__(self) -> None:
        al = np.array(self.alphas, dtype=np.float64, ndmin=2)
        ac = np.array(self.actions, dtype=np.int64).reshape(-1)
        if al.ndim != 2 or al.shape[0] < 1 or ac.shape != (al.shape[0],):
            raise InputError("alphas", al.shape, f"need (K, S) vectors and K actions (got {ac.shape[0]} actions)")
        if self.values not in ("reward", "cost"):
            raise InputError("values", self.values, "must be 'reward' or 'cost'")
        if self.model is not None:
            if al.shape[1] != self.model.n_states:
                raise InputError("alphas", al.shape, f"need {self.model.n_states} entries per vector")
            if ac.min() < 0 or ac.max() >= self.model.n_actions:
                raise InputError("actions", int(ac.max()), f"must lie in 0..{self.model.n_actions - 1}")
        al.setflags(write=False)
        ac.setflags(write=False)
        object.__setattr__(self, "alphas", al)
        object.__setattr__(self, "actions", ac)
        object.__setattr__(self, "name", f"{self.name}(K={al.shape[0]})" if "(" not in self.name else self.name)

    @property
    def n_alpha(self) -> int:
        return self.alphas.shape[0]

    def _sign(self) -> float:
        return 1.0 if self.values == "reward" else -1.0

    def best_index(self, b: np.ndarray) -> np.ndarray | int:
        """Index of the best vector at belief(s) ``b`` of shape (S,) or (N, S)."""
        scores = self._sign() * (np.asarray(b, dtype=np.float64) @ self.alphas.T)
        return scores.argmax(axis=-1)

    def act(self, b: np.ndarray):
        """Action at belief ``b`` (S,) -> int, or at beliefs (N, S) -> int array (N,)."""
        k = self.best_index(b)
        return int(self.actions[k]) if np.ndim(k) == 0 else self.actions[k]

    def value(self, b: np.ndarray):
        """``max_k alphas[k] . b`` (``min`` for a cost policy); float for (S,), array (N,) for (N, S)."""
        v = self._sign() * (self._sign() * (np.asarray(b, dtype=np.float64) @ self.alphas.T)).max(axis=-1)
        return float(v) if np.ndim(v) == 0 else v

    def _need_model(self) -> FinitePOMDP:
        if self.model is None:
            raise InputError("model", None, "this policy was built without a model; pass model=")
        return self.model

    def initial_belief(self) -> np.ndarray:
        """The model's start belief (S,)."""
        return np.array(self._need_model().start)

    def update(self, b: np.ndarray, a: int, o) -> np.ndarray:
        """Belief after action ``a`` and observation ``o`` (see :meth:`FinitePOMDP.belief_update`)."""
        return self._need_model().belief_update(b, a, o)

    def save(self, path: str | os.PathLike) -> None:
        """Write the vectors in pomdp-solve's ``.alpha`` format (atomically)."""
        from cbm_pomdp.finite.pomdp_io import write_alpha

        write_alpha(path, self.alphas, self.actions)

    @classmethod
    def load(cls, path: str | os.PathLike, model: FinitePOMDP | None = None, values: str | None = None):
        """Read a ``.alpha`` file; ``values`` defaults to the model's sense (else ``"reward"``)."""
        from cbm_pomdp.finite.pomdp_io import read_alpha

        alphas, actions = read_alpha(path, n_states=None if model is None else model.n_states)
        sense = values or (model.values if model is not None else "reward")
        return cls(alphas, actions, values=sense, model=model)

    def simulate(self, n_runs: int = 1000, max_steps: int = 100, seed=0, terminal=None,
                 model: FinitePOMDP | None = None) -> Estimate:
        """Mean discounted return of runs from the start belief, with its 95 % half-width.

        Each run draws ``s0 ~ start``, then for up to ``max_steps`` steps: act on the belief, collect
        ``discount**t * R[a, s]`` (the file's sense), draw ``s'`` and ``o``, update the belief. A run
        also ends right after it enters a state of ``terminal`` (indices), as in the protocol of
        Littman, Cassandra and Kaelbling (1995) where runs end at the goal. Vectorised over runs.
        """
        m = model or self._need_model()
        if n_runs < 2 or max_steps < 1:
            raise InputError("n_runs", n_runs, "need n_runs >= 2 and max_steps >= 1")
        rng = as_generator(seed)
        S = m.n_states
        cT = np.cumsum(m.T, axis=2)
        cZ = np.cumsum(m.Z, axis=2)
        cT[..., -1] = cZ[..., -1] = 1.0 + 1e-12
        term = np.zeros(S, dtype=bool)
        if terminal is not None:
            term[np.asarray(terminal, dtype=np.int64)] = True
        s = np.minimum((rng.random((n_runs, 1)) > np.cumsum(m.start)[None]).sum(1), S - 1)
        b = np.tile(m.start, (n_runs, 1))
        alive = np.ones(n_runs, dtype=bool)
        total = np.zeros(n_runs)
        disc = 1.0
        for _ in range(max_steps):
            idx = np.flatnonzero(alive)
            if idx.size == 0:
                break
            a = np.asarray(self.act(b[idx]))
            si = s[idx]
            total[idx] += disc * m.R[a, si]
            s2 = (rng.random((idx.size, 1)) > cT[a, si]).sum(1)
            o = (rng.random((idx.size, 1)) > cZ[a, s2]).sum(1)
            for act in np.unique(a):
                sel = a == act
                pred = b[idx[sel]] @ m.T[act]
                un = pred * m.Z[act][:, o[sel]].T
                p = un.sum(1, keepdims=True)
                b[idx[sel]] = un / np.where(p > 0, p, 1.0)
            s[idx] = s2
            alive[idx[term[s2]]] = False
            disc *= m.discount
        mean = float(total.mean())
        hw = 1.959963984540054 * float(total.std(ddof=1)) / math.sqrt(n_runs)
        return Estimate(mean, hw, 0.95, n_runs)
