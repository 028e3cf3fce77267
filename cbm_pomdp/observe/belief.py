"""The maintenance POMDP: the problem with its observation model, and its belief dynamics (vectorised).

:class:`MaintenancePOMDP` is built once (:meth:`MaintenancePOMDP.from_bank` from a posterior bank) and
handed to every POMDP solver, policy and bound; nothing rebuilds it from loose keyword arguments.

Conventions
-----------
* A *decision belief* ``b`` is a ``(m,)`` distribution over the non-failed states (canonical order,
  new first; H, O, I, B in the paper) at the decision point of a step, i.e. **after** that step's
  observation (or ``e_new`` right after a renewal). Batches are ``(n, m)``.
* One step from a decision belief ``b`` whose action was to continue (NONE):

  1. predict: ``q = b @ Pa``, a ``(m+1,)`` distribution over the non-failed states and failure
     (``Pa`` = :attr:`CBMProblem.Pa`, the failed states merged into one column ``F``);
  2. ``P(F | b) = q[F]``: the failure is observed (corrective replacement, renewal);
  3. otherwise a symbol ``o`` arrives with joint probability
     ``P(o, not F | b) = sum_s' q[s'] Z[s', o]`` (these sum to ``1 - P(F | b)`` over ``o``);
  4. the next decision belief is ``b'_o(s') = q[s'] Z[s', o] / P(o, not F | b)``.

* An inspection (IN) reports a defect with probability ``b . detection``; otherwise the belief becomes
  ``b_clean(s) = b(s) (1 - detection[s]) / P(clean | b)`` (``e_new`` under perfect inspection).
* With ``M[o] = Pa[:, :m] * Z[:, o]`` (the ``(n_obs, m, m)`` array :attr:`MaintenancePOMDP.M`),
  the unnormalised successor is ``b @ M[o]``; point-based backups use ``M`` directly.
* A successor whose joint probability is 0 is set to the normalised prediction ``q[:4] / (1 - q[F])``
  (it carries weight 0; any belief would do, this one keeps arrays finite).

The LP lower bound (Freudenthal grid) uses :meth:`MaintenancePOMDP.successors` and the arrays
``Pa`` and ``Z``; every solver and the Monte Carlo kernel use the same dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.observation import ObservationModel

__all__ = ["MaintenancePOMDP", "bayes_update", "e_new"]


def e_new(m: int) -> np.ndarray:
    """``(m,)`` the belief of a new component (state 0)."""
    out = np.zeros(m)
    out[0] = 1.0
    return out


def bayes_update(b: np.ndarray, o: int, Pa: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, float, float]:
    """One step of the filter for a single ``(m,)`` decision belief and the observed symbol ``o``
    (``Pa`` is the ``(m, m+1)`` matrix :attr:`MaintenancePOMDP.Pa`).

    Returns ``(b_next, p_fail, p_joint)``: the next decision belief (given not F and ``o``),
    ``P(F | b)`` and ``P(o, not F | b)``. The reference implementation the compiled kernel is tested
    against.
    """
    q = np.asarray(b, dtype=float) @ Pa
    m = Pa.shape[0]
    un = q[:m] * Z[:, int(o)]
    tot = un.sum()
    nxt = un / tot if tot > 0 else q[:m] / max(q[:m].sum(), 1e-300)
    return nxt, float(q[m]), float(tot)


@dataclass(frozen=True, eq=False)
class MaintenancePOMDP:
    """The maintenance POMDP: a problem observed through an observation model, as a belief MDP.

    Attributes
    ----------
    problem, obs:
        The maintenance problem and the observation model (``obs.Z`` has one row per non-failed
        state of ``problem``).
    m:
        The number of non-failed states.
    Pa:
        ``(m, m+1)`` transition rows of the non-failed states (columns: those states, then failure;
        :attr:`CBMProblem.Pa`).
    Z:
        ``(m, n_obs)`` observation matrix ``P(o | s)``.
    M:
        ``(n_obs, m, m)``, ``M[o, s, s'] = P[s, s'] Z[s', o]``.
    p_fail:
        ``(m,)`` per-step failure probabilities ``P(s -> failed)`` (:attr:`CBMProblem.p_fail`).
    detection:
        ``(m,)`` the probability that an inspection reports a defect (:attr:`CBMProblem.detection`).
    b0:
        ``(m,)`` the belief of a new component, ``e_new``.
    """

    problem: CBMProblem
    obs: ObservationModel

    def __post_init__(self) -> None:
        m = self.problem.n_alive
        if self.obs.n_states != m:
            raise InputError("observation.Z", list(self.obs.Z.shape),
                             f"needs one row per non-failed state ({m}: {', '.join(self.problem.alive)})")
        Pa = np.ascontiguousarray(self.problem.Pa)
        Z = np.ascontiguousarray(self.obs.Z)
        M = np.ascontiguousarray(np.einsum("st,to->ost", Pa[:, :m], Z))
        object.__setattr__(self, "m", m)
        for name, arr in (("Pa", Pa), ("Z", Z), ("M", M), ("p_fail", np.ascontiguousarray(Pa[:, m])),
                          ("b0", e_new(m)), ("detection", np.ascontiguousarray(self.problem.detection))):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_bank(cls, problem: CBMProblem, bank: PosteriorBank, kind: str = "bins",
                  smoothing: float | None = None, **options: Any) -> MaintenancePOMDP:
        """The POMDP whose observation model is estimated from ``bank``
        (:meth:`~cbm_pomdp.observe.observation.ObservationModel.from_bank`: ``kind``, ``smoothing``
        and its other options; ``smoothing=None`` keeps that method's default)."""
        if smoothing is not None:
            options["smoothing"] = smoothing
        return cls(problem, ObservationModel.from_bank(bank.bind(problem), kind=kind, **options))

    @property
    def n_obs(self) -> int:
        return self.obs.n_obs

    def predict(self, B: np.ndarray) -> np.ndarray:
        """``(n, m+1)`` predicted state distributions ``B @ Pa`` of ``(n, m)`` decision beliefs."""
        return _as_beliefs(B, self.m) @ self.Pa

    def successors(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One continue-step from each decision belief.

        Parameters
        ----------
        B:
            ``(n, m)`` decision beliefs (a ``(m,)`` belief is treated as ``n = 1``).

        Returns
        -------
        p_fail:
            ``(n,)`` ``P(F | b)``.
        joint:
            ``(n, n_obs)`` ``P(o, not F | b)``; ``joint.sum(1) == 1 - p_fail``.
        succ:
            ``(n, n_obs, m)`` next decision beliefs ``b'_o`` (rows sum to 1).
        """
        B = _as_beliefs(B, self.m)
        m = self.m
        q = B @ self.Pa
        un = q[:, None, :m] * self.Z.T[None, :, :]  # (n, n_obs, m)
        joint = un.sum(axis=2)
        alive = q[:, :m]
        alive_n = alive / np.maximum(alive.sum(axis=1, keepdims=True), 1e-300)
        safe = joint > 0
        succ = np.where(safe[:, :, None], un / np.where(safe, joint, 1.0)[:, :, None], alive_n[:, None, :])
        return q[:, m].copy(), joint, succ

    def inspect(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """An inspection at decision beliefs ``B (n, m)``: ``(P(clean | b) (n,), b_clean (n, m))``.

        A reported defect is replaced (the cycle ends); ``b_clean`` is the belief after a clean
        report, ``b(s) (1 - detection[s])`` normalised (``e_new`` under perfect inspection; a belief
        whose clean probability is 0 gets ``e_new``, with weight 0)."""
        B = _as_beliefs(B, self.m)
        un = B * (1.0 - self.detection)[None, :]
        p = un.sum(axis=1)
        safe = p > 0
        out = np.where(safe[:, None], un / np.where(safe, p, 1.0)[:, None], self.b0[None, :])
        return p, out

    def update(self, b: np.ndarray, o: int) -> np.ndarray:
        """The next decision belief after continuing from ``b`` and observing symbol ``o`` (not F)."""
        if not 0 <= int(o) < self.n_obs:
            raise InputError("observation", o, f"symbol must be in 0..{self.n_obs - 1}")
        return bayes_update(b, o, self.Pa, self.Z)[0]

    def filter(self, probs: np.ndarray, b0: np.ndarray | None = None) -> np.ndarray:
        """``(T, m)`` decision beliefs along a sequence of ``(T, n_labels)`` diagnostic posteriors (no
        failure), from ``b0`` (default ``e_new``)."""
        syms = self.obs.encode(probs)
        out = np.empty((len(syms), self.m))
        b = self.b0 if b0 is None else np.asarray(b0, dtype=float)
        for t, o in enumerate(syms):
            b = bayes_update(b, o, self.Pa, self.Z)[0]
            out[t] = b
        return out


def _as_beliefs(B: np.ndarray, m: int) -> np.ndarray:
    B = np.atleast_2d(np.asarray(B, dtype=float))
    if B.ndim != 2 or B.shape[1] != m:
        raise InputError("belief", B.shape, f"beliefs must be (n, {m}) over the non-failed states")
    return B
