"""Compiled (numba) cycle kernels of the Monte Carlo evaluator; no validation here.

Random streams (why not numpy's generators): common random numbers across policies and results
independent of chunking and threads need a stream *per cycle* that a compiled loop can open in O(1).
numba's ``np.random`` inside ``@njit`` is one global Mersenne Twister per thread, and numpy's
Philox/PCG bit generators cannot be called from a numba kernel, so each cycle gets a counter-based
stream: a splitmix64 sequence (Steele, Lea and Flood 2014) started at a 64-bit cycle key,

    key(cycle) = mix64(key0 + cycle * G) ^ key1,     draw(n) = mix64(key(cycle) + n * G),

with ``G = 0x9E3779B97F4A7C15``, ``mix64`` the splitmix64 finaliser and ``(key0, key1)`` the chunk's
key from :func:`cbm_common.spawn` (see :mod:`cbm_pomdp.evaluation.montecarlo`). Step ``t`` (1-based) uses
``draw(2 t)``: its high 32 bits give the uniform of the Markov move, its low 32 bits the bank row
(multiply-shift ``(lo * count) >> 32``). ``draw(2 t + 1)`` (low 32 bits) picks the defect at a fault
onset in the defect-persistent mode. So the same cycle index sees the same path and the same rows for
every policy compared, until the policies' cycles end.

Bank layout: rows sorted by (state, defect); ``state_start/state_count`` (4,) index each state's
rows, ``group_start/group_count`` each defect's rows, ``mode_group_start/mode_group_count`` (4,)
each fault mode's defects (entry 0 unused).

Per-cycle result: ``(length, inspections, corrective)``; the cost is
``C_I * inspections + C_P * (1 - corrective) + C_C * corrective``.

Step cap: a cycle that reaches ``max_steps`` steps (default :data:`MAX_STEPS`) ends there and is counted in the last sum
(``TRUNCATED``); the evaluator refuses such a result (never a hang, never a silent bias). With the
problem's cap on the expected cycle length (``cbm_pomdp.model.MAX_EXPECTED_CYCLE``) it is not reached
in practice: a geometric tail with mean 1e6 steps exceeds 1e9 steps with probability ``e**-1000``.

Sums returned per chunk (``N_SUMS`` columns): n, L, L^2, C, C^2, C L, IN, IN^2, CM, TRUNCATED.
"""

from __future__ import annotations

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
]

G = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
MASK32 = np.uint64(0xFFFFFFFF)
S30, S27, S31, S32 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(32)
INV32 = 2.0**-32
N_SUMS = 10
#: Steps after which a simulated cycle is cut (and the run refused): the loops' guarantee to end.
MAX_STEPS = 1_000_000_000
NONE, PM, IN, IN_PM = 0, 1, 2, 3
F = 4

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
@numba.njit(inline="always", cache=True)
def pick_group(ck, t, s, mode_group_start, mode_group_count):
    h2 = draw(ck, 2 * t + 1)
    return mode_group_start[s] + lo_index(h2, mode_group_count[s])


@numba.njit(inline="always", cache=True)
def pick_row(h, s, g, persistent, state_start, state_count, group_start, group_count):
    if persistent and s > 0:
        return group_start[g] + lo_index(h, group_count[g])
    return state_start[s] + lo_index(h, state_count[s])


# ---------------------------------------------------------------------- table policies
def thresholds(cum: np.ndarray) -> np.ndarray:
    """``(5, 5)`` uint64 ``ceil(cum * 2**32)``: ``hi32 < thr[s, j]`` iff ``hi32 * 2**-32 < cum[s, j]`` exactly."""
    return np.ascontiguousarray(np.ceil(cum * 2.0**32).astype(np.uint64))


@numba.njit(inline="always", cache=True)
def move_int(thr, s, hi):
    """Next state from ``s`` given the high 32 bits ``hi`` of the step's draw (thresholds ``thr``, see
    :func:`thresholds`): the number of cumulative thresholds passed, branch-free."""
    return np.int64(hi >= thr[s, 0]) + np.int64(hi >= thr[s, 1]) + np.int64(hi >= thr[s, 2]) + np.int64(
        hi >= thr[s, 3])


@numba.njit(inline="always", cache=True)
def _table_cycle(ck, thr, age_actions, cyclic, row_actions, persistent, state_start, state_count,
                 group_start, group_count, mode_group_start, mode_group_count, max_steps):
    L = age_actions.shape[0]
    s = 0
    g = -1
    ai = 0
    n_in = 0
    t = 0
    while True:
        t += 1
        if t >= max_steps:
            return t, n_in, 2  # truncated (see the module docstring)
        h = draw(ck, 2 * t)
        s_new = move_int(thr, s, h >> S32)
        if s_new == F:
            return t, n_in, 1
        if persistent and s_new != s and s_new > 0:
            g = pick_group(ck, t, s_new, mode_group_start, mode_group_count)
        s = s_new
        act = age_actions[ai]
        if act == NONE:
            act = row_actions[pick_row(h, s, g, persistent, state_start, state_count, group_start, group_count)]
        if act != NONE:
            if act == PM:
                return t, n_in, 0
            n_in += 1
            if act == IN_PM or s > 0:
                return t, n_in, 0
        ai += 1
        if ai >= L:
            ai = 0 if cyclic else L - 1


