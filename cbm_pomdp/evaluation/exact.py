"""Exact renewal-reward evaluation of age- and posterior-driven policies (absorbing Markov chains).

Every replacement renews the process, so the long-run cost rate is ``g = ECC / ECL`` (renewal-reward
theorem), with ECC the expected cost and ECL the expected length (steps) of one cycle.

The chain. A policy with tables (:class:`~cbm_pomdp.policies.heuristics.PolicyTables`) acts on the age ``a``
(steps completed since the renewal) and on the bank row ``r`` drawn in the step. The transient
states are ``(a, k)``: age index ``a`` in ``0..L-1`` and the component's condition ``k`` at the start
of the step. In the i.i.d. mode ``k`` is the state H, O, I or B and a row is drawn uniformly among
the rows of that state in every step. In the defect-persistent mode a fault condition is the pair
(mode, defect): at the onset the defect is drawn uniformly among the defects of its mode, and the
rows are then drawn among that defect's rows only. One step from ``(a, k)``:

* the condition moves to ``k'`` by ``P`` (expanded over defects); F ends the cycle (cost ``C_C``);
* the action is ``age_actions[a]`` if that is not NONE, otherwise ``row_actions[r]``; over the rows
  of ``k'`` it has the probabilities ``pi(. | a, k')`` (the bank's empirical action frequencies);
* NONE continues to ``(a+1, k')``; PM ends (``C_P``); IN costs ``C_I`` and either finds a defect
  (``+C_P``, ends) or finds H and continues to ``(a+1, H)``; IN+PM ends (``C_I + C_P``).

With ``Q`` the transient block of this absorbing chain and ``x = e_start (I - Q)^{-1}`` the expected
visits of each transient state per cycle, every per-cycle expectation is ``x . r`` for the matching
one-step reward ``r``: 1 for ECL, the end probabilities for PM/CM, the inspection probability, and
their cost-weighted sum for ECC. ``I - Q`` is non-singular because H is left with probability
``1 - p_HH > 0`` and each fault fails with positive probability. One sparse LU solve (SuperLU; a
dense LAPACK solve is as exact but slow under BLAS thread contention); the state count is
``L * (1 + #faults)`` with ``#faults`` = 3 (i.i.d.) or the number of defects (persistent).

The oracle (``uses_true_state``) is evaluated with the one-hot :func:`~cbm_pomdp.policies.heuristics.perfect_bank`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from cbm_common import InputError
from cbm_pomdp.model import Action, CBMProblem, State
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.policies.heuristics import PolicyTables, perfect_bank
from cbm_pomdp.results import SolverError, Status

__all__ = [
    "EVALUATION_KEYS", "Evaluation", "chain_conditions", "evaluate_exact", "evaluate_tables", "policy_bank",
]

#: Most states (ages x conditions) of the absorbing chain that exact evaluation factorises.
MAX_CHAIN_STATES = 2_000_000

#: The keys of :meth:`Evaluation.to_dict` (the JSON contract of ``cbm evaluate``).
EVALUATION_KEYS = ("policy", "method", "cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective")


@dataclass(frozen=True)
class Evaluation:
    """Renewal-reward figures of one policy.

    Attributes
    ----------
    policy:
        The policy's display name.
    method:
        ``"exact"`` or ``"mc"``.
    cost_rate:
        Long-run cost per step, ``ecc / ecl``.
    ecc, ecl:
        Expected cost (currency units) and length (steps) of one renewal cycle.
    inspections, preventive, corrective:
        Expected inspections, preventive and corrective replacements per cycle
        (``preventive + corrective = 1``).
    status:
        ``OPTIMAL`` for an exact evaluation (the value itself), ``CONVERGED`` for an estimate.
    """

    policy: str
    method: str
    cost_rate: float
    ecc: float
    ecl: float
    inspections: float
    preventive: float
    corrective: float
    status: Status = Status.OPTIMAL

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``cbm evaluate`` (keys :data:`EVALUATION_KEYS`)."""
        d = asdict(self)
        return {k: d[k] for k in EVALUATION_KEYS}


def policy_bank(policy: Any, bank: PosteriorBank | None) -> PosteriorBank:
    """The observation source of ``policy``: the perfect bank for the oracle, else ``bank`` (or the default)."""
    if getattr(policy, "uses_true_state", False):
        return perfect_bank()
    return bank if bank is not None else default_bank()


def _require_tables(policy: Any, probs: np.ndarray) -> PolicyTables:
    if not hasattr(policy, "tables"):
        raise InputError(
            "method", "exact",
            f"policy {getattr(policy, 'name', policy)!r} has memory; evaluate it by Monte Carlo (method 'mc')",
        )
    return policy.tables(probs)


