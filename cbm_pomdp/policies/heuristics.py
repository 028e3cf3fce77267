"""Maintenance policies (paper, sections 3.3 and 4.2) on any maintenance problem: time-based, threshold,
RTF and the full-information oracle.

Every policy follows :class:`~cbm_pomdp.protocols.Policy`. Semantics (``docs/decision-model.md``);
``info`` is the age, i.e. the number of steps completed since the last renewal (0 during step 1);
``p`` is the step's posterior over the bank's labels and ``l_hat = argmax p`` its most likely label
(ties towards the lower index). A label *is a fault* when it stands for a degraded state
(:attr:`~cbm_pomdp.observe.bank.PosteriorBank.fault_labels`; in the paper's case labels O, I, B):

========================== ==================================================================
policy                     action in a step
========================== ==================================================================
``TBR(tau=k)``             PM in step k (age k-1): a component is replaced at age k.
``TBI(tau=k)``             IN in steps k, 2k, ... (a defect reported is replaced in the same step).
``CBR0``                   PM if ``l_hat`` is a fault.
``CBR1(eta1=e)``           PM if ``l_hat`` is a fault and ``p[l_hat] > e``.
``CBR2(eta2=e)``           IN if ``max p < e``; otherwise as CBR0.
``RTF``                    never acts: run to failure (corrective replacement only).
``Oracle``                 sees the true state and acts optimally: the full-information optimum
                           (``full_info.full_information_policy``), a lower bound on every
                           policy's cost. In the paper's case: PM at the first fault (2.5000).
========================== ==================================================================

The oracle needs the true state and the problem. It declares ``uses_true_state = True``; evaluators
then draw from the perfect bank of the problem (:func:`perfect_bank`: one one-hot row per non-failed
state) and pass the problem to :meth:`Oracle.tables`, whose row rule is the optimal action of the
state the row's label stands for.

Kernel tables
-------------
Policies whose action depends only on the age and on the current posterior describe themselves as
arrays (``tables(bank, problem)``, :class:`PolicyTables`) for the exact evaluator and the compiled Monte
Carlo kernels: ``age_actions[a]`` is the action forced at age ``a`` (``NONE`` = defer to the posterior
rule), ages past the table wrap around (``cyclic``) or stay at the last entry; ``row_actions[r]`` is
the posterior rule applied to row ``r`` of the (bound) bank. The Python :meth:`action` is the
reference the tables and kernels are tested against; without ``bank`` it reads label 0 as the new
state and the others as faults (the paper's layout), with it the bank's label roles. Policies with
memory (the POMDP belief policy) have no tables; the Monte Carlo evaluator runs them through the
protocol or through their own compiled kernel (``mc_kernel``, see :mod:`cbm_pomdp.evaluation.montecarlo`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import STATE_NAMES, Action, CBMProblem, State, readonly
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.policies.full_info import full_information_policy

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


@dataclass(frozen=True)
class _Labels:
    """What the row rules need to know of a bank's labels: which are faults, which state each names."""

    fault: np.ndarray
    state: np.ndarray

    @classmethod
    def of(cls, bank: PosteriorBank | None, n_labels: int) -> _Labels:
        if bank is None:  # the paper's layout: label k stands for state k, label 0 for the new state
            return cls(np.arange(n_labels) > 0, np.arange(n_labels))
        return cls(np.asarray(bank.fault_labels), np.asarray(bank.label_states))


