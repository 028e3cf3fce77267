"""Maintenance policies of the paper (section 3.3, 4.2): time-based, threshold, RTF and the oracle.

Every policy follows :class:`~cbm_pomdp.protocols.Policy`. Semantics (``docs/decision-model.md``);
``info`` is the age, i.e. the number of steps completed since the last renewal (0 during step 1);
``p`` is the step's ``(4,)`` posterior over H, O, I, B and ``s_hat = argmax p`` with ties broken
towards the lower index, so towards H:

========================== ==================================================================
policy                     action in a step
========================== ==================================================================
``TBR(tau=k)``             PM in step k (age k-1): a component is replaced at age k.
``TBI(tau=k)``             IN in steps k, 2k, ... (a defect found is replaced in the same step).
``CBR0``                   PM if ``s_hat`` in {O, I, B}.
``CBR1(eta1=e)``           PM if ``s_hat`` in {O, I, B} and ``p[s_hat] > e``.
``CBR2(eta2=e)``           IN if ``max p < e``; otherwise as CBR0.
``RTF``                    never acts: run to failure (corrective replacement only).
``Oracle``                 perfect information: PM at the first fault (a lower bound).
========================== ==================================================================

The oracle needs the true state. It declares ``uses_true_state = True`` and evaluators then feed
it the one-hot posterior ``e_s`` of the true state instead of a bank draw (:func:`perfect_bank`);
with that posterior it is CBR0, so it needs no special code path anywhere else.

Kernel tables
-------------
Policies whose action depends only on the age and on the current posterior describe themselves as
arrays (:meth:`tables`, :class:`PolicyTables`) for the exact evaluator and the compiled Monte Carlo
kernels: ``age_actions[a]`` is the action forced at age ``a`` (``NONE`` = defer to the posterior
rule), ages past the table wrap around (``cyclic``) or stay at the last entry; ``row_actions[r]`` is
the posterior rule applied to row ``r`` of the bank. The Python :meth:`action` is the reference the
tables and kernels are tested against. Policies with memory (the POMDP belief policy) have no
tables; the Monte Carlo evaluator runs them through the protocol or through their own compiled
kernel (``mc_kernel``, see :mod:`cbm_pomdp.evaluation.montecarlo`).

"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import Action, State
from cbm_pomdp.observe.bank import PosteriorBank

__all__ = [
    "CBR0",
    "CBR1",
    "CBR2",
    "TBI",
    "TBR",
    "Oracle",
    "PolicyTables",
    "RunToFailure",
    "perfect_bank",
]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PolicyTables:
    """Array form of an age- and posterior-driven policy.

    Attributes
    ----------
    age_actions:
        ``(L,)`` int64 action values forced at ages ``0..L-1`` (``Action.NONE`` = use ``row_actions``).
    cyclic:
        Ages ``>= L`` map to ``age % L`` (True) or to ``L - 1`` (False).
    row_actions:
        ``(N,)`` int64 action values of the posterior rule on each bank row.
    """

    age_actions: np.ndarray
    cyclic: bool
    row_actions: np.ndarray

    def age_index(self, age: int) -> int:
        L = len(self.age_actions)
        return age % L if self.cyclic else min(age, L - 1)


def _argmax_rows(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    probs = np.atleast_2d(np.asarray(probs, dtype=float))
    s_hat = np.argmax(probs, axis=1)  # first maximum: ties towards H
    return s_hat, probs[np.arange(len(probs)), s_hat]


class _TablePolicy:
    """Shared plumbing: ``action`` from the same vectorised rule that builds the tables."""

    uses_true_state = False
    name: str

    def initial_info(self) -> int:
        return 0

    def update(self, info: int, action: Action, posterior: np.ndarray, revealed: State | None) -> int:
        return info + 1

    # subclasses define these two
    def _age_actions(self) -> tuple[np.ndarray, bool]:
        return np.array([Action.NONE], dtype=np.int64), True

    def _row_actions(self, probs: np.ndarray) -> np.ndarray:
        return np.full(len(np.atleast_2d(probs)), int(Action.NONE), dtype=np.int64)

    def tables(self, probs: np.ndarray) -> PolicyTables:
        """The policy as arrays for the bank posteriors ``probs`` ``(N, 4)``."""
        ages, cyclic = self._age_actions()
        return PolicyTables(_frozen(ages.astype(np.int64)), bool(cyclic), _frozen(self._row_actions(probs)))

    def action(self, info: int, posterior: np.ndarray) -> Action:
        ages, cyclic = self._age_actions()
        L = len(ages)
        forced = int(ages[info % L if cyclic else min(info, L - 1)])
        if forced != Action.NONE:
            return Action(forced)
        return Action(int(self._row_actions(np.asarray(posterior, dtype=float)[None, :])[0]))

    def __repr__(self) -> str:
        return self.name

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.name == self.name

    def __hash__(self) -> int:
        return hash(self.name)


def _check_tau(tau: Any) -> int:
    if isinstance(tau, bool) or not isinstance(tau, (int, np.integer)) or tau < 1:
        raise InputError("policy", tau, "tau must be an integer >= 1")
    return int(tau)


def _check_eta(eta: Any) -> float:
    if isinstance(eta, bool) or not isinstance(eta, (int, float, np.floating, np.integer)):
        raise InputError("policy", eta, "eta must be a number in (0, 1]")
    e = float(eta)
    if not (math.isfinite(e) and 0.0 < e <= 1.0):
        raise InputError("policy", eta, "eta must lie in (0, 1]")
    return e


def _fmt(x: float) -> str:
    return f"{x:.6g}"


class TBR(_TablePolicy):
    """Time-based replacement: PM at age ``tau`` (in step ``tau``), whatever the diagnostics say."""

    def __init__(self, tau: int) -> None:
        self.tau = _check_tau(tau)
        self.name = f"TBR(tau={self.tau})"

    def _age_actions(self) -> tuple[np.ndarray, bool]:
        a = np.full(self.tau, int(Action.NONE), dtype=np.int64)
        a[-1] = Action.PM
        return a, False


class TBI(_TablePolicy):
    """Time-based inspection: IN in steps ``tau, 2 tau, ...``; a defect found is replaced."""

    def __init__(self, tau: int) -> None:
        self.tau = _check_tau(tau)
        self.name = f"TBI(tau={self.tau})"

    def _age_actions(self) -> tuple[np.ndarray, bool]:
        a = np.full(self.tau, int(Action.NONE), dtype=np.int64)
        a[-1] = Action.IN
        return a, True


class CBR0(_TablePolicy):
    """Point-estimate replacement: PM whenever ``argmax p`` is a fault mode."""

    def __init__(self) -> None:
        self.name = "CBR0"

    def _row_actions(self, probs: np.ndarray) -> np.ndarray:
        s_hat, _ = _argmax_rows(probs)
        return np.where(s_hat > 0, int(Action.PM), int(Action.NONE)).astype(np.int64)


class CBR1(_TablePolicy):
    """Confident replacement: PM if ``argmax p`` is a fault mode and ``p[argmax] > eta1``."""

    def __init__(self, eta1: float) -> None:
        self.eta1 = _check_eta(eta1)
        self.name = f"CBR1(eta1={_fmt(self.eta1)})"

    def _row_actions(self, probs: np.ndarray) -> np.ndarray:
        s_hat, p_max = _argmax_rows(probs)
        return np.where((s_hat > 0) & (p_max > self.eta1), int(Action.PM), int(Action.NONE)).astype(np.int64)


class CBR2(_TablePolicy):
    """Inspect when unsure: IN if ``max p < eta2`` (PM if a defect is found), otherwise CBR0."""

    def __init__(self, eta2: float) -> None:
        self.eta2 = _check_eta(eta2)
        self.name = f"CBR2(eta2={_fmt(self.eta2)})"

    def _row_actions(self, probs: np.ndarray) -> np.ndarray:
        s_hat, p_max = _argmax_rows(probs)
        out = np.where(s_hat > 0, int(Action.PM), int(Action.NONE))
        return np.where(p_max < self.eta2, int(Action.IN), out).astype(np.int64)


class RunToFailure(_TablePolicy):
    """Never act: every cycle ends with a corrective replacement."""

    def __init__(self) -> None:
        self.name = "RTF"


class Oracle(CBR0):
    """Perfect information: PM at the first fault (a lower bound on every policy's cost).

    ``uses_true_state = True``: evaluators show it the one-hot posterior of the true state.
    """

    uses_true_state = True

    def __init__(self) -> None:
        self.name = "Oracle"


def perfect_bank() -> PosteriorBank:
    """The bank of a perfect diagnostic: one one-hot row per state (what the oracle sees)."""
    return PosteriorBank(np.arange(4), np.eye(4), np.array([-1, 0, 1, 2]), source="true state (oracle)")