@numba.njit(inline="always", cache=True)
def _accumulate(out, length, n_in, cm, c_i, c_p, c_c):
    if cm == 2:
        out[9] += 1.0
        return
    c = c_i * n_in + (c_c if cm else c_p)
    out[0] += 1.0
    out[1] += length
    out[2] += length * length
    out[3] += c
    out[4] += c * c
    out[5] += c * length
    out[6] += n_in
    out[7] += n_in * n_in
    out[8] += cm


@numba.njit(cache=True)
def _table_chunk(key0, key1, n, c_i, c_p, c_c, thr, age_actions, cyclic, row_actions, persistent, state_start,
                 state_count, group_start, group_count, mode_group_start, mode_group_count, max_steps):
    s_l = s_ll = s_c = s_cc = s_cl = s_i = s_ii = s_cm = s_tr = 0.0
    for i in range(n):
        ck = cycle_key(key0, key1, i)
        length, n_in, cm = _table_cycle(ck, thr, age_actions, cyclic, row_actions, persistent, state_start,
                                        state_count, group_start, group_count, mode_group_start, mode_group_count,
                                        max_steps)
        if cm == 2:
            s_tr += 1.0
            continue
        c = c_i * n_in + (c_c if cm else c_p)
        fl = np.float64(length)
        s_l += fl
        s_ll += fl * fl
        s_c += c
        s_cc += c * c
        s_cl += c * fl
        s_i += n_in
        s_ii += n_in * n_in
        s_cm += cm
    return np.array([np.float64(n), s_l, s_ll, s_c, s_cc, s_cl, s_i, s_ii, s_cm, s_tr])


@numba.njit(parallel=True, cache=True)
def table_chunks(keys, chunk, n_total, costs, thr, age_actions, cyclic, row_actions, persistent, state_start,
                 state_count, group_start, group_count, mode_group_start, mode_group_count, max_steps=MAX_STEPS):
    """Sums ``(n_chunks, N_SUMS)`` over cycles ``0..n_total-1``; chunk ``k`` holds cycles ``k*chunk..``."""
    n_chunks = keys.shape[0]
    out = np.zeros((n_chunks, N_SUMS))
    for k in numba.prange(n_chunks):
        n = min(chunk, n_total - k * chunk)
        out[k] = _table_chunk(keys[k, 0], keys[k, 1], n, costs[0], costs[1], costs[2], thr, age_actions, cyclic,
                              row_actions, persistent, state_start, state_count, group_start, group_count,
                              mode_group_start, mode_group_count, max_steps)
    return out


@numba.njit(cache=True)
def table_cycles(keys, chunk, n_total, thr, age_actions, cyclic, row_actions, persistent, state_start,
                 state_count, group_start, group_count, mode_group_start, mode_group_count, max_steps=MAX_STEPS):
    """Per-cycle ``(length, inspections, corrective)`` arrays ``(n_total,)`` (tests and diagnostics)."""
    length = np.empty(n_total, dtype=np.int64)
    n_in = np.empty(n_total, dtype=np.int64)
    cm = np.empty(n_total, dtype=np.int64)
    for j in range(n_total):
        k, i = j // chunk, j % chunk
        ck = cycle_key(keys[k, 0], keys[k, 1], i)
        length[j], n_in[j], cm[j] = _table_cycle(ck, thr, age_actions, cyclic, row_actions, persistent,
                                                 state_start, state_count, group_start, group_count,
                                                 mode_group_start, mode_group_count, max_steps)
    return length, n_in, cm


# ---------------------------------------------------------------------- policies with their own kernel
@numba.njit(cache=False)
def hook_chunk(key0, key1, n, costs, thr, persistent, state_start, state_count, group_start, group_count,
               mode_group_start, mode_group_count, init, act, update, params, mem, per_cycle, max_steps=MAX_STEPS):
    """One chunk of a policy with memory given by compiled ``init/act/update`` (see montecarlo).

    Returns the sums ``(N_SUMS,)`` and, if ``per_cycle``, the ``(n, 3)`` per-cycle results.
    """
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
        while True:
            t += 1
            if t >= max_steps:
                cm = 2  # truncated
                break
            h = draw(ck, 2 * t)
            s_new = move_int(thr, s, h >> S32)
            if s_new == F:
                cm = 1
                break
            if persistent and s_new != s and s_new > 0:
                g = pick_group(ck, t, s_new, mode_group_start, mode_group_count)
            s = s_new
            r = pick_row(h, s, g, persistent, state_start, state_count, group_start, group_count)
            a = act(mem, r, params)
            if a == PM:
                break
            revealed = -1
            if a == IN:
                n_in += 1
                if s > 0:
                    break
                revealed = 0
            elif a == IN_PM:
                n_in += 1
                break
            update(mem, a, r, revealed, params)
        _accumulate(out, t, n_in, cm, costs[0], costs[1], costs[2])
        if per_cycle:
            cycles[i, 0] = t
            cycles[i, 1] = n_in
            cycles[i, 2] = cm
    return out, cycles
