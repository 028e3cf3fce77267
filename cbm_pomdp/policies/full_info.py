"""The fully observed maintenance problem on the ``m`` alive states: values at a trial rate and the optimum.

With the state always known (and the timing of :mod:`cbm_pomdp.model`), a decision point in state
``s`` offers PM (``cp[s]``, renewal) or continuing; an inspection is dominated (it costs ``c_i >= 0``
and at best leads to the same choice). For a trial cost rate ``g`` (every step also costs ``-g``;
a stochastic shortest path to the renewal, every policy renews with probability 1)::

    C_g(s) = -g + fail[s] c_c + sum_t Q[s, t] (op[t] + V_g(t))      # continue one step
    V_g(s) = min(cp[s], C_g(s))

with ``Q = Pa[:, :m]``. ``V_g`` is a lower bound on the POMDP's ``V_g(e_s)`` at every ``g`` (more
information never costs more), and it is exact at a state that only stays or fails (the belief
``e_s`` then never changes). Policies are replace-sets ``R`` (PM where ``s in R``); the optimum rate
``g_FI`` is found by Dinkelbach over policy iteration (exact linear solves).

The discounted objective (:func:`fi_discounted`): policy iteration on the expected discounted cost
``V`` from the start of a step, over the same replace-sets. :func:`full_information_policy` is the
one entry point for both objectives (the oracle policy acts by it).

For chains whose degraded states only stay or fail (the paper's structure) the values are in
closed form (:func:`stay_or_fail`): ``V(e_s) = min(cp[s], c_c + (Q[s, s] op[s] - g) / fail[s])``.
"""

from __future__ import annotations

import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import Action, CBMProblem

__all__ = ["fi_discounted", "fi_rate", "fi_values", "full_information_policy", "replace_set_rate", "stay_or_fail"]

#: Policy-iteration sweeps after which the discounted search gives up (each sweep strictly improves a
#: finite set of replace-sets, so it ends long before; the cap only guards against rounding loops).
MAX_SWEEPS = 500


def stay_or_fail(problem: CBMProblem) -> np.ndarray:
    """``(m,)`` bool: the alive states whose only alive successor is themselves (state 0 is never one)."""
    m = problem.n_alive
    Q = problem.transition[:m, :m]
    off = Q.copy()
    np.fill_diagonal(off, 0.0)
    out = ~np.any(off > 0, axis=1)
    out[0] = False
    return out


def _terms(problem: CBMProblem):
    m = problem.n_alive
    Q = problem.transition[:m, :m]
    fail = problem.p_fail
    return m, Q, fail, fail * problem.c_c + Q @ problem.operating


def _evaluate(Q: np.ndarray, rhs: np.ndarray, replace: np.ndarray, cp: np.ndarray) -> np.ndarray:
    """``C`` of the replace-set policy: ``C = rhs + Q (where(replace, cp, C))``."""
    A = np.eye(len(rhs)) - Q * (~replace)[None, :]
    return np.linalg.solve(A, rhs + Q @ np.where(replace, cp, 0.0))


def fi_values(problem: CBMProblem, g: float) -> np.ndarray:
    """``(m,)`` ``V_g(s)`` of the fully observed problem (module docstring)."""
    m, Q, fail, step = _terms(problem)
    cp = problem.c_p
    exact = stay_or_fail(problem)
    if np.all(exact[1:]):
        v = np.empty(m)
        s = np.arange(1, m)
        v[1:] = np.minimum(cp[1:], problem.c_c + (Q[s, s] * problem.operating[1:] - g) / fail[1:])
        # state 0: it stays, fails or moves to a degraded state of known value
        rest = -g + Q[0, 1:] @ v[1:] + step[0]
        c_cont = rest / (1.0 - Q[0, 0])                 # continue at 0 until it leaves
        if c_cont > cp[0]:
            c_cont = rest + Q[0, 0] * cp[0]
        v[0] = min(cp[0], c_cont)
        return v
    rhs = step - g
    replace = np.zeros(m, dtype=bool)
    for _ in range(4 * m + 10):
        C = _evaluate(Q, rhs, replace, cp)
        new = cp < C - 1e-12 * np.maximum(1.0, np.abs(C))
        if np.array_equal(new, replace):
            break
        replace = new
    return np.minimum(cp, C)


