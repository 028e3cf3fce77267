"""Exact evaluation of age- and posterior-driven policies on any maintenance problem (absorbing Markov chains).

Every replacement renews the process. The long-run cost per step is ``g = ECC / ECL`` (renewal-reward
theorem), with ECC the expected cost and ECL the expected length (steps) of one cycle; the discounted
cost from a new component is ``V = ECC_gamma / (1 - E[gamma^L])`` (the costs of step ``t`` of a cycle
weighted ``gamma^(t-1)``, :mod:`cbm_pomdp.model`).

The chain. A policy with tables (:class:`~cbm_pomdp.policies.heuristics.PolicyTables`) acts on the age ``a``
(steps completed since the renewal) and on the bank row ``r`` drawn in the step. The transient
states are ``(a, k)``: age index ``a`` in ``0..L-1`` and the component's *condition* ``k`` at the start
of the step. In the i.i.d. mode a condition is a non-failed state (index 0 the new one), and a row is
drawn among that state's rows in every step (:meth:`~cbm_pomdp.observe.bank.PosteriorBank.row_weights`:
uniformly, or by the bank's weights). In the defect-persistent mode a degraded condition is the pair
(state, defect): on entering a degraded state a defect is drawn among that state's defects (uniformly,
or by their total weight), and its rows are then drawn (uniformly, or by weight) until the state changes.
One step from ``(a, k)``, with ``s'`` the state of the next condition ``k'``:

* the condition moves to ``k'`` by ``P`` (expanded over defects); a failure ends the cycle (``C_C``);
* otherwise the operating cost ``op[s']`` is charged and the action is ``age_actions[a]`` if that is
  not NONE, else ``row_actions[r]``; over the rows of ``k'`` it has the probabilities
  ``pi(. | a, k')`` (the bank's action frequencies, weighted by the draw probabilities);
* NONE continues to ``(a+1, k')``; PM ends (``cp[s']``); IN costs ``C_I`` and reports a defect with
  probability ``detect[s']`` (``+ cp[s']``, ends), otherwise continues to ``(a+1, k')`` (the condition
  does not change: an inspection that misses a defect leaves it in place); IN+PM ends (``C_I + cp[s']``).

With ``Q`` the transient block of this absorbing chain, ``x = e_start (I - Q)^{-1}`` are the expected
visits of each transient state per cycle and every per-cycle expectation is ``x . r`` for the matching
one-step reward ``r`` (1 for ECL, the end probabilities for PM/CM, the inspection probability, the
operating cost, their cost-weighted sum for ECC). Discounted: ``x_gamma = e_start (I - gamma Q)^{-1}``
weights the visit at the start of step ``t`` by ``gamma^(t-1)``, so ``ECC_gamma = x_gamma . r_cost`` and
``E[gamma^L] = gamma x_gamma . r_end``. ``I - Q`` is non-singular because every non-failed state has a
path to failure (:class:`~cbm_pomdp.model.CBMProblem`). One sparse LU solve (SuperLU) per objective;
the state count is ``L * K`` with ``K`` = the non-failed states (i.i.d.) or the new state plus the
defects (persistent).

The oracle (``uses_true_state``) is evaluated on the problem's perfect bank
(:func:`~cbm_pomdp.policies.heuristics.perfect_bank`), with the problem passed to its tables.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from cbm_common import InputError
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.policies.heuristics import PolicyTables, perfect_bank
from cbm_pomdp.results import SolverError, Status

__all__ = [
    "DISCOUNTED_KEYS", "EVALUATION_KEYS", "Conditions", "Evaluation", "bound_bank", "chain_conditions",
    "evaluate_exact", "evaluate_tables", "policy_bank",
]

#: Most states (ages x conditions) of the absorbing chain that exact evaluation factorises.
MAX_CHAIN_STATES = 2_000_000

#: The keys of :meth:`Evaluation.to_dict` (the JSON contract of ``cbm evaluate``).
EVALUATION_KEYS = ("policy", "method", "cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective")
#: The keys :meth:`Evaluation.to_dict` adds for a discounted problem.
DISCOUNTED_KEYS = ("objective", "discount", "value", "ecc_discounted", "end_discount")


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
        Long-run cost per step, ``ecc / ecl`` (for every objective).
    ecc, ecl:
        Expected cost (currency units) and length (steps) of one renewal cycle.
    inspections, preventive, corrective:
        Expected inspections, preventive and corrective replacements per cycle
        (``preventive + corrective = 1``).
    status:
        ``OPTIMAL`` for an exact evaluation (the value itself), ``CONVERGED`` for an estimate.
    operating:
        Expected operating cost per cycle (part of ``ecc``; 0 without operating costs).
    objective, discount:
        The problem's objective (``"average"`` or ``"discounted"``) and its discount factor (``None``).
    value:
        The objective's value, what optimisers minimise: ``cost_rate`` (average) or the expected
        discounted cost from a new component ``V = ecc_discounted / (1 - end_discount)``.
    ecc_discounted, end_discount:
        ``E[C_gamma]``, the discounted cost of one cycle, and ``E[gamma^L]`` (``None`` for the average cost).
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
    operating: float = 0.0
    objective: str = "average"
    discount: float | None = None
    value: float = math.nan
    ecc_discounted: float | None = None
    end_discount: float | None = None

    def __post_init__(self) -> None:
        if self.objective == "average" and math.isnan(self.value):
            object.__setattr__(self, "value", self.cost_rate)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``cbm evaluate``: :data:`EVALUATION_KEYS`, then ``operating`` when the problem
        has operating costs, then :data:`DISCOUNTED_KEYS` for a discounted problem."""
        d = asdict(self)
        keys = EVALUATION_KEYS + (("operating",) if self.operating else ())
        keys += DISCOUNTED_KEYS if self.objective == "discounted" else ()
        return {k: d[k] for k in keys}


