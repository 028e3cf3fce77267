"""Baseline: a frozen copy of the 5-state Monte Carlo table kernel before the general model.

Labelled as a baseline, like ``baseline_pbvi.py``: ``benchmarks/bench_montecarlo.py`` and
``bench_general_eval.py`` time it against :mod:`cbm_pomdp.evaluation._mc_kernels` in the same process.
It is the kernel of commit 022475e unchanged: the paper's states H, O, I, B, F hard-wired (a move is four
unrolled threshold comparisons), uniform bank draws, perfect inspection, the cost of a cycle derived
from its counts (``C_I * inspections + C_P or C_C``). Not used by the package.

``table_chunks(keys, chunk, n_total, costs, thr, age_actions, cyclic, row_actions, persistent, state_start,
state_count, group_start, group_count, mode_group_start, mode_group_count)`` returns the per-chunk sums
``n, L, L^2, C, C^2, C L, IN, IN^2, CM, TRUNCATED``; ``thr`` is ``thresholds(cumsum(P, axis=1))`` (5, 5).
"""

from __future__ import annotations

import numba
import numpy as np

from cbm_pomdp.evaluation._mc_kernels import MAX_STEPS, S32, cycle_key, draw, lo_index, thresholds

__all__ = ["table_chunks", "thresholds"]

# the random streams (mix64, cycle keys, draws) are the package's, unchanged since 022475e: imported, not
# copied; what is frozen below is the 5-state environment and the table cycle
NONE, PM, IN, IN_PM = 0, 1, 2, 3
F = 4
N_SUMS = 10  # the sums of that kernel (today's has more)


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