def replace_set_rate(problem: CBMProblem, replace: np.ndarray) -> tuple[float, float]:
    """``(ECC, ECL)`` of the fully observed policy "PM in the states of ``replace``" (first step forced)."""
    m, Q, _, step = _terms(problem)
    replace = np.asarray(replace, dtype=bool)
    C = _evaluate(Q, step, replace, problem.c_p)
    L = _evaluate(Q, np.ones(m), replace, np.zeros(m))
    return float(C[0]), float(L[0])


def fi_rate(problem: CBMProblem) -> tuple[float, np.ndarray]:
    """``(g_FI, replace)``: the optimal cost rate of the fully observed problem and its replace-set.

    When the optimum replaces every degraded state (and continues in the new one) the rate is the
    closed form ``Q[0, 0] op[0] + fail[0] c_c + Q[0, 1:] . (op[1:] + cp[1:])`` (the paper's
    ``c_p (1 - p_HH)`` = 2.5)."""
    m, Q, fail, step = _terms(problem)
    cp = problem.c_p
    replace = np.zeros(m, dtype=bool)  # run to failure
    g = np.inf
    for _ in range(4 * m + 10):
        c, ln = replace_set_rate(problem, replace)
        g = c / ln
        C = _evaluate(Q, step - g, replace, cp)
        new = cp < C - 1e-12 * np.maximum(1.0, np.abs(C))
        if np.array_equal(new, replace):
            break
        replace = new
    if not replace[0] and np.all(replace[1:]):
        g = float(Q[0, 0] * problem.operating[0] + fail[0] * problem.c_c + Q[0, 1:] @ (problem.operating[1:] + cp[1:]))
    return float(g), replace


def _discounted_values(problem: CBMProblem, replace: np.ndarray) -> np.ndarray:
    """``(m,)`` expected discounted cost from the start of a step in each alive state under the
    replace-set ``replace``, the later cycles included (a renewal restarts from the new state, one step
    later; costs of step ``t`` weighted ``gamma^(t-1)``)."""
    m, Q, fail, _ = _terms(problem)
    gam = problem.discount
    rep = replace.astype(float)
    r = Q @ (problem.operating + rep * problem.c_p) + fail * problem.c_c
    A = gam * Q * (1.0 - rep)[None, :]
    A[:, 0] += gam * (Q @ rep + fail)
    return np.linalg.solve(np.eye(m) - A, r)


def fi_discounted(problem: CBMProblem) -> tuple[float, np.ndarray]:
    """``(V_FI, replace)``: the optimal expected discounted cost from a new component when the state is
    seen, and its replace-set (policy iteration: switch a state only when strictly better)."""
    m = problem.n_alive
    gam = problem.discount
    replace = np.zeros(m, dtype=bool)
    for _ in range(MAX_SWEEPS):
        U = _discounted_values(problem, replace)
        keep, stop = gam * U, problem.c_p + gam * U[0]
        tol = 1e-12 * max(1.0, float(np.max(np.abs(keep))), float(np.max(np.abs(stop))))
        better = np.where(replace, keep < stop - tol, stop < keep - tol)
        better[0] = False  # replacing a new component only costs C_P
        if not better.any():
            return float(U[0]), replace
        replace = replace ^ better
    raise InputError("problem", problem.name, f"the full-information optimum did not settle in {MAX_SWEEPS} "
                     "policy-iteration sweeps (rounding)")


_CACHE: dict[int, tuple[CBMProblem, tuple[np.ndarray, float]]] = {}


def full_information_policy(problem: CBMProblem) -> tuple[np.ndarray, float]:
    """The full-information optimum: the stationary policy that sees the true state and, in each
    non-failed state, continues or replaces (PM), minimising the problem's objective.

    Returns ``(actions, value)``: ``(m,)`` int64 :class:`~cbm_pomdp.model.Action` values (``NONE`` or
    ``PM``) per non-failed state in canonical order, and the optimal long-run cost per step
    (:func:`fi_rate`) or discounted cost from a new component (:func:`fi_discounted`). Inspection is
    never needed with the true state in view, so this is the optimum over all four actions and
    ``value`` is a lower bound on the objective of every policy. Memoised per problem object.
    """
    hit = _CACHE.get(id(problem))
    if hit is None or hit[0] is not problem:
        if len(_CACHE) > 64:
            _CACHE.clear()
        value, replace = fi_rate(problem) if problem.discount is None else fi_discounted(problem)
        acts = np.where(replace, int(Action.PM), int(Action.NONE)).astype(np.int64)
        acts.setflags(write=False)
        hit = (problem, (acts, float(value)))
        _CACHE[id(problem)] = hit
    return hit[1]