def chain_conditions(problem: CBMProblem, bank: PosteriorBank, persistent: bool) -> tuple[np.ndarray, np.ndarray, list]:
    """The conditions ``k`` of the chain (module docstring): H first, then the faults.

    Returns their state ``(K,)``, the transition ``(K, K+1)`` between them (last column F) and, per
    condition, the bank rows it draws from. Persistent: one fault condition per (mode, defect).
    """
    P = problem.transition
    states, rows = [int(State.H)], [bank.rows_of(State.H)]
    onset = []
    for s in (1, 2, 3):
        if persistent:
            defects = bank.defects_of(s)
            for d in defects:
                states.append(s)
                rows.append(np.flatnonzero((bank.states == s) & (bank.defect_ids == d)))
                onset.append(P[State.H, s] / len(defects))
        else:
            states.append(s)
            rows.append(bank.rows_of(s))
            onset.append(P[State.H, s])
    st = np.array(states)
    K = len(st)
    T = np.zeros((K, K + 1))
    T[0, 0] = P[State.H, State.H]
    T[0, 1:K] = onset
    for k in range(1, K):
        T[k, k] = P[st[k], st[k]]
        T[k, K] = P[st[k], State.F]
    return st, T, rows


def evaluate_tables(
    problem: CBMProblem,
    tables: PolicyTables,
    bank: PosteriorBank,
    persistent: bool = False,
    name: str = "",
) -> Evaluation:
    """Exact evaluation of a policy given as :class:`PolicyTables` on ``bank`` (see module docstring)."""
    row_actions = np.asarray(tables.row_actions)
    if persistent and not np.all(row_actions == row_actions[0]):
        bank.require_defects()
    else:
        persistent = False  # the posterior is ignored: the defect does not matter
    st, T, rows = chain_conditions(problem, bank, persistent)
    K = len(st)
    ages = np.asarray(tables.age_actions)
    L = len(ages)
    nxt = np.array([tables.age_index(a + 1) for a in range(L)])
    # pi[a, k, action]: action probabilities after moving into condition k at age index a
    row_freq = np.stack([np.bincount(row_actions[r], minlength=4)[:4] / len(r) for r in rows])  # (K, 4)
    pi = np.empty((L, K, 4))
    for a in range(L):
        if ages[a] != Action.NONE:
            pi[a] = 0.0
            pi[a, :, ages[a]] = 1.0
        else:
            pi[a] = row_freq
    fault = (st > 0)[None, :]
    cont = pi[..., Action.NONE] + np.where(~fault, pi[..., Action.IN], 0.0)  # (L, K)
    pm = pi[..., Action.PM] + pi[..., Action.IN_PM] + np.where(fault, pi[..., Action.IN], 0.0)
    insp = pi[..., Action.IN] + pi[..., Action.IN_PM]
    Tk = T[:, :K]
    n = L * K
    if n > MAX_CHAIN_STATES:
        raise InputError("policy", name or "policy", f"its exact chain has {n:,} states (ages {L:,} x conditions "
                         f"{K}), more than the limit of {MAX_CHAIN_STATES:,} (the sparse LU would need gigabytes); "
                         "evaluate it by Monte Carlo (method 'mc')")
    # Q[(a, k), (nxt[a], k')] = T[k, k'] * cont[a, k'], assembled sparse (at most K entries per row)
    kk, kp = np.nonzero(Tk)
    rows = (np.arange(L)[:, None] * K + kk[None, :]).ravel()
    cols = (nxt[:, None] * K + kp[None, :]).ravel()
    vals = (Tk[kk, kp][None, :] * cont[:, kp]).ravel()
    Q = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(n, n))
    r_cm = np.tile(T[:, K], L)
    r_pm = np.concatenate([Tk @ pm[a] for a in range(L)])
    r_in = np.concatenate([Tk @ insp[a] for a in range(L)])
    start = np.zeros(n)
    start[0] = 1.0  # age 0, condition H
    visits = scipy.sparse.linalg.spsolve((scipy.sparse.identity(n, format="csc") - Q).T.tocsc(), start)
    ecl = float(visits.sum())
    cm, pmv, inv = float(visits @ r_cm), float(visits @ r_pm), float(visits @ r_in)
    ecc = problem.c_c * cm + problem.c_p * pmv + problem.c_i * inv
    if not (np.all(np.isfinite(visits)) and math.isfinite(ecc) and math.isfinite(ecl) and ecl > 0):
        raise SolverError(f"exact evaluation of {name or 'the policy'} is not finite (ECC {ecc!r}, ECL {ecl!r}): "
                          "the chain is (numerically) singular")
    return Evaluation(name, "exact", ecc / ecl, ecc, ecl, inv, pmv, cm)


def evaluate_exact(
    problem: CBMProblem,
    policy: Any,
    bank: PosteriorBank | None = None,
    persistent: bool = False,
) -> Evaluation:
    """Exact ECC, ECL, cost rate and event counts per cycle of an age/posterior-driven policy.

    Parameters
    ----------
    problem:
        The maintenance problem.
    policy:
        A policy with ``tables`` (TBR, TBI, CBR0-2, RTF, Oracle); policies with memory raise
        :class:`InputError` (use Monte Carlo).
    bank:
        Observation source (default: :func:`~cbm_pomdp.observe.bank.default_bank`); ignored by the oracle.
    persistent:
        Defect-persistent observations (the bank needs defect ids).
    """
    b = policy_bank(policy, bank)
    tables = _require_tables(policy, b.probs)
    return evaluate_tables(problem, tables, b, persistent=persistent and not policy_uses_true_state(policy),
                           name=policy.name)


def policy_uses_true_state(policy: Any) -> bool:
    return bool(getattr(policy, "uses_true_state", False))
