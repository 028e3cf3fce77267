"""The maintenance POMDP: the problem with its observation model, and its belief dynamics (vectorised).

:class:`MaintenancePOMDP` is built once (:meth:`MaintenancePOMDP.from_bank` from a posterior bank) and
handed to every POMDP solver, policy and bound; nothing rebuilds it from loose keyword arguments.

Conventions
-----------
* A *decision belief* ``b`` is a ``(4,)`` distribution over H, O, I, B at the decision point of a
  step, i.e. **after** that step's observation (or ``e_H`` right after a renewal, or after a clean
  inspection). Batches are ``(n, 4)``.
* One step from a decision belief ``b`` whose action was to continue (NONE):

  1. predict: ``q = b @ P[:4, :]``, a ``(5,)`` distribution over H, O, I, B, F;
  2. ``P(F | b) = q[F]``: the failure is observed (corrective replacement, renewal);
  3. otherwise a symbol ``o`` arrives with joint probability
     ``P(o, not F | b) = sum_s' q[s'] Z[s', o]`` (these sum to ``1 - P(F | b)`` over ``o``);
  4. the next decision belief is ``b'_o(s') = q[s'] Z[s', o] / P(o, not F | b)``.

* With ``M[o] = P[:4, :4] * Z[:, o]`` (the ``(n_obs, 4, 4)`` array :attr:`MaintenancePOMDP.M`),
  the unnormalised successor is ``b @ M[o]``; point-based backups use ``M`` directly.
* A successor whose joint probability is 0 is set to the normalised prediction ``q[:4] / (1 - q[F])``
  (it carries weight 0; any belief would do, this one keeps arrays finite).

The LP lower bound (Freudenthal grid) uses :meth:`MaintenancePOMDP.successors` and the arrays
``P4`` and ``Z``; every solver and the Monte Carlo kernel use the same dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem, State
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.observation import ObservationModel

__all__ = ["E_H", "MaintenancePOMDP", "bayes_update"]

#: The belief of a new component.
E_H = np.array([1.0, 0.0, 0.0, 0.0])
E_H.setflags(write=False)


def bayes_update(b: np.ndarray, o: int, P4: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, float, float]:
    """One step of the filter for a single ``(4,)`` decision belief and the observed symbol ``o``.

    Returns ``(b_next, p_fail, p_joint)``: the next decision belief (given not F and ``o``),
    ``P(F | b)`` and ``P(o, not F | b)``. The reference implementation the compiled kernel is tested
    against.
    """
    q = np.asarray(b, dtype=float) @ P4
    un = q[:4] * Z[:, int(o)]
    tot = un.sum()
    nxt = un / tot if tot > 0 else q[:4] / max(q[:4].sum(), 1e-300)
    return nxt, float(q[4]), float(tot)


@dataclass(frozen=True, eq=False)
class MaintenancePOMDP:
    """The CBM POMDP: a maintenance problem observed through an observation model, as a belief MDP.

    Attributes
    ----------
    problem, obs:
        The maintenance problem and the observation model.
    P4:
        ``(4, 5)`` transition rows of H, O, I, B (columns H, O, I, B, F).
    Z:
        ``(4, n_obs)`` observation matrix ``P(o | s)``.
    M:
        ``(n_obs, 4, 4)``, ``M[o, s, s'] = P[s, s'] Z[s', o]``.
    fail:
        ``(4,)`` per-step failure probabilities ``P[s, F]`` (0 for H).
    """

    problem: CBMProblem
    obs: ObservationModel

    def __post_init__(self) -> None:
        P4 = np.ascontiguousarray(self.problem.transition[:4, :])
        Z = np.ascontiguousarray(self.obs.Z)
        M = np.ascontiguousarray(np.einsum("st,to->ost", P4[:, :4], Z))
        for name, arr in (("P4", P4), ("Z", Z), ("M", M), ("fail", np.ascontiguousarray(P4[:, State.F]))):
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
        return cls(problem, ObservationModel.from_bank(bank, kind=kind, **options))

    @property
    def n_obs(self) -> int:
        return self.obs.n_obs

    def predict(self, B: np.ndarray) -> np.ndarray:
        """``(n, 5)`` predicted state distributions ``B @ P4`` of ``(n, 4)`` decision beliefs."""
        return _as_beliefs(B) @ self.P4

    def successors(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One continue-step from each decision belief.

        Parameters
        ----------
        B:
            ``(n, 4)`` decision beliefs (a ``(4,)`` belief is treated as ``n = 1``).

        Returns
        -------
        p_fail:
            ``(n,)`` ``P(F | b)``.
        joint:
            ``(n, n_obs)`` ``P(o, not F | b)``; ``joint.sum(1) == 1 - p_fail``.
        succ:
            ``(n, n_obs, 4)`` next decision beliefs ``b'_o`` (rows sum to 1).
        """
        B = _as_beliefs(B)
        q = B @ self.P4
        un = q[:, None, :4] * self.Z.T[None, :, :]  # (n, n_obs, 4)
        joint = un.sum(axis=2)
        alive = q[:, :4]
        alive_n = alive / np.maximum(alive.sum(axis=1, keepdims=True), 1e-300)
        safe = joint > 0
        succ = np.where(safe[:, :, None], un / np.where(safe, joint, 1.0)[:, :, None], alive_n[:, None, :])
        return q[:, 4].copy(), joint, succ

    def update(self, b: np.ndarray, o: int) -> np.ndarray:
        """The next decision belief after continuing from ``b`` and observing symbol ``o`` (not F)."""
        if not 0 <= int(o) < self.n_obs:
            raise InputError("observation", o, f"symbol must be in 0..{self.n_obs - 1}")
        return bayes_update(b, o, self.P4, self.Z)[0]

    def filter(self, probs: np.ndarray, b0: np.ndarray = E_H) -> np.ndarray:
        """``(T, 4)`` decision beliefs along a sequence of ``(T, 4)`` diagnostic posteriors (no failure)."""
        syms = self.obs.encode(probs)
        out = np.empty((len(syms), 4))
        b = np.asarray(b0, dtype=float)
        for t, o in enumerate(syms):
            b = bayes_update(b, o, self.P4, self.Z)[0]
            out[t] = b
        return out


def _as_beliefs(B: np.ndarray) -> np.ndarray:
    B = np.atleast_2d(np.asarray(B, dtype=float))
    if B.ndim != 2 or B.shape[1] != 4:
        raise InputError("belief", B.shape, "beliefs must be (n, 4) over H, O, I, B")
    return B
