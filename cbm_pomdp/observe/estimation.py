"""Estimating the transition matrix P from partially observed maintenance histories (EM).

The paper notes that P is unknown in practice. What a maintenance log holds, cycle by cycle (a
cycle runs from a new component to its replacement), is per step ``t = 1..T``:

* a failure (the state is F, observed exactly; the cycle ends), or
* a diagnostic symbol ``o_t`` (a noisy observation of the hidden state, ``P(o | s) = Z[s, o]``), and
  possibly an inspection result ``r_t`` (the exact state; a defect found ends the cycle), or a
  preventive replacement that ends the cycle with the state unknown (censored).

The state path is a hidden Markov chain started in the new state (index 0) at step 0, over the
problem's states in canonical order (``m`` non-failed states, then the failed ones; the paper's
H, O, I, B, F). With the evidence vector
``e_t(s) = Z[s, o_t] * [s = r_t]`` (``[s = F]`` in a failure step), the forward recursion
``alpha_t = (alpha_{t-1} P) * e_t`` (scaled by ``c_t = sum alpha_t``) gives the log-likelihood
``sum_t log c_t`` of a cycle, and the backward pass the expected transition counts
``N[i, j] = sum_t E[1{S_{t-1} = i, S_t = j} | data]`` (Baum and Welch). The M-step is
``P[i, j] = N[i, j] / sum_j N[i, j]`` for the non-failed rows; failed states stay absorbing. Entries
that are zero in the starting matrix stay zero, so its structure (the allowed transitions) is kept. Each EM iteration
cannot decrease the likelihood (Dempster, Laird and Rubin 1977); :func:`estimate_transition` stops
when the relative log-likelihood gain falls below ``tol`` or after ``max_iter`` iterations and
returns the whole trace. Why not a library: hmmlearn and pomegranate fit emissions and a free
initial distribution and have no notion of exactly observed steps or structural zeros; the E-step
here is twenty lines of numpy, vectorised over cycles.

The decision rule that produced a log (when to inspect or replace) may depend on the observed past
only, so it does not enter the likelihood of P (the missing-at-random argument) and is ignored.
``Z`` is taken as known: it is estimated from labelled diagnostics data (the posterior bank),
whereas P has to come from the field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbm_common import InputError, as_generator
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.results import Status

__all__ = ["EMResult", "Histories", "estimate_transition", "log_likelihood", "simulate_histories"]

@dataclass(frozen=True, eq=False)
class Histories:
    """Maintenance histories, one row per cycle, padded to the longest cycle.

    Attributes
    ----------
    obs:
        ``(N, T)`` int: the diagnostic symbol of each step, ``-1`` in a failure step and after the
        cycle's end.
    revealed:
        ``(N, T)`` int: the state an inspection revealed in that step (a non-failed state index), the
        failed state's index in a failure step, ``-1`` if the state was not observed (canonical state
        indices of the problem; the paper's 0..3 = H, O, I, B and 4 = F).
    length:
        ``(N,)`` int: number of steps of each cycle (>= 1).
    """

    obs: np.ndarray
    revealed: np.ndarray
    length: np.ndarray

    def __post_init__(self) -> None:
        obs, rev, length = (np.asarray(a, dtype=np.int64) for a in (self.obs, self.revealed, self.length))
        if obs.ndim != 2 or rev.shape != obs.shape or length.shape != (obs.shape[0],):
            shapes = (obs.shape, rev.shape, length.shape)
            raise InputError("histories", shapes, "need obs, revealed (N, T), length (N,)")
        if obs.shape[0] == 0 or np.any(length < 1) or np.any(length > obs.shape[1]):
            raise InputError("histories.length", length.tolist()[:5], "each cycle needs 1..T steps")
        if np.any(rev < -1):
            raise InputError("histories.revealed", int(rev.min()), "must be -1 or a state index")
        for a in (obs, rev, length):
            a.setflags(write=False)
        object.__setattr__(self, "obs", obs)
        object.__setattr__(self, "revealed", rev)
        object.__setattr__(self, "length", length)

    @property
    def n_cycles(self) -> int:
        return int(self.length.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.length.sum())


@dataclass(frozen=True, eq=False)
class EMResult:
    """The EM estimate of P.

    Attributes
    ----------
    transition:
        ``(n, n)`` estimated transition matrix (canonical state order; the start's zero pattern kept).
    log_likelihood:
        ``(n_iter + 1,)`` log-likelihood of the data under the start matrix and after each iteration.
    n_iter:
        EM iterations done; ``converged`` tells whether the tolerance was reached.
    counts:
        ``(n, n)`` expected transition counts of the last E-step.
    """

    transition: np.ndarray
    log_likelihood: np.ndarray
    n_iter: int
    converged: bool
    counts: np.ndarray

    @property
    def status(self) -> Status:
        """``CONVERGED`` when the tolerance was reached, else ``MAX_ITER``."""
        return Status.CONVERGED if self.converged else Status.MAX_ITER

    def problem(self, like: CBMProblem) -> CBMProblem:
        """``like`` with its transition matrix replaced by the estimate."""
        return like.replace(transition=self.transition, name=f"{like.name}-estimated")


def _evidence(hist: Histories, emission: np.ndarray, n_states: int) -> np.ndarray:
    """``(N, T, n)`` evidence ``e_t(s)`` of every step (zero past the cycle's end)."""
    n, t = hist.obs.shape
    m = emission.shape[0]
    if np.any(hist.revealed >= n_states):
        raise InputError("histories.revealed", int(hist.revealed.max()),
                         f"must be -1 or a state index 0..{n_states - 1}")
    ev = np.zeros((n, t, n_states))
    obs, rev = hist.obs, hist.revealed
    steps = np.arange(t)[None, :] < hist.length[:, None]
    failed = rev >= m
    seen = steps & ~failed
    if np.any(obs[seen] < 0) or np.any(obs[seen] >= emission.shape[1]):
        raise InputError("histories.obs", int(obs[seen].max()), f"symbols must lie in 0..{emission.shape[1] - 1}")
    ev[..., :m] = np.where(seen[..., None], emission.T[np.clip(obs, 0, None)], 0.0)
    known = seen & (rev >= 0)
    mask = np.zeros((n, t, n_states), dtype=bool)
    mask[known, :] = True
    keep = np.zeros((n, t, n_states), dtype=bool)
    idx = np.nonzero(known)
    keep[idx[0], idx[1], rev[known]] = True
    ev[mask & ~keep] = 0.0
    fi = np.nonzero(failed & steps)
    ev[fi[0], fi[1], rev[fi]] = 1.0
    return ev


def _forward_backward(P: np.ndarray, ev: np.ndarray, length: np.ndarray) -> tuple[float, np.ndarray]:
    """Total log-likelihood and ``(n_states, n_states)`` expected transition counts (scaled forward-backward)."""
    n, t, ns = ev.shape
    alpha = np.zeros((n, t, ns))
    scale = np.ones((n, t))
    prev = np.zeros((n, ns))
    prev[:, 0] = 1.0  # a new component is in the new state at step 0
    for k in range(t):
        a = (prev @ P) * ev[:, k]
        live = k < length
        c = a.sum(axis=1)
        if np.any(live & (c <= 0)):
            i = int(np.flatnonzero(live & (c <= 0))[0])
            where = f"cycle {i}, step {k + 1}"
            raise InputError("histories", where, "impossible under the current P (zero likelihood)")
        c = np.where(live, c, 1.0)
        a = np.where(live[:, None], a / c[:, None], prev)
        alpha[:, k], scale[:, k], prev = a, c, a
    beta = np.ones((n, ns))
    counts = np.zeros((ns, ns))
    for k in range(t - 1, -1, -1):
        live = k < length
        before = alpha[:, k - 1] if k > 0 else np.eye(ns)[np.zeros(n, dtype=int)]
        w = (ev[:, k] * beta) / scale[:, k, None]  # (n, ns) over s_k
        xi = before[:, :, None] * P[None] * w[:, None, :]  # (n, ns, ns)
        counts += xi[live].sum(axis=0)
        nb = (P @ w.T).T
        beta = np.where(live[:, None], nb, beta)
    loglik = float(np.log(scale).sum())
    return loglik, counts


def log_likelihood(transition: np.ndarray, hist: Histories, emission: np.ndarray) -> float:
    """Log-likelihood of ``hist`` under ``transition`` (``(n, n)``, canonical order) and observation
    matrix ``emission`` ``(m, K)`` over the non-failed states."""
    P = np.asarray(transition, dtype=float)
    Z = _check_emission(emission, P.shape[0])
    return _forward_backward(P, _evidence(hist, Z, P.shape[0]), hist.length)[0]


def _check_emission(emission: np.ndarray, n_states: int = 5) -> np.ndarray:
    Z = np.asarray(emission, dtype=float)
    if Z.ndim != 2 or not 1 <= Z.shape[0] < n_states or np.any(Z < 0) or np.any(np.abs(Z.sum(axis=1) - 1) > 1e-6):
        raise InputError("emission", Z.shape, "must be an (m, K) row-stochastic matrix over the non-failed states")
    return Z


def _start_matrix(start: np.ndarray | CBMProblem | None) -> tuple[np.ndarray, int]:
    """The starting matrix and the number of non-failed states."""
    if isinstance(start, CBMProblem):
        return start.transition.copy(), start.n_alive
    if start is None:
        P = np.array([[0.7, 0.1, 0.1, 0.1, 0], [0, 0.5, 0, 0, 0.5], [0, 0, 0.5, 0, 0.5], [0, 0, 0, 0.5, 0.5],
                      [0, 0, 0, 0, 1.0]])
        return P, 4
    prob = CBMProblem(np.asarray(start, dtype=float))  # a bare matrix: the paper's states
    return prob.transition.copy(), prob.n_alive


def estimate_transition(
    hist: Histories,
    emission: np.ndarray,
    start: np.ndarray | CBMProblem | None = None,
    max_iter: int = 500,
    tol: float = 1e-9,
) -> EMResult:
    """EM estimate of P from ``hist`` (see the module docstring).

    Parameters
    ----------
    hist:
        The maintenance histories.
    emission:
        ``(m, K)`` observation matrix ``P(o | s)`` of the diagnostic symbols over the non-failed states.
    start:
        Starting problem or matrix (its zero pattern is kept; a bare matrix means the paper's states).
        Default: the paper's structure (eq. 14) with ``p_HH = 0.7``, onsets 0.1 each and failure 0.5
        from every fault.
    max_iter, tol:
        Stop after ``max_iter`` iterations or when the relative log-likelihood gain is below ``tol``.
    """
    P, m = _start_matrix(start)
    Z = _check_emission(emission, P.shape[0])
    if Z.shape[0] != m:
        raise InputError("emission", Z.shape, f"needs one row per non-failed state ({m})")
    support = P > 0
    ev = _evidence(hist, Z, P.shape[0])
    trace = []
    converged = False
    counts = np.zeros_like(P)
    it = 0
    for it in range(1, max_iter + 1):
        ll, counts = _forward_backward(P, ev, hist.length)
        trace.append(ll)
        if len(trace) > 1 and trace[-1] - trace[-2] <= tol * abs(trace[-1]):
            converged = True
            it -= 1
            break
        new = P.copy()
        for i in range(m):
            row = np.where(support[i], counts[i], 0.0)
            if row.sum() > 0:
                new[i] = row / row.sum()
        P = new
    else:
        trace.append(_forward_backward(P, ev, hist.length)[0])
    P.setflags(write=False)
    return EMResult(P, np.asarray(trace), it, converged, counts)


def simulate_histories(
    problem: CBMProblem,
    emission: np.ndarray,
    n_cycles: int,
    inspect_every: int | None = None,
    inspect_symbols: tuple[int, ...] = (),
    replace_symbols: tuple[int, ...] = (),
    replace_age: int | None = None,
    seed: int | np.random.Generator | None = 0,
) -> Histories:
    """Simulate maintenance logs under a simple logging rule (one cycle per row).

    In each step (the timing of ``decision-model.md``): the state moves by ``problem.transition``;
    a failed state ends the cycle (logged as a failure, with the failed state's index); otherwise a
    symbol is drawn from ``emission[s]``, then

    * if the symbol is in ``replace_symbols`` or the age reaches ``replace_age``: preventive
      replacement, the state stays unknown (censored);
    * else if the symbol is in ``inspect_symbols`` or the step is a multiple of ``inspect_every``:
      inspection, the state is logged; a defect ends the cycle.

    Parameters
    ----------
    emission:
        ``(m, K)`` observation matrix over the problem's non-failed states.
    n_cycles:
        Number of cycles (>= 1).
    """
    Z = _check_emission(emission, problem.n_states)
    m = problem.n_alive
    if Z.shape[0] != m:
        raise InputError("emission", Z.shape, f"needs one row per non-failed state ({m})")
    if int(n_cycles) < 1:
        raise InputError("n_cycles", n_cycles, "must be >= 1")
    rng = as_generator(seed)
    P = problem.transition
    cum_p, cum_z = np.cumsum(P, axis=1), np.cumsum(Z, axis=1)
    insp, repl = set(inspect_symbols), set(replace_symbols)
    cycles = []
    for _ in range(int(n_cycles)):
        s, steps = 0, []
        while True:
            s = int(np.searchsorted(cum_p[s], rng.random(), side="right"))
            s = min(s, problem.n_states - 1)
            age = len(steps) + 1
            if s >= m:
                steps.append((-1, s))
                break
            o = min(int(np.searchsorted(cum_z[s], rng.random(), side="right")), Z.shape[1] - 1)
            if o in repl or (replace_age is not None and age >= replace_age):
                steps.append((o, -1))
                break
            if o in insp or (inspect_every is not None and age % inspect_every == 0):
                steps.append((o, s))
                if s != 0:
                    break
                continue
            steps.append((o, -1))
        cycles.append(steps)
    t = max(len(c) for c in cycles)
    obs = np.full((len(cycles), t), -1, dtype=np.int64)
    rev = np.full((len(cycles), t), -1, dtype=np.int64)
    for i, c in enumerate(cycles):
        obs[i, : len(c)] = [o for o, _ in c]
        rev[i, : len(c)] = [r for _, r in c]
    return Histories(obs, rev, np.array([len(c) for c in cycles]))
