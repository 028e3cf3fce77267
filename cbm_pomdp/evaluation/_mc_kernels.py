"""Compiled (numba) cycle kernels of the Monte Carlo evaluator, for any maintenance chain; no validation here.

Random streams (why not numpy's generators): common random numbers across policies and results
independent of chunking and threads need a stream *per cycle* that a compiled loop can open in O(1).
numba's ``np.random`` inside ``@njit`` is one global Mersenne Twister per thread, and numpy's
Philox/PCG bit generators cannot be called from a numba kernel, so each cycle gets a counter-based
stream: a splitmix64 sequence (Steele, Lea and Flood 2014) started at a 64-bit cycle key,

    key(cycle) = mix64(key0 + cycle * G) ^ key1,     draw(n) = mix64(key(cycle) + n * G),

with ``G = 0x9E3779B97F4A7C15``, ``mix64`` the splitmix64 finaliser and ``(key0, key1)`` the chunk's
key from :func:`cbm_common.spawn` (see :mod:`cbm_pomdp.evaluation.montecarlo`). Step ``t`` (1-based) uses

* ``draw(2 t)``: its high 32 bits give the uniform of the Markov move, its low 32 bits the bank row
  (uniform: multiply-shift ``(lo * count) >> 32``; weighted: the first row whose cumulative weight
  threshold exceeds ``lo``);
* ``draw(2 t + 1)``: its low 32 bits pick the defect on entering a degraded state in the
  defect-persistent mode, its high 32 bits decide an imperfect inspection (a defect is reported iff
  ``hi < ceil(detect[s] 2**32)``; drawn only when ``0 < detect[s] < 1``).

The paper's case (uniform rows, perfect inspection) reads exactly the stream positions it read before
the general model; the new draws use positions it never reads. So the same cycle index sees the same
path and the same rows for every policy compared, until the policies' cycles end.

States: ``0..m-1`` the non-failed states (0 = new), ``m`` failure (every failed state merged). A move
from ``s`` counts the thresholds ``thr[s, 0..m-1]`` (``ceil(cumsum(Pa[s]) 2**32)``) that the high 32
bits pass (:func:`thresholds`).

Bank layout: rows sorted by (state, defect); ``state_start/state_count`` (m,) index each state's
rows, ``group_start/group_count`` each defect's rows, ``mode_group_start/mode_group_count`` (m,)
each degraded state's defects (entry 0 unused). Weighted banks add the cumulative thresholds
``row_thr_state`` (within each state), ``row_thr_group`` (within each defect) and ``group_thr`` (the
defects within each state, by total weight); unweighted banks draw uniformly and ignore them.

Costs (``costs = (c_i, c_c, gamma, cp, op)``): a cycle costs ``c_i`` per inspection, ``op[s]`` per step
spent in a non-failed state ``s`` (after the move) and ends with ``cp[s]`` (PM in ``s``; an inspection
that reports a defect included) or ``c_c`` (failure): ``C = c_i * inspections + end + operating``, the
paper's ``C_I * inspections + C_P or C_C`` when there is no operating cost. ``gamma > 0``: also the
discounted cost ``C_gamma`` (step ``t`` weighted ``gamma^(t-1)``) and ``gamma^L``.

Compiled variants: :func:`table_chunks` picks, in Python, a kernel compiled for the problem's flags
(:func:`variant`: defect-persistent, weighted bank, imperfect inspection, operating costs, discounting) with
the flags as compile-time constants, so that the paper's case (none of them) runs a step loop without their
branches and a cycle loop without their sums; every variant is the same source (the inlined
``_table_cycle`` and ``_table_chunk``), compiled on first use and cached on disk by numba. A cycle has one
exit (the loop breaks with its end cost), which keeps the inlined loop small.

Step cap: a cycle that reaches ``max_steps`` steps (default :data:`MAX_STEPS`) ends there and is counted in
column ``TRUNCATED``; the evaluator refuses such a result (never a hang, never a silent bias). With the
problem's cap on the expected cycle length (``cbm_pomdp.model.MAX_EXPECTED_CYCLE``) it is not reached
in practice: a geometric tail with mean 1e6 steps exceeds 1e9 steps with probability ``e**-1000``.

Sums returned per chunk (``N_SUMS`` columns): n, L, L^2, C, C^2, C L, IN, IN^2, CM, TRUNCATED, OP,
C_gamma, C_gamma^2, gamma^L, gamma^2L, C_gamma gamma^L (the last five 0 for the average cost).
"""

