"""Monte Carlo renewal-reward evaluation with common random numbers.

Estimator. Cycles ``i = 1..n`` are i.i.d. renewal cycles with cost ``C_i`` and length ``L_i``; the
cost rate is estimated by the ratio ``R = sum C / sum L``. Its 95 % confidence interval comes from
the delta method: ``Var(R) ~ Var(C - R L) / (n mean(L)^2)``, half-width ``1.96 sqrt(Var(R))``.
ECC, ECL and the event counts are plain means with normal half-widths. Discounted problems: with
``C_gamma`` the discounted cost of a cycle and ``D = gamma^L``, ``V = mean(C_gamma) / (1 - mean(D))``,
``Var(V) ~ Var(C_gamma + V D) / (n (1 - mean(D))^2)``.

Random numbers. Cycle ``i`` belongs to chunk ``i // CHUNK`` (``CHUNK = 65536`` cycles, fixed); chunk
``k`` draws its 128-bit key from the ``k``-th child of :func:`cbm_common.spawn` of the seed, and each
cycle has its own counter-based stream (:mod:`cbm_pomdp.evaluation._mc_kernels`): step ``t`` of cycle ``i`` uses
the same uniforms for every policy (common random numbers: the same degradation path, the same bank
rows, the same defect), whatever the number of threads, and the first ``n`` cycles of a longer run
are the ``n`` cycles of a shorter one. Chunks are summed in their order, so results are bit-identical
for any number of numba threads.

Engines (chosen per policy):

* ``tables``: policies with :meth:`~cbm_pomdp.policies.heuristics.PolicyTables` (TBR, TBI, CBR0-2, RTF,
  Oracle) on any chain (per-state costs, operating costs, imperfect inspection, weighted banks,
  discounting) run in one compiled loop (:func:`~cbm_pomdp.evaluation._mc_kernels.table_chunks`, parallel
  over chunks).
* ``hook``: a policy with memory may supply its own compiled decision functions through
  ``policy.mc_kernel(probs) -> MCKernel`` (below); the evaluator runs the environment loop (same
  streams, same timing) and calls them. This is how the POMDP belief policy runs fast.
* ``python``: any other :class:`~cbm_pomdp.protocols.Policy` runs through the protocol, one cycle
  at a time in Python (slow; the reference the kernels are tested against).

The ``mc_kernel`` hook
----------------------
``policy.mc_kernel(probs)`` receives the bound bank's posteriors ``probs`` ``(N, n_labels)`` *in the
evaluator's row order* (row indices ``r`` below refer to it) and returns :class:`MCKernel` ``(init, act,
update, params, mem_size)`` with three ``numba.njit`` functions::

    init(mem, params) -> None                       # renewal: reset memory (e.g. belief = e_new)
    act(mem, r, params) -> int                      # Action value for this step's row r
    update(mem, action, r, revealed, params) -> None  # called only if the cycle goes on;
                                                      # revealed = 0 after a clean IN, else -1
                                                      # (imperfect inspection: a clean report does
                                                      # not prove the new state; the policy's update
                                                      # applies detect itself)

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
from cbm_pomdp.evaluation import DEFAULT_CYCLES
from cbm_pomdp.evaluation import _mc_kernels as K
from cbm_pomdp.evaluation.exact import Evaluation, policy_bank, policy_uses_true_state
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
Z95 = 1.959963984540054


@dataclass(frozen=True)
class MCEvaluation(Evaluation):
    """An :class:`~cbm_pomdp.evaluation.exact.Evaluation` estimated from ``cycles`` simulated cycles.

    The float fields are the point estimates; ``cost_rate_est``, ``ecc_est``, ``ecl_est`` and
    ``value_est`` (the objective: the cost rate, or the discounted value ``V``) are their
    :class:`~cbm_pomdp.results.Estimate` with the 95 % half-width (delta method for the ratios).
    """

    cycles: int = 0
    cost_rate_est: Estimate = Estimate(math.nan, math.nan)
    ecc_est: Estimate = Estimate(math.nan, math.nan)
    ecl_est: Estimate = Estimate(math.nan, math.nan)
    value_est: Estimate = Estimate(math.nan, math.nan)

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

    @property
    def value_half_width(self) -> float:
        return self.value_est.half_width

    def to_dict(self) -> dict[str, Any]:
        """:meth:`Evaluation.to_dict`, then ``cycles``, ``cost_rate_ci95`` and, discounted, ``value_ci95``."""
        d = super().to_dict()
        d["cycles"] = self.cycles
        d["cost_rate_ci95"] = [self.cost_rate_ci95[0], self.cost_rate_ci95[1]]
        if self.objective == "discounted":
            d["value_ci95"] = [self.value_est.lo, self.value_est.hi]
        return d

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in the cost-rate interval."""
        return self.cost_rate_ci95[0] <= value <= self.cost_rate_ci95[1]


