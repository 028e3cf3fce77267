"""Monte Carlo renewal-reward evaluation with common random numbers.

Estimator. Cycles ``i = 1..n`` are i.i.d. renewal cycles with cost ``C_i`` and length ``L_i``; the
cost rate is estimated by the ratio ``R = sum C / sum L``. Its 95 % confidence interval comes from
the delta method: ``Var(R) ~ Var(C - R L) / (n mean(L)^2)``, half-width ``1.96 sqrt(Var(R))``.
ECC, ECL and the event counts are plain means with normal half-widths.

Random numbers. Cycle ``i`` belongs to chunk ``i // CHUNK`` (``CHUNK = 65536`` cycles, fixed); chunk
``k`` draws its 128-bit key from the ``k``-th child of :func:`cbm_common.spawn` of the seed, and each
cycle has its own counter-based stream (:mod:`cbm_pomdp.evaluation._mc_kernels`): step ``t`` of cycle ``i`` uses
the same uniforms for every policy (common random numbers: the same degradation path, the same bank
rows, the same defect), whatever the number of threads, and the first ``n`` cycles of a longer run
are the ``n`` cycles of a shorter one. Chunks are summed in their order, so results are bit-identical
for any number of numba threads.

Engines (chosen per policy):

* ``tables``: policies with :meth:`~cbm_pomdp.policies.heuristics.PolicyTables` (TBR, TBI, CBR0-2, RTF,
  Oracle) run in one compiled loop (:func:`~cbm_pomdp.evaluation._mc_kernels.table_chunks`, parallel over
  chunks).
* ``hook``: a policy with memory may supply its own compiled decision functions through
  ``policy.mc_kernel(probs) -> MCKernel`` (below); the evaluator runs the environment loop (same
  streams, same timing) and calls them. This is how the POMDP belief policy runs fast.
* ``python``: any other :class:`~cbm_pomdp.protocols.Policy` runs through the protocol, one cycle
  at a time in Python (slow; the reference the kernels are tested against).

The ``mc_kernel`` hook
----------------------
``policy.mc_kernel(probs)`` receives the bank posteriors ``probs`` ``(N, 4)`` *in the evaluator's row
order* (row indices ``r`` below refer to it) and returns :class:`MCKernel` ``(init, act, update,
params, mem_size)`` with three ``numba.njit`` functions::

    init(mem, params) -> None                       # renewal: reset memory (e.g. belief = e_H)
    act(mem, r, params) -> int                      # Action value for this step's row r
    update(mem, action, r, revealed, params) -> None  # called only if the cycle goes on;
                                                      # revealed = 0 (H) after a clean IN, else -1

``mem`` is a float64 work array of ``mem_size`` entries owned by the evaluator (one per chunk, reset
by ``init`` at every renewal); ``act`` may change it (e.g. filter the belief with row ``r``'s
observation before choosing), ``update`` then sees the chosen action. ``params`` is a tuple of
arrays/scalars (e.g. alpha vectors, per-row observation symbols computed from ``probs``). The
functions must not draw random numbers. They follow the loop of :mod:`cbm_pomdp.protocols`; the
environment (moves, failures, inspections, costs, streams) is the evaluator's, identical to the
table kernels, so a hook policy shares the common random numbers of every other policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbm_common import InputError, spawn
from cbm_common.progress import progress_bar
from cbm_pomdp.evaluation import _mc_kernels as K
from cbm_pomdp.evaluation.exact import EVALUATION_KEYS, Evaluation, policy_bank, policy_uses_true_state
from cbm_pomdp.model import Action, CBMProblem, State
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.results import Estimate, SolverError, Status

__all__ = [
    "CHUNK",
    "DEFAULT_CYCLES",
    "MCEvaluation",
    "engine_of",
    "evaluate_mc",
    "simulate_cycles",
]

#: Cycles per random-number chunk (fixed: results do not depend on it being split across workers).
CHUNK = 65536
#: Default number of cycles: CI half-width <= 0.5 % of the cost rate for the default policies.
DEFAULT_CYCLES = 1_000_000
Z95 = 1.959963984540054


@dataclass(frozen=True)
class MCEvaluation(Evaluation):
    """An :class:`~cbm_pomdp.evaluation.exact.Evaluation` estimated from ``cycles`` simulated cycles.

    The float fields are the point estimates; ``cost_rate_est``, ``ecc_est`` and ``ecl_est`` are
    their :class:`~cbm_pomdp.results.Estimate` with the 95 % half-width (delta method for the rate).
    """

    cycles: int = 0
    cost_rate_est: Estimate = Estimate(math.nan, math.nan)
    ecc_est: Estimate = Estimate(math.nan, math.nan)
    ecl_est: Estimate = Estimate(math.nan, math.nan)

    @property
    def cost_rate_ci95(self) -> tuple[float, float]:
        """The 95 % interval ``(lo, hi)`` of the cost rate."""
        return (self.cost_rate_est.lo, self.cost_rate_est.hi)

    @property
    def cost_rate_half_width(self) -> float:
        return self.cost_rate_est.half_width

    @property
    def ecc_half_width(self) -> float:
        return self.ecc_est.half_width

    @property
    def ecl_half_width(self) -> float:
        return self.ecl_est.half_width

    def to_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in EVALUATION_KEYS}
        d["cycles"] = self.cycles
        d["cost_rate_ci95"] = [self.cost_rate_ci95[0], self.cost_rate_ci95[1]]
        return d

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in the cost-rate interval."""
        return self.cost_rate_ci95[0] <= value <= self.cost_rate_ci95[1]