def _argmax_rows(probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    probs = np.atleast_2d(np.asarray(probs, dtype=float))
    l_hat = np.argmax(probs, axis=1)  # first maximum: ties towards the lower label index
    return l_hat, probs[np.arange(len(probs)), l_hat]


class _TablePolicy:
    """Shared plumbing: ``action`` from the same vectorised rule that builds the tables."""

    uses_true_state = False
    #: The action never depends on the posterior (TBR, TBI, RTF): any bank of the problem will do.
    ignores_posterior = False
    name: str

    def initial_info(self) -> int:
        return 0

    def update(self, info: int, action: Action, posterior: np.ndarray, revealed: State | None) -> int:
        return info + 1

    # subclasses define these two
    def _age_actions(self) -> tuple[np.ndarray, bool]:
        return np.array([Action.NONE], dtype=np.int64), True

    def _row_actions(self, probs: np.ndarray, labels: _Labels, problem: CBMProblem | None) -> np.ndarray:
        return np.full(len(np.atleast_2d(probs)), int(Action.NONE), dtype=np.int64)

    def tables(self, bank: PosteriorBank, problem: CBMProblem | None = None) -> PolicyTables:
        """The policy as arrays on the rows of ``bank`` (its label roles: :attr:`PosteriorBank.fault_labels`).

        ``problem`` is needed only by the oracle (its optimal actions); the others ignore it.
        """
        if not isinstance(bank, PosteriorBank):
            raise InputError("bank", type(bank).__name__, "tables() needs the (bound) posterior bank")
        ages, cyclic = self._age_actions()
        rows = self._row_actions(bank.probs, _Labels.of(bank, bank.n_labels), problem)
        return PolicyTables(readonly(ages.astype(np.int64)), bool(cyclic), readonly(rows))

    def action(self, info: int, posterior: np.ndarray, bank: PosteriorBank | None = None,
               problem: CBMProblem | None = None) -> Action:
        """The action in a step at age ``info`` for ``posterior`` over ``bank``'s labels (module docstring)."""
        ages, cyclic = self._age_actions()
        L = len(ages)
        forced = int(ages[info % L if cyclic else min(info, L - 1)])
        if forced != Action.NONE:
            return Action(forced)
        p = np.asarray(posterior, dtype=float)[None, :]
        return Action(int(self._row_actions(p, _Labels.of(bank, p.shape[1]), problem)[0]))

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

    ignores_posterior = True

    def __init__(self, tau: int) -> None:
        self.tau = _check_tau(tau)
        self.name = f"TBR(tau={self.tau})"

    def _age_actions(self) -> tuple[np.ndarray, bool]:
        a = np.full(self.tau, int(Action.NONE), dtype=np.int64)
        a[-1] = Action.PM
        return a, False


class TBI(_TablePolicy):
    """Time-based inspection: IN in steps ``tau, 2 tau, ...``; a reported defect is replaced."""

    ignores_posterior = True

    def __init__(self, tau: int) -> None:
        self.tau = _check_tau(tau)
        self.name = f"TBI(tau={self.tau})"

    def _age_actions(self) -> tuple[np.ndarray, bool]:
        a = np.full(self.tau, int(Action.NONE), dtype=np.int64)
        a[-1] = Action.IN
        return a, True


class CBR0(_TablePolicy):
    """Point-estimate replacement: PM whenever the most likely label is a fault."""

    def __init__(self) -> None:
        self.name = "CBR0"

    def _row_actions(self, probs: np.ndarray, labels: _Labels, problem: CBMProblem | None) -> np.ndarray:
        l_hat, _ = _argmax_rows(probs)
        return np.where(labels.fault[l_hat], int(Action.PM), int(Action.NONE)).astype(np.int64)


class CBR1(_TablePolicy):
    """Confident replacement: PM if the most likely label is a fault and its posterior ``> eta1``."""

    def __init__(self, eta1: float) -> None:
        self.eta1 = _check_eta(eta1)
        self.name = f"CBR1(eta1={_fmt(self.eta1)})"

    def _row_actions(self, probs: np.ndarray, labels: _Labels, problem: CBMProblem | None) -> np.ndarray:
        l_hat, p_max = _argmax_rows(probs)
        pm = labels.fault[l_hat] & (p_max > self.eta1)
        return np.where(pm, int(Action.PM), int(Action.NONE)).astype(np.int64)


class CBR2(_TablePolicy):
    """Inspect when unsure: IN if ``max p < eta2`` (PM if a defect is reported), otherwise CBR0."""

    def __init__(self, eta2: float) -> None:
        self.eta2 = _check_eta(eta2)
        self.name = f"CBR2(eta2={_fmt(self.eta2)})"

    def _row_actions(self, probs: np.ndarray, labels: _Labels, problem: CBMProblem | None) -> np.ndarray:
        l_hat, p_max = _argmax_rows(probs)
        out = np.where(labels.fault[l_hat], int(Action.PM), int(Action.NONE))
        return np.where(p_max < self.eta2, int(Action.IN), out).astype(np.int64)


class RunToFailure(_TablePolicy):
    """Never act: every cycle ends with a corrective replacement."""

    ignores_posterior = True

    def __init__(self) -> None:
        self.name = "RTF"


class Oracle(_TablePolicy):
    """Full information: sees the true state and acts by
    :func:`~cbm_pomdp.policies.full_info.full_information_policy`.

    ``uses_true_state = True``: evaluators show it the perfect bank of the problem and pass the problem
    to :meth:`tables`. Without a problem (``action`` called bare) it is the paper's rule, PM at the
    first fault.
    """

    uses_true_state = True

    def __init__(self) -> None:
        self.name = "Oracle"

    def _row_actions(self, probs: np.ndarray, labels: _Labels, problem: CBMProblem | None) -> np.ndarray:
        l_hat, _ = _argmax_rows(probs)
        state = labels.state[l_hat]
        if problem is None:
            return np.where(state > 0, int(Action.PM), int(Action.NONE)).astype(np.int64)
        acts = full_information_policy(problem)[0]
        if len(labels.state) and labels.state.max() >= len(acts):
            raise InputError("bank", int(labels.state.max()), f"the oracle's bank must be over the {len(acts)} "
                             "non-failed states of the problem (perfect_bank(problem))")
        return acts[state].astype(np.int64)


def perfect_bank(problem: CBMProblem | None = None) -> PosteriorBank:
    """The bank of a perfect diagnostic: one one-hot row per non-failed state of ``problem`` (what the
    oracle sees); without a problem the paper's H, O, I, B."""
    names = tuple(problem.alive) if problem is not None else STATE_NAMES[:4]
    return PosteriorBank.perfect(names)