def bound_bank(problem: CBMProblem, bank: PosteriorBank | None) -> PosteriorBank:
    """``bank`` (default: the embedded bank) bound to ``problem`` (:meth:`PosteriorBank.for_problem`),
    unless it already is: its states are the problem's non-failed states and its labels are mapped."""
    return (default_bank() if bank is None else bank).bind(problem)


def policy_bank(policy: Any, bank: PosteriorBank | None, problem: CBMProblem | None = None) -> PosteriorBank:
    """The observation source of ``policy``: the problem's perfect bank for the oracle, else ``bank``
    (default: the embedded bank), bound to ``problem`` when one is given. Without a bank, a problem
    whose states the embedded bank does not cover is refused, unless the policy ignores the posterior."""
    if policy_uses_true_state(policy):
        return perfect_bank(problem)
    if problem is None:
        return bank if bank is not None else default_bank()
    if bank is None and not problem.is_paper_layout:
        try:
            return bound_bank(problem, None)
        except InputError:
            if getattr(policy, "ignores_posterior", False):
                return perfect_bank(problem)  # never read: any bank of the problem's states will do
            raise InputError("bank", None, f"{getattr(policy, 'name', policy)} reads the diagnostics, and the "
                             f"embedded bank is not over this problem's states ({', '.join(problem.alive)}): "
                             "give the case's bank") from None
    return bound_bank(problem, bank)


def policy_uses_true_state(policy: Any) -> bool:
    return bool(getattr(policy, "uses_true_state", False))


def _require_tables(policy: Any, bank: PosteriorBank, problem: CBMProblem) -> PolicyTables:
    if not hasattr(policy, "tables"):
        raise InputError(
            "method", "exact",
            f"policy {getattr(policy, 'name', policy)!r} has memory; evaluate it by Monte Carlo (method 'mc')",
        )
    return policy.tables(bank, problem)