# ---------------------------------------------------------------------- inputs for the kernels
@dataclass(frozen=True, eq=False)
class _Layout:
    """Bank rows sorted by (state, defect), the index arrays of :mod:`_mc_kernels`, and what the
    environment needs of the problem (the detection thresholds; the costs are :func:`_costs`)."""

    order: np.ndarray
    probs: np.ndarray
    state_start: np.ndarray
    state_count: np.ndarray
    group_start: np.ndarray
    group_count: np.ndarray
    mode_group_start: np.ndarray
    mode_group_count: np.ndarray
    persistent: bool
    weighted: bool
    row_thr_state: np.ndarray
    row_thr_group: np.ndarray
    group_thr: np.ndarray
    det_thr: np.ndarray
    bank: PosteriorBank
    problem: CBMProblem


def _segment_thresholds(w: np.ndarray, start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Cumulative thresholds of the weights ``w`` within each segment (normalised there; the last entry of a
    segment is ``2**32``, so a draw always lands inside it)."""
    out = np.zeros(len(w))
    for a, c in zip(start.tolist(), count.tolist(), strict=True):
        if c:
            seg = np.cumsum(w[a:a + c])
            out[a:a + c] = seg / seg[-1] if seg[-1] > 0 else np.arange(1, c + 1) / c
            out[a + c - 1] = 1.0
    return K.thresholds(out)


def _layout(bank: PosteriorBank, persistent: bool, problem: CBMProblem) -> _Layout:
    m = problem.n_alive
    if persistent:
        bank.require_defects()
        ids = np.where(bank.states > 0, bank.defect_ids, -1)
    else:
        ids = np.full(bank.n, -1)
    order = np.lexsort((ids, bank.states))
    st, di = bank.states[order], ids[order]
    state_start = np.searchsorted(st, np.arange(m)).astype(np.int64)
    state_count = np.bincount(st, minlength=m).astype(np.int64)
    key = st * (int(di.max()) + 2) + (di + 1)
    change = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    group_start = change.astype(np.int64)
    group_count = np.diff(np.r_[change, len(st)]).astype(np.int64)
    group_state = st[change]
    mode_group_start = np.searchsorted(group_state, np.arange(m)).astype(np.int64)
    mode_group_count = np.bincount(group_state, minlength=m).astype(np.int64)
    weighted = bank.weights is not None
    if weighted:
        w = bank.weights[order]
        gw = np.add.reduceat(w, group_start)  # a defect's total weight (its state's weights sum to 1)
        thr = (_segment_thresholds(w, state_start, state_count), _segment_thresholds(w, group_start, group_count),
               _segment_thresholds(gw, mode_group_start, mode_group_count))
    else:
        thr = (np.zeros(1, np.uint64),) * 3  # unused: uniform draws
    return _Layout(order, np.ascontiguousarray(bank.probs[order]), state_start, state_count, group_start,
                   group_count, mode_group_start, mode_group_count, persistent, weighted, *thr,
                   K.thresholds(problem.detection), bank, problem)


def _cum(problem: CBMProblem) -> np.ndarray:
    """``(m, m+1)`` cumulative transition rows of the non-failed states (last column failure, exactly 1)."""
    cum = np.cumsum(problem.Pa, axis=1)
    cum[:, -1] = 1.0
    return np.ascontiguousarray(cum)


def _thr(cum: np.ndarray) -> np.ndarray:
    return K.thresholds(cum)


def _costs(problem: CBMProblem) -> tuple:
    """The kernels' ``costs``: ``(c_i, c_c, gamma (0 for the average cost), cp (m,), op (m,))``."""
    return (float(problem.c_i), float(problem.c_c), float(problem.discount or 0.0),
            np.ascontiguousarray(problem.c_p, dtype=float), np.ascontiguousarray(problem.operating, dtype=float))


def _keys(seed: Any, n_chunks: int) -> np.ndarray:
    return np.array([c.generate_state(2, np.uint64) for c in spawn(seed, n_chunks)], dtype=np.uint64).reshape(-1, 2)


#: Most cycles one evaluation simulates: a few minutes of one policy on two cores (table kernels 1.3e7-5e7
#: cycles/s per core, benchmarks/bench_montecarlo.py) and 2.4 MB of chunk keys; a larger request is refused.
MAX_CYCLES = 10**10
#: Chunks per compiled call: between calls the evaluator reports progress and sees Ctrl-C.
BATCH = 64


def _check_cycles(cycles: Any) -> int:
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 2:
        raise InputError("cycles", cycles, "must be an integer >= 2")
    if cycles > MAX_CYCLES:
        raise InputError("cycles", cycles, f"more than the limit of {MAX_CYCLES:.0e} cycles per evaluation "
                         "(minutes of one policy on two cores)")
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
    b = policy_bank(policy, bank, problem)
    persistent = bool(persistent) and not policy_uses_true_state(policy)
    return _layout(b, persistent, problem), _cum(problem)


def _layout_args(lay: _Layout) -> tuple:
    return (lay.persistent, lay.weighted, lay.state_start, lay.state_count, lay.group_start, lay.group_count,
            lay.mode_group_start, lay.mode_group_count, lay.row_thr_state, lay.row_thr_group, lay.group_thr,
            lay.det_thr)


def _table_arrays(policy, lay: _Layout) -> tuple:
    tab = policy.tables(lay.bank, lay.problem)
    return (np.ascontiguousarray(tab.age_actions, dtype=np.int64), bool(tab.cyclic),
            np.ascontiguousarray(np.asarray(tab.row_actions)[lay.order], dtype=np.int64))


# ---------------------------------------------------------------------- the Python reference path
def _py_pick(lo: int, start: int, count: int, weighted: bool, thr: np.ndarray) -> int:
    if not weighted:
        return start + K.py_lo_index(lo, count)
    return start + int(np.searchsorted(thr[start:start + count], lo, side="right"))


def _python_cycle(policy: Any, ck: int, cum: np.ndarray, lay: _Layout, costs: tuple,
                  max_steps: int = K.MAX_STEPS) -> tuple:
    """One cycle through the Policy protocol, with the kernels' streams and costs (bit-identical draws).

    Returns ``(length, inspections, cm, cost, operating, cost_gamma, gamma^length)`` as the kernels."""
    c_i, c_c, gamma, cp, op = costs
    m = cum.shape[0]
    act = policy.action
    if hasattr(policy, "tables"):  # a table policy reads the bank's label roles (and the oracle the problem)
        def act(info, p, _a=policy.action):
            return _a(info, p, bank=lay.bank, problem=lay.problem)
    info = policy.initial_info()
    s, g, n_in, t, c_op, c_g = 0, -1, 0, 0, 0.0, 0.0
    w = 1.0 if gamma > 0 else 0.0  # gamma^(t-1); no discounted sums for the average cost (as the kernels)
    while True:
        t += 1
        if t >= max_steps:
            return t, n_in, 2, 0.0, 0.0, 0.0, 0.0  # truncated, as in the kernels
        h = K.py_draw(ck, 2 * t)
        u = K.py_hi_uniform(h)
        s_new = 0
        while s_new < m and u >= cum[s, s_new]:
            s_new += 1
        if s_new == m:
            return t, n_in, 1, c_i * n_in + c_c + c_op, c_op, c_g + w * c_c, w * gamma
        if lay.persistent and s_new != s and s_new > 0:
            h2 = K.py_draw(ck, 2 * t + 1)
            g = _py_pick(h2 & 0xFFFFFFFF, int(lay.mode_group_start[s_new]), int(lay.mode_group_count[s_new]),
                         lay.weighted, lay.group_thr)
        s = s_new
        c_op += op[s]
        c_g += w * op[s]
        if lay.persistent and s > 0:
            r = _py_pick(h & 0xFFFFFFFF, int(lay.group_start[g]), int(lay.group_count[g]), lay.weighted,
                         lay.row_thr_group)
        else:
            r = _py_pick(h & 0xFFFFFFFF, int(lay.state_start[s]), int(lay.state_count[s]), lay.weighted,
                         lay.row_thr_state)
        posterior = lay.probs[r]
        a = Action(act(info, posterior))
        revealed = None
        if a == Action.PM:
            return t, n_in, 0, c_i * n_in + cp[s] + c_op, c_op, c_g + w * cp[s], w * gamma
        if a in (Action.IN, Action.IN_PM):
            n_in += 1
            c_g += w * c_i
            d = int(lay.det_thr[s])
            found = d >= 1 << 32 or (d > 0 and (K.py_draw(ck, 2 * t + 1) >> 32) < d)
            if a == Action.IN_PM or found:
                return t, n_in, 0, c_i * n_in + cp[s] + c_op, c_op, c_g + w * cp[s], w * gamma
            revealed = State.H
        info = policy.update(info, a, posterior, revealed)
        w *= gamma


def _python_cycles(policy, keys, n, cum, lay, costs, progress: bool = False) -> np.ndarray:
    """``(n, 7)`` float per-cycle results of :func:`_python_cycle`."""
    out = np.empty((n, 7))
    k0 = [int(k) for k in keys[:, 0]]
    k1 = [int(k) for k in keys[:, 1]]
    for j in progress_bar(range(n), enabled=progress, desc=policy.name, mininterval=0.5):
        k, i = divmod(j, CHUNK)
        out[j] = _python_cycle(policy, K.py_cycle_key(k0[k], k1[k], i), cum, lay, costs)
    return out


def _sums_of_cycles(cycles: np.ndarray) -> np.ndarray:
    """The kernels' sums (``N_SUMS``) of per-cycle results ``(n, 7)``."""
    trunc = cycles[:, 2] == 2
    length, n_in, cm, c, c_op, c_g, d = (cycles[~trunc, j] for j in range(7))
    return np.array([len(length), length.sum(), (length**2).sum(), c.sum(), (c**2).sum(), (c * length).sum(),
                     n_in.sum(), (n_in**2).sum(), cm.sum(), trunc.sum(), c_op.sum(), c_g.sum(), (c_g**2).sum(),
                     d.sum(), (d**2).sum(), (c_g * d).sum()])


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
        return _python_cycles(policy, keys, n, cum, lay, _costs(problem))[:, :3].astype(np.int64)
    raise InputError("engine", engine, "must be auto, tables, hook or python")


def _hook_run(policy, key, n, problem, cum, lay, per_cycle):
    kern = policy.mc_kernel(lay.probs)
    mem = np.zeros(max(int(kern.mem_size), 1))
    return K.hook_chunk(key[0], key[1], n, _costs(problem), _thr(cum), *_layout_args(lay), kern.init, kern.act,
                        kern.update, tuple(kern.params), mem, per_cycle)


def evaluate_mc(
    problem: CBMProblem,
    policy: Any,
    bank: PosteriorBank | None = None,
    cycles: int = DEFAULT_CYCLES,
    seed: Any = 0,
    persistent: bool = False,
    progress: bool = False,
) -> MCEvaluation:
    """Monte Carlo estimate of the cost rate (95 % delta-method CI), ECC, ECL, events per cycle and,
    for a discounted problem, the discounted value ``V`` (its own delta-method CI).

    Parameters
    ----------
    problem, policy, bank, persistent:
        As :func:`~cbm_pomdp.evaluation.exact.evaluate_exact` (the bank is bound to the problem here if
        it is not yet); any Policy works (see the engines above).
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
    costs = _costs(problem)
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
        sums = _sums_of_cycles(_python_cycles(policy, keys, n, cum, lay, costs, progress))
    _check_truncated(policy.name, sums)
    return _from_sums(policy.name, sums, problem)


def _progress(it: range, name: str, progress: bool):
    return progress_bar(it, enabled=progress, desc=name)


def _from_sums(name: str, sums: np.ndarray, problem: CBMProblem) -> MCEvaluation:
    n, sl, sll, sc, scc, scl, si, sii, scm = (float(x) for x in sums[:9])
    ecl, ecc, insp, cm = sl / n, sc / n, si / n, scm / n
    rate = sc / sl
    # delta method: Var(C - R L) with the sample moments (n - 1 in the denominator)
    var_d = max(scc - 2.0 * rate * scl + rate * rate * sll, 0.0) / (n - 1)
    hw_rate = Z95 * math.sqrt(var_d / n) / ecl
    hw_ecc = Z95 * math.sqrt(max(scc - n * ecc * ecc, 0.0) / (n - 1) / n)
    hw_ecl = Z95 * math.sqrt(max(sll - n * ecl * ecl, 0.0) / (n - 1) / n)
    rate_est = Estimate(rate, hw_rate, 0.95, int(n))
    extra: dict[str, Any] = {"value_est": rate_est}
    if problem.discount is not None:
        sg, sgg, sd, sdd, sgd = (float(x) for x in sums[11:16])
        a, b = sg / n, sd / n
        v = a / (1.0 - b)
        # delta method for V = E[C_g] / (1 - E[D]): Var(C_g + V D) / (n (1 - E[D])^2)
        var_v = max(sgg + 2.0 * v * sgd + v * v * sdd - n * (a + v * b) ** 2, 0.0) / (n - 1)
        extra = {"objective": "discounted", "discount": problem.discount, "value": v, "ecc_discounted": a,
                 "end_discount": b, "value_est": Estimate(v, Z95 * math.sqrt(var_v / n) / (1.0 - b), 0.95, int(n))}
    return MCEvaluation(
        name, "mc", rate, ecc, ecl, insp, 1.0 - cm, cm,
        status=Status.CONVERGED, operating=float(sums[10]) / n, cycles=int(n), cost_rate_est=rate_est,
        ecc_est=Estimate(ecc, hw_ecc, 0.95, int(n)), ecl_est=Estimate(ecl, hw_ecl, 0.95, int(n)), **extra,
    )