# ---------------------------------------------------------------------- inputs for the kernels
@dataclass(frozen=True, eq=False)
class _Layout:
    """Bank rows sorted by (state, defect) plus the index arrays of :mod:`_mc_kernels`."""

    order: np.ndarray
    probs: np.ndarray
    state_start: np.ndarray
    state_count: np.ndarray
    group_start: np.ndarray
    group_count: np.ndarray
    mode_group_start: np.ndarray
    mode_group_count: np.ndarray
    persistent: bool


def _layout(bank: PosteriorBank, persistent: bool) -> _Layout:
    if persistent:
        bank.require_defects()
        ids = np.where(bank.states > 0, bank.defect_ids, -1)
    else:
        ids = np.full(bank.n, -1)
    order = np.lexsort((ids, bank.states))
    st, di = bank.states[order], ids[order]
    state_start = np.searchsorted(st, np.arange(4)).astype(np.int64)
    state_count = np.bincount(st, minlength=4).astype(np.int64)
    key = st * (int(di.max()) + 2) + (di + 1)
    change = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    group_start = change.astype(np.int64)
    group_count = np.diff(np.r_[change, len(st)]).astype(np.int64)
    group_state = st[change]
    mode_group_start = np.searchsorted(group_state, np.arange(4)).astype(np.int64)
    mode_group_count = np.bincount(group_state, minlength=4).astype(np.int64)
    return _Layout(order, np.ascontiguousarray(bank.probs[order]), state_start, state_count, group_start,
                   group_count, mode_group_start, mode_group_count, persistent)


def _cum(problem: CBMProblem) -> np.ndarray:
    cum = np.cumsum(problem.transition, axis=1)
    cum[:, -1] = 1.0
    return np.ascontiguousarray(cum)


def _thr(cum: np.ndarray) -> np.ndarray:
    return K.thresholds(cum)


def _keys(seed: Any, n_chunks: int) -> np.ndarray:
    return np.array([c.generate_state(2, np.uint64) for c in spawn(seed, n_chunks)], dtype=np.uint64).reshape(-1, 2)


#: Most cycles one evaluation simulates: about ten minutes of one policy on two cores (1.1e7-1.7e7
#: cycles/s, benchmarks/bench_montecarlo.py) and 2.4 MB of chunk keys; a larger request is refused.
MAX_CYCLES = 10**10
#: Chunks per compiled call: between calls the evaluator reports progress and sees Ctrl-C.
BATCH = 64


def _check_cycles(cycles: Any) -> int:
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 2:
        raise InputError("cycles", cycles, "must be an integer >= 2")
    if cycles > MAX_CYCLES:
        raise InputError("cycles", cycles, f"more than the limit of {MAX_CYCLES:.0e} cycles per evaluation "
                         "(about ten minutes of one policy on two cores)")
    return int(cycles)


def _check_truncated(name: str, sums: np.ndarray) -> None:
    """Refuse a run in which a cycle reached the kernels' step cap (it would bias the estimate)."""
    if sums[9] > 0:
        raise SolverError(f"{name}: {int(sums[9])} simulated cycle(s) reached {K.MAX_STEPS:.0e} steps without a "
                          "renewal; the policy (or the chain) practically never renews")


def engine_of(policy: Any) -> str:
    """``"tables"``, ``"hook"`` or ``"python"``: how :func:`evaluate_mc` runs ``policy``."""
    if hasattr(policy, "tables"):
        return "tables"
    if hasattr(policy, "mc_kernel"):
        return "hook"
    return "python"


