"""Estimating the transition matrix P (and optionally the confusion matrix Z) from maintenance histories (EM).

The paper notes that P is unknown in practice. What a maintenance log holds, cycle by cycle (a
cycle runs from a new component to its replacement), is per step ``t = 1..T`` (the timing of
``docs/general-model.md``):

* a failure (a failed state, observed; the cycle ends), its mode recorded or not; or
* a diagnostic symbol ``o_t`` (a noisy observation of the hidden state, ``P(o | s) = Z[s, o]``; it
  may be missing), possibly an inspection outcome ``r_t`` (clean or defect; a reported defect is
  replaced in the same step, so the cycle ends), possibly the exact state (a teardown finding, or
  the perfect inspection of :func:`simulate_histories`), or a preventive replacement that ends the
  cycle with the state unknown (censored). A cycle may also end without replacement (the asset is
  still running when the log ends: right-censored).

The state path is a hidden Markov chain started in the new state (index 0) at step 0, over the
problem's states in canonical order (``m`` non-failed states, then the failed ones; the paper's
H, O, I, B, F). The evidence of a step is

    e_t(s) = [s alive] * Z[s, o_t] * q_t(s) * [s = x_t]       (a non-failure step)
    e_t(s) = [s failed] * [s = f_t]                           (a failure step)

with ``Z[s, o_t] = 1`` for a missing symbol, ``q_t(s) = 1 - detect[s]`` after a clean inspection,
``detect[s]`` after a reported defect (``detect[0]`` is the false-alarm probability, ``detect[k]``
the detection probability of a degraded state; perfect inspection is 0 and 1) and 1 without
inspection, ``[s = x_t]`` only when the exact state ``x_t`` is known, ``[s = f_t]`` only when the
failure mode is recorded. The forward recursion ``alpha_t = (alpha_{t-1} P) * e_t`` (scaled by
``c_t = sum alpha_t``) gives the log-likelihood ``sum_t log c_t`` of a cycle, and the backward pass
the expected transition counts ``N[i, j] = sum_t E[1{S_{t-1} = i, S_t = j} | data]`` and state
occupancies ``gamma_t(s)`` (Baum and Welch). The M-step is ``P[i, j] = N[i, j] / sum_j N[i, j]`` for
the non-failed rows; failed states stay absorbing. With ``fit_emission`` it also sets
``Z[s, o] = sum_t gamma_t(s) [o_t = o] / sum_t gamma_t(s) [o_t seen]`` (hard symbols), and with
``fit_detect`` ``detect[s] = sum_t gamma_t(s) [r_t = defect] / sum_t gamma_t(s) [r_t recorded]`` over
the inspected steps. Entries that are zero in the start stay zero (and a detection probability of 0
or 1 stays there), so the structure (the allowed transitions) is kept. Each EM
iteration cannot decrease the likelihood (Dempster, Laird and Rubin 1977); a run stops when the
relative log-likelihood gain falls below ``tol`` or after ``max_iter`` iterations and returns the
whole trace.

**Multi-start.** The likelihood may have several local maxima; :func:`estimate_transition` with
``n_starts > 1`` runs EM from the given start and from ``n_starts - 1`` random starts (each non-failed
row of P, and each row of Z when it is fitted, drawn from a flat Dirichlet over its allowed entries;
start ``k`` seeded by the ``k``-th :func:`cbm_common.spawn` child of ``seed``) and keeps the run of
the largest final likelihood.

The E-step is a compiled (numba) loop over the cycles; a weight per cycle (the number of times an
asset's cycles were drawn in a bootstrap resample, :mod:`cbm_pomdp.observe.fit`) multiplies its
log-likelihood and its counts. Why not a library: hmmlearn and pomegranate fit emissions and a free
initial distribution and have no notion of exactly observed steps, imperfect inspections or
structural zeros.

The decision rule that produced a log (when to inspect or replace) may depend on the observed past
only, so it does not enter the likelihood of P (the missing-at-random argument) and is ignored.
By default ``Z`` is taken as known (estimated from labelled diagnostics data, the posterior bank, or
a vendor's matrix), whereas P has to come from the field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from cbm_common import InputError, as_generator, spawn
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.results import Status

__all__ = ["FAILED_ANY", "EMResult", "Histories", "ImpossibleHistory", "estimate_transition", "log_likelihood",
           "simulate_histories"]

#: ``revealed`` code of a failure step whose failure mode was not recorded (any failed state).
FAILED_ANY = -2
#: ``inspection`` codes: no inspection, a clean report, a reported defect.
NO_INSPECTION, CLEAN, DEFECT = -1, 0, 1


@dataclass(frozen=True, eq=False)
class Histories:
    """Maintenance histories, one row per cycle, padded to the longest cycle.

    Attributes
    ----------
    obs:
        ``(N, T)`` int: the diagnostic symbol of each step; ``-1`` in a failure step, after the cycle's
        end, and in a step whose observation was not recorded.
    revealed:
        ``(N, T)`` int: the exact state of that step when known (a non-failed state index: a perfect
        inspection or a teardown finding), the failed state's index in a failure step of recorded
        mode, :data:`FAILED_ANY` (``-2``) in a failure step of unrecorded mode, ``-1`` otherwise
        (canonical state indices of the problem; the paper's 0..3 = H, O, I, B and 4 = F).
    length:
        ``(N,)`` int: number of steps of each cycle (>= 1).
    inspection:
        ``(N, T)`` int or ``None``: the outcome of an (imperfect) inspection in that step, ``-1`` none,
        ``0`` clean, ``1`` a reported defect (weighed by the problem's ``detect``). ``None``: no
        inspection outcomes (what :func:`simulate_histories` writes: its inspections reveal the state).
    """

    obs: np.ndarray
    revealed: np.ndarray
    length: np.ndarray
    inspection: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs, rev, length = (np.asarray(a, dtype=np.int64) for a in (self.obs, self.revealed, self.length))
        if obs.ndim != 2 or rev.shape != obs.shape or length.shape != (obs.shape[0],):
            shapes = (obs.shape, rev.shape, length.shape)
            raise InputError("histories", shapes, "need obs, revealed (N, T), length (N,)")
        if obs.shape[0] == 0 or np.any(length < 1) or np.any(length > obs.shape[1]):
            raise InputError("histories.length", length.tolist()[:5], "each cycle needs 1..T steps")
        if np.any(rev < FAILED_ANY):
            raise InputError("histories.revealed", int(rev.min()), "must be -2, -1 or a state index")
        insp = np.full(obs.shape, NO_INSPECTION, dtype=np.int64) if self.inspection is None else \
            np.asarray(self.inspection, dtype=np.int64)
        if insp.shape != obs.shape or np.any((insp < NO_INSPECTION) | (insp > DEFECT)):
            raise InputError("histories.inspection", list(insp.shape), "must be (N, T) of -1, 0 or 1")
        for a in (obs, rev, length, insp):
            a.setflags(write=False)
        object.__setattr__(self, "obs", obs)
        object.__setattr__(self, "revealed", rev)
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "inspection", insp)

    @property
    def n_cycles(self) -> int:
        return int(self.length.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.length.sum())


@dataclass(frozen=True, eq=False)
class EMResult:
    """The EM estimate of P (and Z when fitted).

    Attributes
    ----------
    transition:
        ``(n, n)`` estimated transition matrix (canonical state order; the start's zero pattern kept).
    log_likelihood:
        ``(n_iter + 1,)`` log-likelihood of the data under the start and after each iteration (of the
        best start).
    n_iter:
        EM iterations done; ``converged`` tells whether the tolerance was reached.
    counts:
        ``(n, n)`` expected transition counts of the last E-step (failed rows zero).
    emission:
        ``(m, K)`` the observation matrix: fitted when ``fit_emission``, else the given one.
    emission_counts:
        ``(m, K)`` expected state-symbol counts ``sum_t gamma_t(s) [o_t = o]`` of the last E-step.
    start_log_likelihoods:
        ``(n_starts,)`` the final log-likelihood of each start (start 0 is the given matrix).
    best_start:
        Index of the start kept.
    detect:
        ``(m,)`` the inspection quality (false alarm, then detection per degraded state): fitted when
        ``fit_detect``, else the given one.
    detect_counts:
        ``(m, 2)`` expected state occupancies at the clean (column 0) and defect (column 1) inspection
        outcomes of the last E-step.
    """

    transition: np.ndarray
    log_likelihood: np.ndarray
    n_iter: int
    converged: bool
    counts: np.ndarray
    emission: np.ndarray | None = None
    emission_counts: np.ndarray | None = None
    start_log_likelihoods: np.ndarray | None = None
    best_start: int = 0
    detect: np.ndarray | None = None
    detect_counts: np.ndarray | None = None

    @property
    def status(self) -> Status:
        """``CONVERGED`` when the tolerance was reached, else ``MAX_ITER``."""
        return Status.CONVERGED if self.converged else Status.MAX_ITER

    @property
    def final_log_likelihood(self) -> float:
        return float(self.log_likelihood[-1])

    def problem(self, like: CBMProblem) -> CBMProblem:
        """``like`` with its transition matrix replaced by the estimate."""
        return like.replace(transition=self.transition, name=f"{like.name}-estimated")


# ---------------------------------------------------------------------- evidence (flat layout)
@dataclass(frozen=True, eq=False)
class _Flat:
    """The histories as flat step arrays: cycle ``c`` is steps ``start[c] .. start[c] + length[c] - 1``."""

    obs: np.ndarray      # (S,) symbol or -1
    other: np.ndarray    # (S, n) evidence of everything but the symbol and the inspection outcome
    insp: np.ndarray     # (S,) inspection outcome: -1 none, 0 clean, 1 defect
    start: np.ndarray    # (N,)
    length: np.ndarray   # (N,)


def _flatten(hist: Histories, n_states: int, m: int, n_symbols: int) -> _Flat:
    """The evidence factors of every step, apart from ``Z[s, o_t]`` and ``q_t(s)`` (module docstring)."""
    steps = np.arange(hist.obs.shape[1])[None, :] < hist.length[:, None]
    obs, rev, insp = hist.obs[steps], hist.revealed[steps], hist.inspection[steps]
    if np.any(rev >= n_states):
        raise InputError("histories.revealed", int(rev.max()), f"must be -2, -1 or a state index 0..{n_states - 1}")
    failed = (rev >= m) | (rev == FAILED_ANY)
    seen = ~failed & (obs >= 0)
    if np.any(obs[seen] >= n_symbols):
        raise InputError("histories.obs", int(obs[seen].max()), f"symbols must lie in 0..{n_symbols - 1}")
    if np.any(failed & ((obs >= 0) | (insp != NO_INSPECTION))):
        raise InputError("histories", "failure step", "a failure step has no observation and no inspection")
    other = np.zeros((obs.shape[0], n_states))
    other[~failed, :m] = 1.0
    known = ~failed & (rev >= 0)
    keep = np.zeros_like(other, dtype=bool)
    keep[np.flatnonzero(known), rev[known]] = True
    other[known] = np.where(keep[known], other[known], 0.0)
    named = failed & (rev >= 0)
    other[np.flatnonzero(named), rev[named]] = 1.0
    other[failed & (rev == FAILED_ANY), m:] = 1.0
    start = np.concatenate([[0], np.cumsum(hist.length)[:-1]]).astype(np.int64)
    return _Flat(np.where(failed, -1, obs).astype(np.int64), np.ascontiguousarray(other),
                 np.where(failed, NO_INSPECTION, insp).astype(np.int64), start, hist.length.astype(np.int64))


@numba.njit(cache=True)
def _e_step(P, Z, d, obs, other, insp, start, length, weight, m):  # pragma: no cover - compiled
    """Weighted log-likelihood, transition counts ``(n, n)``, state-symbol counts ``(m, K)`` and
    state-outcome counts ``(m, 2)`` of the inspections; ``(bad_cycle, bad_step)`` of the first
    impossible step (``-1, -1`` if none)."""
    ns = P.shape[0]
    K = Z.shape[1]
    counts = np.zeros((ns, ns))
    zc = np.zeros((m, K))
    dc = np.zeros((m, 2))
    ll = 0.0
    tmax = 1
    for c in range(length.shape[0]):
        tmax = max(tmax, length[c])
    alpha = np.zeros((tmax, ns))
    scale = np.zeros(tmax)
    ev = np.zeros((tmax, ns))
    beta = np.zeros(ns)
    nb = np.zeros(ns)
    wv = np.zeros(ns)
    for c in range(length.shape[0]):
        w = weight[c]
        if w == 0.0:
            continue
        L = length[c]
        s0 = start[c]
        for k in range(L):
            o = obs[s0 + k]
            r = insp[s0 + k]
            for s in range(ns):
                e = other[s0 + k, s]
                if o >= 0 and s < m:
                    e *= Z[s, o]
                if r == 0 and s < m:
                    e *= 1.0 - d[s]
                elif r == 1 and s < m:
                    e *= d[s]
                ev[k, s] = e
        for k in range(L):
            tot = 0.0
            for j in range(ns):
                a = 0.0
                if k == 0:
                    a = P[0, j]
                else:
                    for i in range(ns):
                        a += alpha[k - 1, i] * P[i, j]
                a *= ev[k, j]
                alpha[k, j] = a
                tot += a
            if not tot > 0.0:
                return -np.inf, counts, zc, dc, c, k
            for j in range(ns):
                alpha[k, j] /= tot
            scale[k] = tot
            ll += w * np.log(tot)
        for s in range(ns):
            beta[s] = 1.0
        for k in range(L - 1, -1, -1):
            o = obs[s0 + k]
            if o >= 0:
                for s in range(m):
                    zc[s, o] += w * alpha[k, s] * beta[s]
            r = insp[s0 + k]
            if r >= 0:
                for s in range(m):
                    dc[s, r] += w * alpha[k, s] * beta[s]
            for j in range(ns):
                wv[j] = ev[k, j] * beta[j] / scale[k]
            for i in range(ns):
                b = alpha[k - 1, i] if k > 0 else (1.0 if i == 0 else 0.0)
                acc = 0.0
                for j in range(ns):
                    pw = P[i, j] * wv[j]
                    acc += pw
                    if b != 0.0:
                        counts[i, j] += w * b * pw
                nb[i] = acc
            for i in range(ns):
                beta[i] = nb[i]
    return ll, counts, zc, dc, -1, -1


class ImpossibleHistory(InputError):
    """A step of the histories has zero probability under the current model (``cycle``, ``step``: 0-based
    cycle index, 1-based step)."""

    def __init__(self, cycle: int, step: int) -> None:
        self.cycle, self.step = int(cycle), int(step)
        super().__init__("histories", f"cycle {self.cycle}, step {self.step}",
                         "impossible under the current model (zero likelihood)")


def _e(P: np.ndarray, Z: np.ndarray, d: np.ndarray, flat: _Flat, weight: np.ndarray, m: int):
    ll, counts, zc, dc, bad_c, bad_k = _e_step(P, Z, d, flat.obs, flat.other, flat.insp, flat.start, flat.length,
                                               weight, m)
    if bad_c >= 0:
        raise ImpossibleHistory(bad_c, bad_k + 1)
    return float(ll), counts, zc, dc


def _check_emission(emission: np.ndarray, n_states: int = 5) -> np.ndarray:
    Z = np.asarray(emission, dtype=float)
    if Z.ndim != 2 or not 1 <= Z.shape[0] < n_states or np.any(Z < 0) or np.any(np.abs(Z.sum(axis=1) - 1) > 1e-6):
        raise InputError("emission", Z.shape, "must be an (m, K) row-stochastic matrix over the non-failed states")
    return Z


def _check_detect(detect: np.ndarray | None, m: int) -> np.ndarray:
    if detect is None:
        d = np.ones(m)
        d[0] = 0.0
        return d
    d = np.asarray(detect, dtype=float).reshape(-1)
    if d.shape != (m,) or np.any((d < 0) | (d > 1)):
        raise InputError("detect", d.tolist(), f"needs {m} probabilities in [0, 1], one per non-failed state")
    return d


def _start_matrix(start: np.ndarray | CBMProblem | None) -> tuple[np.ndarray, int, np.ndarray | None]:
    """The starting matrix, the number of non-failed states and the problem's ``detect`` (if any)."""
    if isinstance(start, CBMProblem):
        return start.transition.copy(), start.n_alive, np.asarray(start.detection, dtype=float)
    if start is None:
        P = np.array([[0.7, 0.1, 0.1, 0.1, 0], [0, 0.5, 0, 0, 0.5], [0, 0, 0.5, 0, 0.5], [0, 0, 0, 0.5, 0.5],
                      [0, 0, 0, 0, 1.0]])
        return P, 4, None
    prob = CBMProblem(np.asarray(start, dtype=float))  # a bare matrix: the paper's states
    return prob.transition.copy(), prob.n_alive, None


def _weights(weights: np.ndarray | None, n: int) -> np.ndarray:
    if weights is None:
        return np.ones(n)
    w = np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        raise InputError("weights", w.shape, f"need {n} finite weights >= 0, not all zero")
    return w


def log_likelihood(transition: np.ndarray, hist: Histories, emission: np.ndarray,
                   detect: np.ndarray | None = None, weights: np.ndarray | None = None) -> float:
    """Log-likelihood of ``hist`` under ``transition`` (``(n, n)``, canonical order), observation
    matrix ``emission`` ``(m, K)`` over the non-failed states and inspection quality ``detect``
    (``(m,)``; default perfect), each cycle weighted by ``weights`` (default 1)."""
    P = np.ascontiguousarray(transition, dtype=float)
    Z = _check_emission(emission, P.shape[0])
    m = Z.shape[0]
    flat = _flatten(hist, P.shape[0], m, Z.shape[1])
    return _e(P, np.ascontiguousarray(Z), _check_detect(detect, m), flat, _weights(weights, hist.n_cycles), m)[0]


def _m_step(M: np.ndarray, counts: np.ndarray, support: np.ndarray, rows: int) -> np.ndarray:
    """The M-step of a stochastic matrix: each of the first ``rows`` rows becomes its expected counts on
    the allowed entries (``support``), normalised; a row with no counts and the later rows are kept."""
    new = M.copy()
    for i in range(rows):
        row = np.where(support[i], counts[i], 0.0)
        if row.sum() > 0:
            new[i] = row / row.sum()
    return new


def _detect_step(d: np.ndarray, dc: np.ndarray) -> np.ndarray:
    """The M-step of the inspection quality: per state, its expected defect reports over its expected
    inspections (a state never inspected keeps its value)."""
    seen = dc.sum(axis=1)
    return np.where(seen > 0, dc[:, 1] / np.where(seen > 0, seen, 1.0), d)


def _em_run(P: np.ndarray, Z: np.ndarray, d: np.ndarray, flat: _Flat, w: np.ndarray, m: int, fit_emission: bool,
            fit_detect: bool, max_iter: int, tol: float) -> tuple:
    """One EM run from ``(P, Z, d)``; the zeros of P and Z (and a ``d`` of 0 or 1) are kept."""
    support, zsupport = P > 0, Z > 0
    trace: list[float] = []
    converged = False
    counts, zc, dc = np.zeros_like(P), np.zeros_like(Z), np.zeros((m, 2))
    it = 0
    for it in range(1, max_iter + 1):
        ll, counts, zc, dc = _e(P, Z, d, flat, w, m)
        trace.append(ll)
        if len(trace) > 1 and trace[-1] - trace[-2] <= tol * abs(trace[-1]):
            converged = True
            it -= 1
            break
        P = _m_step(P, counts, support, m)
        if fit_emission:
            Z = _m_step(Z, zc, zsupport, m)
        if fit_detect:
            d = _detect_step(d, dc)
    else:
        ll, counts, zc, dc = _e(P, Z, d, flat, w, m)
        trace.append(ll)
    return P, Z, d, np.asarray(trace), it, converged, counts, zc, dc


def _random_start(rng: np.random.Generator, M: np.ndarray, rows: int) -> np.ndarray:
    """``M`` with its first ``rows`` rows redrawn from a flat Dirichlet over their non-zero entries."""
    out = M.copy()
    for i in range(rows):
        sup = np.flatnonzero(M[i] > 0)
        out[i] = 0.0
        out[i, sup] = rng.dirichlet(np.ones(len(sup)))
    return out


def estimate_transition(
    hist: Histories,
    emission: np.ndarray,
    start: np.ndarray | CBMProblem | None = None,
    max_iter: int = 500,
    tol: float = 1e-9,
    *,
    detect: np.ndarray | None = None,
    fit_emission: bool = False,
    fit_detect: bool = False,
    n_starts: int = 1,
    seed: int | np.random.SeedSequence | None = 0,
    weights: np.ndarray | None = None,
) -> EMResult:
    """EM estimate of P (and of Z with ``fit_emission``, of ``detect`` with ``fit_detect``) from ``hist``
    (see the module docstring).

    Parameters
    ----------
    hist:
        The maintenance histories.
    emission:
        ``(m, K)`` observation matrix ``P(o | s)`` of the diagnostic symbols over the non-failed states
        (the start of Z when ``fit_emission``; its zeros are kept).
    start:
        Starting problem or matrix (its zero pattern is kept; a bare matrix means the paper's states).
        Default: the paper's structure (eq. 14) with ``p_HH = 0.7``, onsets 0.1 each and failure 0.5
        from every fault.
    max_iter, tol:
        Stop after ``max_iter`` iterations or when the relative log-likelihood gain is below ``tol``.
    detect:
        ``(m,)`` inspection quality for the ``inspection`` outcomes (false alarm, then detection per
        degraded state). Default: the start problem's ``detect``, else perfect inspection.
    fit_emission:
        Also estimate Z (hard symbols).
    fit_detect:
        Also estimate ``detect`` from the inspection outcomes. The start is ``detect`` (EM keeps a 0 or
        a 1: a perfect inspection stays perfect, so start from an interior value to fit it); the random
        starts draw each entry uniformly from (0, 1).
    n_starts:
        Starts of EM: the given one and ``n_starts - 1`` random ones (module docstring); the run of the
        largest final log-likelihood is returned.
    seed:
        Seed of the random starts (child ``k - 1`` of ``spawn(seed, n_starts - 1)`` for start ``k``).
    weights:
        ``(N,)`` weight of each cycle (default 1; a bootstrap's multiplicities).
    """
    P, m, problem_detect = _start_matrix(start)
    Z = np.array(_check_emission(emission, P.shape[0]), dtype=float)
    if Z.shape[0] != m:
        raise InputError("emission", Z.shape, f"needs one row per non-failed state ({m})")
    if int(n_starts) < 1:
        raise InputError("n_starts", n_starts, "must be >= 1")
    d = _check_detect(problem_detect if detect is None else detect, m)
    flat = _flatten(hist, P.shape[0], m, Z.shape[1])
    w = _weights(weights, hist.n_cycles)
    starts = [(P, Z, d)]
    for ss in spawn(seed, int(n_starts) - 1):
        rng = as_generator(ss)
        starts.append((_random_start(rng, P, m), _random_start(rng, Z, m) if fit_emission else Z,
                       rng.uniform(0.0, 1.0, m) if fit_detect else d))
    best, finals = None, []
    for k, (P0, Z0, d0) in enumerate(starts):
        try:
            run = _em_run(P0, Z0, d0, flat, w, m, fit_emission, fit_detect, int(max_iter), float(tol))
        except ImpossibleHistory:
            if k == 0:
                raise
            finals.append(-np.inf)  # a random start can make an observed path impossible: dropped
            continue
        finals.append(float(run[3][-1]))
        if best is None or finals[-1] > best[0][3][-1]:
            best = (run, k)
    if best is None:  # pragma: no cover - start 0 raised above
        raise ImpossibleHistory(0, 1)
    (P, Z, d, trace, it, converged, counts, zc, dc), k_best = best
    counts = counts.copy()
    counts[m:] = 0.0
    d = np.array(d, dtype=float)
    for a in (P, Z, d, counts, zc, dc):
        a.setflags(write=False)
    return EMResult(P, trace, it, converged, counts, Z, zc, np.asarray(finals), k_best, d, dc)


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
