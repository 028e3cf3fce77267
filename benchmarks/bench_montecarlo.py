"""Monte Carlo throughput: compiled kernels vs plain per-cycle Python loops, and the general kernel vs the
frozen 5-state kernel (``baseline_mc5.py``), on one core.

For each memoryless policy (TBR(4), TBI(1), CBR0, CBR1(0.4), CBR2(0.4)) on the paper's case and
the default bank it measures, in this process:

* ``kernel``: :func:`cbm_pomdp.evaluation.montecarlo.evaluate_mc` (numba, ``numba.set_num_threads(1)``);
* ``loop``: a plain per-cycle Python loop with the same policy as tables (stdlib ``random``, one
  list lookup per action; the fastest honest Python baseline);
* ``protocol``: the evaluator's Python reference path, which calls ``policy.action`` every step.

It prints cycles/s for each and the ratio kernel/loop (target: >= 20x and >= 1e7 cycles/s), plus the
steps/s of the ``mc_kernel`` hook with a compiled policy with memory (target for the POMDP policy:
>= 1e6 steps/s). Then, on the same cycles of the paper's case, the general table kernel (any chain,
per-state costs, imperfect inspection, weighted banks, discounting) against the frozen copy of the
5-state kernel it replaced (``benchmarks/baseline_mc5.py``, a baseline): cycles/s of both, the ratio
(target: the general kernel loses at most 20 %) and a check that their sums are bit-identical; then the
absolute throughput of the general features (the pump example, average and discounted).
Run: ``.venv/bin/python benchmarks/bench_montecarlo.py [--cycles N]``.
"""

from __future__ import annotations

import argparse
import functools
import random
import time

import numba
import numpy as np

from cbm_pomdp.evaluation import _mc_kernels as K
from cbm_pomdp.evaluation import montecarlo as mc
from cbm_pomdp.evaluation.montecarlo import evaluate_mc, simulate_cycles
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR
from cbm_pomdp.protocols import MCKernel


def plain_loop(problem: CBMProblem, policy, bank, cycles: int, seed: int = 0) -> float:
    """Cost rate by a plain Python loop over cycles and steps (i.i.d. draws)."""
    rng = random.Random(seed)
    cum = np.cumsum(problem.transition, axis=1).tolist()
    tab = policy.tables(bank, problem)
    ages, cyclic, rows = tab.age_actions.tolist(), tab.cyclic, tab.row_actions.tolist()
    by_state = [bank.rows_of(s).tolist() for s in range(4)]
    L = len(ages)
    total_c = total_l = 0.0
    for _ in range(cycles):
        s, a, t, n_in = 0, 0, 0, 0
        while True:
            t += 1
            u = rng.random()
            c = cum[s]
            s = 0 if u < c[0] else 1 if u < c[1] else 2 if u < c[2] else 3 if u < c[3] else 4
            if s == 4:
                cost = problem.c_c
                break
            act = ages[a]
            if act == Action.NONE:
                r = by_state[s]
                act = rows[r[int(rng.random() * len(r))]]
            if act == Action.PM or act == Action.IN_PM or (act == Action.IN and s > 0):
                n_in += act != Action.PM
                cost = problem.c_p[s]
                break
            n_in += act == Action.IN
            a += 1
            if a >= L:
                a = 0 if cyclic else L - 1
        total_c += cost + problem.c_i * n_in
        total_l += t
    return total_c / total_l