def _setup(problem, policy, bank, persistent):
    b = policy_bank(policy, bank)
    persistent = bool(persistent) and not policy_uses_true_state(policy)
    return _layout(b, persistent), _cum(problem)


def _layout_args(lay: _Layout) -> tuple:
    return (lay.persistent, lay.state_start, lay.state_count, lay.group_start, lay.group_count,
            lay.mode_group_start, lay.mode_group_count)


def _table_arrays(policy, lay: _Layout) -> tuple:
    tab = policy.tables(lay.probs)
    return (np.ascontiguousarray(tab.age_actions, dtype=np.int64), bool(tab.cyclic),
            np.ascontiguousarray(tab.row_actions, dtype=np.int64))


# ---------------------------------------------------------------------- the Python reference path
def _python_cycle(policy: Any, ck: int, cum: np.ndarray, lay: _Layout,
                  max_steps: int = K.MAX_STEPS) -> tuple[int, int, int]:
    """One cycle through the Policy protocol, with the kernels' streams (bit-identical draws)."""
    info = policy.initial_info()
    s, g, n_in, t = 0, -1, 0, 0
    while True:
        t += 1
        if t >= max_steps:
            return t, n_in, 2  # truncated, as in the kernels
        h = K.py_draw(ck, 2 * t)
        u = K.py_hi_uniform(h)
        s_new = 0
        while s_new < 4 and u >= cum[s, s_new]:
            s_new += 1
        if s_new == State.F:
            return t, n_in, 1
        if lay.persistent and s_new != s and s_new > 0:
            h2 = K.py_draw(ck, 2 * t + 1)
            g = int(lay.mode_group_start[s_new]) + K.py_lo_index(h2, int(lay.mode_group_count[s_new]))
        s = s_new
        if lay.persistent and s > 0:
            r = int(lay.group_start[g]) + K.py_lo_index(h, int(lay.group_count[g]))
        else:
            r = int(lay.state_start[s]) + K.py_lo_index(h, int(lay.state_count[s]))
        posterior = lay.probs[r]
        a = Action(policy.action(info, posterior))
        if a == Action.PM:
            return t, n_in, 0
        revealed = None
        if a == Action.IN:
            n_in += 1
            if s > 0:
                return t, n_in, 0
            revealed = State.H
        elif a == Action.IN_PM:
            return t, n_in + 1, 0
        info = policy.update(info, a, posterior, revealed)


def _python_cycles(policy, keys, n, cum, lay, progress: bool = False) -> np.ndarray:
    out = np.empty((n, 3), dtype=np.int64)
    k0 = [int(k) for k in keys[:, 0]]
    k1 = [int(k) for k in keys[:, 1]]
    for j in progress_bar(range(n), enabled=progress, desc=policy.name, mininterval=0.5):
        k, i = divmod(j, CHUNK)
        out[j] = _python_cycle(policy, K.py_cycle_key(k0[k], k1[k], i), cum, lay)
    return out


def _sums_of_cycles(cycles: np.ndarray, problem: CBMProblem) -> np.ndarray:
    length, n_in, cm = (cycles[:, j].astype(float) for j in range(3))
    c = problem.c_i * n_in + np.where(cm > 0, problem.c_c, problem.c_p)
    trunc = cm == 2
    return np.array([len(length), length.sum(), (length**2).sum(), c.sum(), (c**2).sum(), (c * length).sum(),
                     n_in.sum(), (n_in**2).sum(), cm[~trunc].sum(), trunc.sum()])