from __future__ import annotations

import functools

import numba
import numpy as np

__all__ = [
    "MAX_STEPS",
    "N_SUMS",
    "cycle_key",
    "draw",
    "hook_chunk",
    "mix64",
    "py_cycle_key",
    "py_draw",
    "table_chunks",
    "table_cycles",
    "thresholds",
    "variant",
]

G = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
MASK32 = np.uint64(0xFFFFFFFF)
S30, S27, S31, S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)
INV32 = 2.0**-32
N_SUMS = 16
#: Steps after which a simulated cycle is cut (and the run refused): the loops' guarantee to end.
MAX_STEPS = 1_000_000_000
NONE, PM, IN, IN_PM = 0, 1, 2, 3
TWO32 = np.uint64(1 << 32)

_M64 = (1 << 64) - 1


# ---------------------------------------------------------------------- streams (compiled and Python)
@numba.njit(inline="always", cache=True)
def mix64(z):
    z = (z ^ (z >> S30)) * M1
    z = (z ^ (z >> S27)) * M2
    return z ^ (z >> S31)


@numba.njit(inline="always", cache=True)
def cycle_key(key0, key1, cycle):
    return mix64(key0 + np.uint64(cycle) * G) ^ key1


@numba.njit(inline="always", cache=True)
def draw(ck, n):
    return mix64(ck + np.uint64(n) * G)


@numba.njit(inline="always", cache=True)
def lo_index(h, count):
    return np.int64(((h & MASK32) * np.uint64(count)) >> S32)