def _rate(fn, n: int) -> tuple[float, float, float]:
    """``(n / wall seconds, n / CPU seconds of this process, result)``."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(n)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0), out


@numba.njit
def _init(mem, params):
    mem[0] = 0.0


@numba.njit
def _act(mem, r, params):
    # a small "belief-like" update cost: keep a running score per row
    mem[1] = 0.9 * mem[1] + params[1][r]
    if mem[0] + 1.0 >= params[0] or mem[1] > 1.5:
        return 1
    return 0


@numba.njit
def _update(mem, action, r, revealed, params):
    mem[0] += 1.0


class _HookPolicy:
    name = "hook(age + score)"

    def mc_kernel(self, probs):
        pm = np.array([CBR1(0.4).action(0, p) == Action.PM for p in probs], dtype=np.float64)
        return MCKernel(_init, _act, _update, (6.0, pm), 2)


def _best_rate(fn, n: int, repeats: int = 3) -> float:
    """Best of ``repeats`` cycles per CPU second (the machine is shared: the best run is the least disturbed)."""
    best = 0.0
    for _ in range(repeats):
        c0 = time.process_time()
        fn()
        best = max(best, n / (time.process_time() - c0))
    return best


def general_vs_baseline(problem: CBMProblem, bank, cycles: int) -> None:
    """The general table kernel vs the frozen 5-state kernel on the same chunks of the paper's case."""
    import baseline_mc5 as B

    n_chunks = -(-cycles // mc.CHUNK)
    keys = mc._keys(1, n_chunks)
    old_thr = B.thresholds(np.cumsum(problem.transition, axis=1))
    print(f"\ngeneral kernel vs the frozen 5-state kernel (baseline_mc5.py), {cycles:.0e} cycles, one thread; "
          "cycles/s per CPU second, best of 3")
    print(f"{'policy':16s} {'baseline':>10s} {'general':>10s} {'general/baseline':>17s} {'sums equal':>11s}")
    for policy in (TBR(4), TBI(1), CBR0(), CBR1(0.4), CBR2(0.4)):
        lay, cum = mc._setup(problem, policy, bank, False)
        ages, cyclic, rows = mc._table_arrays(policy, lay)
        costs, thr, env = mc._costs(problem), mc._thr(cum), mc._layout_args(lay)
        old_env = (lay.persistent, lay.state_start, lay.state_count, lay.group_start, lay.group_count,
                   lay.mode_group_start, lay.mode_group_count)
        old_costs = np.array([problem.c_i, problem.c_p[0], problem.c_c])

        run_new = functools.partial(K.table_chunks, keys, mc.CHUNK, cycles, costs, thr, ages, cyclic, rows, *env)
        run_old = functools.partial(B.table_chunks, keys, mc.CHUNK, cycles, old_costs, old_thr, ages, cyclic, rows,
                                    *old_env)

        same = np.array_equal(run_new().sum(axis=0)[:10], run_old().sum(axis=0))  # also compiles both
        r_old, r_new = _best_rate(run_old, cycles), _best_rate(run_new, cycles)
        print(f"{policy.name:16s} {r_old:10.3e} {r_new:10.3e} {r_new / r_old:16.2f}x {str(same):>11s}")


def general_features(cycles: int) -> None:
    """Absolute throughput of the kernel variants the paper's case does not use (no baseline: the frozen kernel
    has none of these features): the pump example (weighted confusion bank, imperfect inspection, operating
    cost), average and discounted."""
    from cbm_pomdp.case import example

    pump = example("pump")
    print(f"\ngeneral features (pump: weighted bank, imperfect inspection, operating cost), {cycles:.0e} cycles, "
          "one thread; cycles/s per CPU second, best of 3")
    print(f"{'policy':16s} {'average':>10s} {'discounted':>11s}")
    for policy in (TBR(4), TBI(2), CBR0()):
        rates = []
        for prob in (pump.problem, pump.problem.replace(discount=0.95)):
            evaluate_mc(prob, policy, pump.bank, cycles=1000)  # compile outside the timing
            rates.append(_best_rate(lambda p=prob, q=policy: evaluate_mc(p, q, pump.bank, cycles=cycles, seed=1),
                                    cycles))
        print(f"{policy.name:16s} {rates[0]:10.3e} {rates[1]:11.3e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=4_000_000, help="kernel cycles per policy")
    ap.add_argument("--loop-cycles", type=int, default=100_000, help="Python-loop cycles per policy")
    args = ap.parse_args()
    numba.set_num_threads(1)
    problem, bank = CBMProblem.paper(), default_bank()
    print(f"numba threads: {numba.get_num_threads()}; bank: {bank.source} ({bank.n} rows)")
    print("cycles/s per policy; 'cpu' divides by this process's CPU time (one core even when the machine is "
          "shared), 'wall' by elapsed time")
    print(f"{'policy':16s} {'kernel wall':>12s} {'kernel cpu':>11s} {'loop cpu':>10s} {'protocol cpu':>13s} "
          f"{'kernel/loop':>11s} {'g kernel':>9s} {'g loop':>8s}")
    for policy in (TBR(4), TBI(1), CBR0(), CBR1(0.4), CBR2(0.4)):
        evaluate_mc(problem, policy, bank, cycles=1000)  # compile outside the timing
        k_wall, k_cpu, ev = _rate(lambda n, p=policy: evaluate_mc(problem, p, bank, cycles=n, seed=1), args.cycles)
        _, l_cpu, g_loop = _rate(lambda n, p=policy: plain_loop(problem, p, bank, n), args.loop_cycles)
        _, p_cpu, _ = _rate(lambda n, p=policy: simulate_cycles(problem, p, bank, cycles=n, engine="python"),
                            max(args.loop_cycles // 5, 2))
        print(f"{policy.name:16s} {k_wall:12.3e} {k_cpu:11.3e} {l_cpu:10.3e} {p_cpu:13.3e} {k_cpu / l_cpu:10.1f}x "
              f"{ev.cost_rate:9.4f} {g_loop:8.4f}")
    hook = _HookPolicy()
    evaluate_mc(problem, hook, bank, cycles=1000)
    h_wall, h_cpu, ev = _rate(lambda n: evaluate_mc(problem, hook, bank, cycles=n, seed=1), args.cycles)
    print(f"{hook.name}: {h_cpu:.3e} cycles/s cpu ({h_wall:.3e} wall), {h_cpu * ev.ecl:.3e} steps/s cpu "
          "(mc_kernel hook)")
    general_vs_baseline(problem, bank, args.cycles)
    general_features(args.cycles)


if __name__ == "__main__":
    main()