@dataclass(frozen=True, eq=False)
class Conditions:
    """The conditions ``k`` of the chain (module docstring): the new state first, then the degraded ones.

    Attributes
    ----------
    state:
        ``(K,)`` the non-failed state of each condition.
    T:
        ``(K, K+1)`` transitions between conditions per step, last column failure.
    rows, weights:
        Per condition, the bank rows it draws from and their draw probabilities (summing to 1; empty
        for a state without rows, which the chain cannot reach).
    """

    state: np.ndarray
    T: np.ndarray
    rows: list
    weights: list


def chain_conditions(problem: CBMProblem, bank: PosteriorBank, persistent: bool) -> Conditions:
    """The conditions of ``problem``'s chain observed through the bound ``bank`` (i.i.d. or persistent)."""
    m = problem.n_alive
    Pa = problem.Pa
    states, rows, weights = [], [], []
    members: list[list[int]] = []  # the conditions of each state
    share: list[np.ndarray] = []  # the probability of each of them on entering the state
    for s in range(m):
        r_s = bank.rows_of(s)
        w_s = bank.row_weights(r_s)
        if persistent and s > 0 and len(r_s):
            ids = bank.defect_ids[r_s]
            defects = np.unique(ids)
            k0 = len(states)
            shares = []
            for d in defects:
                sel = ids == d
                w = w_s[sel]
                shares.append(w.sum() if bank.weights is not None else 1.0 / len(defects))
                states.append(s)
                rows.append(r_s[sel])
                weights.append(w / w.sum())
            members.append(list(range(k0, len(states))))
            share.append(np.array(shares) / np.sum(shares))
        else:
            members.append([len(states)])
            share.append(np.ones(1))
            states.append(s)
            rows.append(r_s)
            weights.append(w_s)
    st = np.array(states, dtype=np.int64)
    K = len(st)
    T = np.zeros((K, K + 1))
    for k in range(K):
        s = st[k]
        for s2 in np.flatnonzero(Pa[s, :m]):
            if s2 == s:
                T[k, k] += Pa[s, s]  # staying in a state keeps its defect
            else:
                T[k, members[s2]] += Pa[s, s2] * share[s2]
        T[k, K] = Pa[s, m]
    return Conditions(st, T, rows, weights)