# ---------------------------------------------------------------------- public API
def simulate_cycles(
    problem: CBMProblem,
    policy: Any,
    bank: PosteriorBank | None = None,
    cycles: int = 10_000,
    seed: Any = 0,
    persistent: bool = False,
    engine: str = "auto",
) -> np.ndarray:
    """Per-cycle results ``(cycles, 3)`` int64: length, inspections, corrective (0/1).

    ``engine``: ``"auto"`` (as :func:`evaluate_mc`), ``"tables"``, ``"hook"`` or ``"python"`` (the
    reference path over the Policy protocol; any policy). Same seed, same cycles for every engine.
    """
    n = _check_cycles(cycles)
    lay, cum = _setup(problem, policy, bank, persistent)
    keys = _keys(seed, -(-n // CHUNK))
    engine = engine_of(policy) if engine == "auto" else engine
    if engine == "tables":
        ages, cyclic, rows = _table_arrays(policy, lay)
        length, n_in, cm = K.table_cycles(keys, CHUNK, n, _thr(cum), ages, cyclic, rows, *_layout_args(lay))
        return np.column_stack([length, n_in, cm])
    if engine == "hook":
        return np.vstack([_hook_run(policy, keys[k], min(CHUNK, n - k * CHUNK), problem, cum, lay, True)[1]
                          for k in range(len(keys))])
    if engine == "python":
        return _python_cycles(policy, keys, n, cum, lay)
    raise InputError("engine", engine, "must be auto, tables, hook or python")


def _hook_run(policy, key, n, problem, cum, lay, per_cycle):
    kern = policy.mc_kernel(lay.probs)
    mem = np.zeros(max(int(kern.mem_size), 1))
    costs = np.array([problem.c_i, problem.c_p, problem.c_c])
    return K.hook_chunk(key[0], key[1], n, costs, _thr(cum), *_layout_args(lay), kern.init, kern.act, kern.update,
                        tuple(kern.params), mem, per_cycle)


def evaluate_mc(
    problem: CBMProblem,
    policy: Any,
    bank: PosteriorBank | None = None,
    cycles: int = DEFAULT_CYCLES,
    seed: Any = 0,
    persistent: bool = False,
    progress: bool = False,
) -> MCEvaluation:
    """Monte Carlo estimate of the cost rate (95 % delta-method CI), ECC, ECL and events per cycle.

    Parameters
    ----------
    problem, policy, bank, persistent:
        As :func:`~cbm_pomdp.evaluation.exact.evaluate_exact`; any Policy works (see the engines above).
    cycles:
        Number of simulated renewal cycles (>= 2).
    seed:
        Seed of the streams; the same seed gives the same cycles to every policy (CRN). Pass an int or
        a ``SeedSequence`` for CRN across calls: a ``Generator`` is consumed, so each call differs.
    progress:
        tqdm progress bar on stderr (chunks, or cycles on the Python path).
    """
    n = _check_cycles(cycles)
    lay, cum = _setup(problem, policy, bank, persistent)
    n_chunks = -(-n // CHUNK)
    keys = _keys(seed, n_chunks)
    costs = np.array([problem.c_i, problem.c_p, problem.c_c])
    engine = engine_of(policy)
    if engine == "tables":
        ages, cyclic, rows = _table_arrays(policy, lay)
        thr, layout = _thr(cum), _layout_args(lay)
        # BATCH chunks per compiled (parallel) call, so that progress shows and Ctrl-C is seen in between;
        # the per-chunk sums are stacked and summed once, as in one call (bit-identical for any batching)
        parts = [K.table_chunks(keys[k0:k0 + BATCH], CHUNK, n - k0 * CHUNK, costs, thr, ages, cyclic, rows, *layout)
                 for k0 in _progress(range(0, n_chunks, BATCH), policy.name, progress)]
        sums = np.vstack(parts).sum(axis=0)
    elif engine == "hook":
        sums = np.zeros(K.N_SUMS)
        for k in _progress(range(n_chunks), policy.name, progress):
            sums = sums + _hook_run(policy, keys[k], min(CHUNK, n - k * CHUNK), problem, cum, lay, False)[0]
    else:
        sums = _sums_of_cycles(_python_cycles(policy, keys, n, cum, lay, progress), problem)
    _check_truncated(policy.name, sums)
    return _from_sums(policy.name, sums)


def _progress(it: range, name: str, progress: bool):
    return progress_bar(it, enabled=progress, desc=name)


def _from_sums(name: str, sums: np.ndarray) -> MCEvaluation:
    n, sl, sll, sc, scc, scl, si, sii, scm = (float(x) for x in sums[:9])
    ecl, ecc, insp, cm = sl / n, sc / n, si / n, scm / n
    rate = sc / sl
    # delta method: Var(C - R L) with the sample moments (n - 1 in the denominator)
    var_d = max(scc - 2.0 * rate * scl + rate * rate * sll, 0.0) / (n - 1)
    hw_rate = Z95 * math.sqrt(var_d / n) / ecl
    hw_ecc = Z95 * math.sqrt(max(scc - n * ecc * ecc, 0.0) / (n - 1) / n)
    hw_ecl = Z95 * math.sqrt(max(sll - n * ecl * ecl, 0.0) / (n - 1) / n)
    return MCEvaluation(
        name, "mc", rate, ecc, ecl, insp, 1.0 - cm, cm,
        status=Status.CONVERGED, cycles=int(n), cost_rate_est=Estimate(rate, hw_rate, 0.95, int(n)),
        ecc_est=Estimate(ecc, hw_ecc, 0.95, int(n)), ecl_est=Estimate(ecl, hw_ecl, 0.95, int(n)),
    )