def _py_mix64(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def py_cycle_key(key0: int, key1: int, cycle: int) -> int:
    """Python twin of :func:`cycle_key` (bit-identical)."""
    return _py_mix64((key0 + cycle * 0x9E3779B97F4A7C15) & _M64) ^ key1


def py_draw(ck: int, n: int) -> int:
    """Python twin of :func:`draw` (bit-identical)."""
    return _py_mix64((ck + n * 0x9E3779B97F4A7C15) & _M64)


def py_hi_uniform(h: int) -> float:
    return float(h >> 32) * INV32


def py_lo_index(h: int, count: int) -> int:
    return ((h & 0xFFFFFFFF) * count) >> 32


# ---------------------------------------------------------------------- environment pieces
# ``bank`` below is the tuple ``(state_start, state_count, group_start, group_count, mode_group_start,
# mode_group_count, row_thr_state, row_thr_group, group_thr)`` of the module docstring's bank layout.
@numba.njit(inline="always", cache=True)
def pick_in(lo, start, count, weighted, cum_thr):
    """A row of the segment ``start..start+count-1`` from the low 32 bits ``lo``: uniform (multiply-shift)
    or, weighted, the first row whose cumulative threshold exceeds ``lo`` (binary search)."""
    if not weighted:
        return start + np.int64((lo * np.uint64(count)) >> S32)
    a = start
    b = start + count - 1
    while a < b:
        mid = (a + b) >> 1
        if lo < cum_thr[mid]:
            b = mid
        else:
            a = mid + 1
    return a


@numba.njit(inline="always", cache=True)
def pick_group(ck, t, s, weighted, bank):
    h2 = draw(ck, 2 * t + 1)
    return pick_in(h2 & MASK32, bank[4][s], bank[5][s], weighted, bank[8])


@numba.njit(inline="always", cache=True)
def pick_row(h, s, g, persistent, weighted, bank):
    if persistent and s > 0:
        return pick_in(h & MASK32, bank[2][g], bank[3][g], weighted, bank[7])
    return pick_in(h & MASK32, bank[0][s], bank[1][s], weighted, bank[6])


@numba.njit(inline="always", cache=True)
def reports_defect(ck, t, s, det_thr, imperfect):
    """Whether an inspection in state ``s`` in step ``t`` reports a defect. ``imperfect``: some state has
    ``0 < detect < 1`` (its outcome is the high bits of ``draw(2t+1)``); else no draw is made."""
    d = det_thr[s]
    if imperfect and d != 0 and d < TWO32:
        return (draw(ck, 2 * t + 1) >> S32) < d
    return d != 0


def thresholds(cum: np.ndarray) -> np.ndarray:
    """``ceil(cum * 2**32)`` as uint64: ``hi32 < thr`` iff ``hi32 * 2**-32 < cum`` exactly (any shape)."""
    return np.ascontiguousarray(np.ceil(np.asarray(cum) * 2.0**32).astype(np.uint64))


@numba.njit(inline="always", cache=True)
def move_int(thr, s, hi):
    """Next state from ``s`` given the high 32 bits ``hi`` of the step's draw (thresholds ``thr`` (m, m+1),
    see :func:`thresholds`): the number of the first ``m`` cumulative thresholds passed (``m`` = failure);
    unrolled and branch-free for ``m = 4`` (the paper's size), a scan that stops early otherwise."""
    m = thr.shape[0]
    if m == 4:  # the paper's size, unrolled (branch-free)
        return np.int64(hi >= thr[s, 0]) + np.int64(hi >= thr[s, 1]) + np.int64(hi >= thr[s, 2]) + np.int64(
            hi >= thr[s, 3])
    s_new = 0
    while s_new < m and hi >= thr[s, s_new]:  # thresholds are non-decreasing: stop at the first not passed
        s_new += 1
    return s_new


# ---------------------------------------------------------------------- table policies
# The flags ``persistent, weighted, imperfect, has_op, disc`` (see :func:`variant`) are arguments of the
# inlined loops below; :func:`table_chunks` compiles one kernel per combination with the flags as constants,
# so the compiler drops the branches (and the sums) of the features a problem does not use.
@numba.njit(inline="always", cache=True)
def _table_cycle(ck, thr, age_actions, cyclic, row_actions, bank, det_thr, c_i, c_c, gamma, cp, op, persistent,
                 weighted, imperfect, has_op, disc, max_steps):
    """``(length, inspections, cm, cost, operating, cost_gamma, gamma^length)``; ``cm`` 0 PM, 1 CM, 2 cut.
    ``op`` is read only if ``has_op``, ``gamma`` only if ``disc`` (else the last three are 0)."""
    m = thr.shape[0]
    L = age_actions.shape[0]
    s = 0
    g = -1
    ai = 0
    n_in = 0
    t = 0
    c_op = 0.0
    c_g = 0.0
    w = 1.0
    while True:
        t += 1
        if t >= max_steps:
            return t, n_in, 2, 0.0, 0.0, 0.0, 0.0  # truncated (see the module docstring)
        h = draw(ck, 2 * t)
        s_new = move_int(thr, s, h >> S32)
        if s_new == m:
            end = c_c
            break
        if persistent and s_new != s and s_new > 0:
            g = pick_group(ck, t, s_new, weighted, bank)
        s = s_new
        if has_op:
            c_op += op[s]
            if disc:
                c_g += w * op[s]
        act = age_actions[ai]
        if act == NONE:
            act = row_actions[pick_row(h, s, g, persistent, weighted, bank)]
        if act != NONE:
            if act == PM:
                end = cp[s]
                break
            n_in += 1
            if disc:
                c_g += w * c_i
            if act == IN_PM or reports_defect(ck, t, s, det_thr, imperfect):
                end = cp[s]
                break
        ai += 1
        if ai >= L:
            ai = 0 if cyclic else L - 1
        if disc:
            w *= gamma
    if disc:
        return t, n_in, np.int64(s_new == m), c_i * n_in + end + c_op, c_op, c_g + w * end, w * gamma
    return t, n_in, np.int64(s_new == m), c_i * n_in + end + c_op, c_op, 0.0, 0.0


@numba.njit(inline="always", cache=True)
def _table_chunk(out, key0, key1, n, costs, thr, age_actions, cyclic, row_actions, bank, det_thr, persistent,
                 weighted, imperfect, has_op, disc, max_steps):
    """The sums (module docstring) of cycles ``0..n-1`` of one chunk, written to ``out`` ``(N_SUMS,)``."""
    c_i, c_c, gamma, cp, op = costs
    # local accumulators (registers), in the order of the sums
    s_n = s_l = s_ll = s_c = s_cc = s_cl = s_i = s_ii = s_cm = s_tr = s_op = 0.0
    s_g = s_gg = s_d = s_dd = s_gd = 0.0
    for i in range(n):
        ck = cycle_key(key0, key1, i)
        length, n_in, cm, c, c_op, c_g, d = _table_cycle(
            ck, thr, age_actions, cyclic, row_actions, bank, det_thr, c_i, c_c, gamma, cp, op, persistent, weighted,
            imperfect, has_op, disc, max_steps)
        if cm == 2:
            s_tr += 1.0
            continue
        fl = np.float64(length)
        s_n += 1.0
        s_l += fl
        s_ll += fl * fl
        s_c += c
        s_cc += c * c
        s_cl += c * fl
        s_i += n_in
        s_ii += n_in * n_in
        s_cm += cm
        if has_op:
            s_op += c_op
        if disc:
            s_g += c_g
            s_gg += c_g * c_g
            s_d += d
            s_dd += d * d
            s_gd += c_g * d
    sums = (s_n, s_l, s_ll, s_c, s_cc, s_cl, s_i, s_ii, s_cm, s_tr, s_op, s_g, s_gg, s_d, s_dd, s_gd)
    for j in range(N_SUMS):
        out[j] = sums[j]


def variant(persistent: bool, weighted: bool, det_thr: np.ndarray, gamma: float, op: np.ndarray) -> tuple:
    """The flags ``(persistent, weighted, imperfect, has_op, disc)`` of a problem's table kernel:
    ``imperfect`` some ``0 < detect < 1``, ``has_op`` some operating cost not 0, ``disc`` ``gamma > 0``."""
    det_thr = np.asarray(det_thr)
    return (bool(persistent), bool(weighted), bool(np.any((det_thr > 0) & (det_thr < TWO32))),
            bool(np.any(np.asarray(op) != 0.0)), bool(gamma > 0.0))


@functools.cache
def _compiled_table_chunks(persistent: bool, weighted: bool, imperfect: bool, has_op: bool, disc: bool):
    """The parallel table kernel with the flags compiled in as constants (one per combination, cached)."""

    @numba.njit(parallel=True, cache=True)
    def run(keys, chunk, n_total, costs, thr, age_actions, cyclic, row_actions, bank, det_thr, max_steps):
        n_chunks = keys.shape[0]
        out = np.zeros((n_chunks, N_SUMS))
        for k in numba.prange(n_chunks):
            _table_chunk(out[k], keys[k, 0], keys[k, 1], min(chunk, n_total - k * chunk), costs, thr, age_actions,
                         cyclic, row_actions, bank, det_thr, persistent, weighted, imperfect, has_op, disc, max_steps)
        return out

    return run


def table_chunks(keys, chunk, n_total, costs, thr, age_actions, cyclic, row_actions, persistent, weighted,
                 state_start, state_count, group_start, group_count, mode_group_start, mode_group_count,
                 row_thr_state, row_thr_group, group_thr, det_thr, max_steps=MAX_STEPS):
    """Sums ``(n_chunks, N_SUMS)`` over cycles ``0..n_total-1``; chunk ``k`` holds cycles ``k*chunk..``."""
    bank = (state_start, state_count, group_start, group_count, mode_group_start, mode_group_count, row_thr_state,
            row_thr_group, group_thr)
    run = _compiled_table_chunks(*variant(persistent, weighted, det_thr, costs[2], costs[4]))
    return run(keys, chunk, n_total, costs, thr, age_actions, cyclic, row_actions, bank, det_thr, max_steps)


@numba.njit(cache=True)
def _table_cycles(keys, chunk, n_total, thr, age_actions, cyclic, row_actions, persistent, weighted, bank, det_thr,
                  max_steps):
    length = np.empty(n_total, dtype=np.int64)
    n_in = np.empty(n_total, dtype=np.int64)
    cm = np.empty(n_total, dtype=np.int64)
    zero = np.zeros(thr.shape[0])
    for j in range(n_total):
        k, i = j // chunk, j % chunk
        ck = cycle_key(keys[k, 0], keys[k, 1], i)
        r = _table_cycle(ck, thr, age_actions, cyclic, row_actions, bank, det_thr, 0.0, 0.0, 0.0, zero, zero,
                         persistent, weighted, True, False, False, max_steps)
        length[j], n_in[j], cm[j] = r[0], r[1], r[2]
    return length, n_in, cm


def table_cycles(keys, chunk, n_total, thr, age_actions, cyclic, row_actions, persistent, weighted, state_start,
                 state_count, group_start, group_count, mode_group_start, mode_group_count, row_thr_state,
                 row_thr_group, group_thr, det_thr, max_steps=MAX_STEPS):
    """Per-cycle ``(length, inspections, corrective)`` arrays ``(n_total,)`` (tests and diagnostics)."""
    bank = (state_start, state_count, group_start, group_count, mode_group_start, mode_group_count, row_thr_state,
            row_thr_group, group_thr)
    return _table_cycles(keys, chunk, n_total, thr, age_actions, cyclic, row_actions, persistent, weighted, bank,
                         det_thr, max_steps)


# ---------------------------------------------------------------------- policies with their own kernel
@numba.njit(cache=False)
def hook_chunk(key0, key1, n, costs, thr, persistent, weighted, state_start, state_count, group_start, group_count,
               mode_group_start, mode_group_count, row_thr_state, row_thr_group, group_thr, det_thr, init, act,
               update, params, mem, per_cycle, max_steps=MAX_STEPS):
    """One chunk of a policy with memory given by compiled ``init/act/update`` (see montecarlo).

    The environment is the table kernel's (same streams, timing and costs). Returns the sums
    ``(N_SUMS,)`` and, if ``per_cycle``, the ``(n, 3)`` per-cycle ``(length, inspections, corrective)``.
    """
    c_i, c_c, gamma, cp, op = costs
    bank = (state_start, state_count, group_start, group_count, mode_group_start, mode_group_count, row_thr_state,
            row_thr_group, group_thr)
    m = thr.shape[0]
    disc = gamma > 0.0
    out = np.zeros(N_SUMS)
    cycles = np.zeros((n if per_cycle else 0, 3), dtype=np.int64)
    for i in range(n):
        ck = cycle_key(key0, key1, i)
        init(mem, params)
        s = 0
        g = -1
        n_in = 0
        t = 0
        cm = 0
        c_op = 0.0
        c_g = 0.0
        w = 1.0
        end = 0.0
        while True:
            t += 1
            if t >= max_steps:
                cm = 2  # truncated
                break
            h = draw(ck, 2 * t)
            s_new = move_int(thr, s, h >> S32)
            if s_new == m:
                cm = 1
                end = c_c
                break
            if persistent and s_new != s and s_new > 0:
                g = pick_group(ck, t, s_new, weighted, bank)
            s = s_new
            c_op += op[s]
            if disc:
                c_g += w * op[s]
            r = pick_row(h, s, g, persistent, weighted, bank)
            a = act(mem, r, params)
            if a == PM:
                end = cp[s]
                break
            revealed = -1
            if a == IN or a == IN_PM:
                n_in += 1
                if disc:
                    c_g += w * c_i
                if a == IN_PM or reports_defect(ck, t, s, det_thr, True):
                    end = cp[s]
                    break
                revealed = 0
            update(mem, a, r, revealed, params)
            w *= gamma
        if disc and cm != 2:
            c_g += w * end
        _accumulate(out, t, n_in, cm, c_i * n_in + end + c_op, c_op, c_g, w * gamma, disc)
        if per_cycle:
            cycles[i, 0] = t
            cycles[i, 1] = n_in
            cycles[i, 2] = cm
    return out, cycles


@numba.njit(inline="always", cache=True)
def _accumulate(out, length, n_in, cm, c, c_op, c_g, d, disc):
    if cm == 2:
        out[9] += 1.0
        return
    fl = np.float64(length)
    out[0] += 1.0
    out[1] += fl
    out[2] += fl * fl
    out[3] += c
    out[4] += c * c
    out[5] += c * fl
    out[6] += n_in
    out[7] += n_in * n_in
    out[8] += cm
    out[10] += c_op
    if disc:
        out[11] += c_g
        out[12] += c_g * c_g
        out[13] += d
        out[14] += d * d
        out[15] += c_g * d