def evaluate_tables(
    problem: CBMProblem,
    tables: PolicyTables,
    bank: PosteriorBank,
    persistent: bool = False,
    name: str = "",
) -> Evaluation:
    """Exact evaluation of a policy given as :class:`PolicyTables` on the bound ``bank`` (module docstring)."""
    row_actions = np.asarray(tables.row_actions)
    if persistent and not np.all(row_actions == row_actions[0]):
        bank.require_defects()
    else:
        persistent = False  # the posterior is ignored: the defect does not matter
    cond = chain_conditions(problem, bank, persistent)
    st, T = cond.state, cond.T
    K = len(st)
    ages = np.asarray(tables.age_actions)
    L = len(ages)
    n = L * K
    if n > MAX_CHAIN_STATES:
        raise InputError("policy", name or "policy", f"its exact chain has {n:,} states (ages {L:,} x conditions "
                         f"{K}), more than the limit of {MAX_CHAIN_STATES:,} (the sparse LU would need gigabytes); "
                         "evaluate it by Monte Carlo (method 'mc')")
    nxt = np.array([tables.age_index(a + 1) for a in range(L)])
    # pi[a, k, action]: action probabilities after moving into condition k at age index a
    row_freq = np.stack([_action_freq(row_actions[r], None if bank.weights is None else w)
                         for r, w in zip(cond.rows, cond.weights, strict=True)])  # (K, 4)
    pi = np.empty((L, K, 4))
    for a in range(L):
        if ages[a] != Action.NONE:
            pi[a] = 0.0
            pi[a, :, ages[a]] = 1.0
        else:
            pi[a] = row_freq
    det = problem.detection[st][None, :]
    cont = pi[..., Action.NONE] + pi[..., Action.IN] * (1.0 - det)  # (L, K)
    pm = pi[..., Action.PM] + pi[..., Action.IN_PM] + pi[..., Action.IN] * det
    insp = pi[..., Action.IN] + pi[..., Action.IN_PM]
    Tk = T[:, :K]
    # Q[(a, k), (nxt[a], k')] = T[k, k'] * cont[a, k'], assembled sparse (at most K entries per row)
    kk, kp = np.nonzero(Tk)
    rows = (np.arange(L)[:, None] * K + kk[None, :]).ravel()
    cols = (nxt[:, None] * K + kp[None, :]).ravel()
    vals = (Tk[kk, kp][None, :] * cont[:, kp]).ravel()
    Q = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(n, n))
    r_cm = np.tile(T[:, K], L)
    r_pm = (pm @ Tk.T).ravel()  # (L, K): row a is Tk @ pm[a]
    r_in = (insp @ Tk.T).ravel()
    r_op = np.tile(Tk @ problem.operating[st], L)
    r_cost = problem.c_c * r_cm + ((pm * problem.c_p[st][None, :]) @ Tk.T).ravel() + problem.c_i * r_in + r_op
    start = np.zeros(n)
    start[0] = 1.0  # age 0, the new state
    eye = scipy.sparse.identity(n, format="csc")
    visits = scipy.sparse.linalg.spsolve((eye - Q).T.tocsc(), start)
    ecl = float(visits.sum())
    cm, pmv, inv, opv, ecc = (float(visits @ r) for r in (r_cm, r_pm, r_in, r_op, r_cost))
    _check_finite(name, visits, ecc, ecl)
    extra: dict[str, Any] = {}
    if problem.discount is not None:
        g = problem.discount
        xg = scipy.sparse.linalg.spsolve((eye - g * Q).T.tocsc(), start)
        ecc_g, end_g = float(xg @ r_cost), float(g * (xg @ (r_cm + r_pm)))
        _check_finite(name, xg, ecc_g, 1.0 - end_g)
        extra = {"objective": "discounted", "discount": g, "value": ecc_g / (1.0 - end_g), "ecc_discounted": ecc_g,
                 "end_discount": end_g}
    return Evaluation(name, "exact", ecc / ecl, ecc, ecl, inv, pmv, cm, operating=opv, **extra)


def _action_freq(actions: np.ndarray, w: np.ndarray | None) -> np.ndarray:
    """``(4,)`` action frequencies of a condition's rows: counts / rows (exact ones for a uniform policy)
    or weighted; a condition without rows (unreachable) continues."""
    if not len(actions):
        return np.eye(4)[0]
    if w is None:
        return np.bincount(actions, minlength=4)[:4] / len(actions)
    f = np.bincount(actions, weights=w, minlength=4)[:4]
    return f / f.sum()


def _check_finite(name: str, visits: np.ndarray, ecc: float, ecl: float) -> None:
    if not (np.all(np.isfinite(visits)) and math.isfinite(ecc) and math.isfinite(ecl) and ecl > 0):
        raise SolverError(f"exact evaluation of {name or 'the policy'} is not finite (ECC {ecc!r}, ECL {ecl!r}): "
                          "the chain is (numerically) singular")


def evaluate_exact(
    problem: CBMProblem,
    policy: Any,
    bank: PosteriorBank | None = None,
    persistent: bool = False,
) -> Evaluation:
    """Exact ECC, ECL, cost rate, objective value and events per cycle of an age/posterior-driven policy.

    Parameters
    ----------
    problem:
        The maintenance problem.
    policy:
        A policy with ``tables`` (TBR, TBI, CBR0-2, RTF, Oracle); policies with memory raise
        :class:`InputError` (use Monte Carlo).
    bank:
        Observation source (default: :func:`~cbm_pomdp.observe.bank.default_bank`), bound to the
        problem here if it is not yet (:func:`bound_bank`); the oracle sees the perfect bank instead.
    persistent:
        Defect-persistent observations (the bank needs defect ids).
    """
    b = policy_bank(policy, bank, problem)
    tables = _require_tables(policy, b, problem)
    return evaluate_tables(problem, tables, b, persistent=persistent and not policy_uses_true_state(policy),
                           name=policy.name)
