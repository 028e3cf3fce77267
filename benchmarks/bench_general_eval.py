"""Exact evaluation on a 50-state chain: the sparse absorbing-chain evaluator vs a dense numpy baseline.

The problem: 50 states (new, 48 degraded, failed) of a wear chain with jumps (each degraded state stays,
moves one or two states on, or fails; failure more likely the more worn), per-state preventive and
operating costs, imperfect inspection, a 5-label confusion-matrix bank (weighted rows). For an age
policy (TBR(tau), TBI(tau): ``tau * 49`` transient states) and a memoryless one (CBR0, CBR2) it times
in this process

* ``exact``: :func:`cbm_pomdp.evaluation.exact.evaluate_exact` (sparse LU of ``I - Q``);
* ``dense``: a baseline written with plain numpy: the same chain assembled as a dense ``Q`` with
  loops over ages and conditions, and ``numpy.linalg.solve`` (LAPACK) for the visits;

checks that both give the same cost rate (and, discounted, the same value), and prints the seconds of
each and the ratio. Also the Monte Carlo throughput of the general kernel on this chain (cycles/s,
steps/s). Run: ``.venv/bin/python benchmarks/bench_general_eval.py [--tau 40]``.
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from cbm_pomdp.evaluation.exact import chain_conditions, evaluate_exact
from cbm_pomdp.evaluation.montecarlo import evaluate_mc
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.source import ObservationSource
from cbm_pomdp.policies.heuristics import CBR0, CBR2, TBI, TBR


def chain50(discount: float | None = None) -> tuple[CBMProblem, object]:
    """The 50-state benchmark problem and its bound confusion-matrix bank."""
    n, m = 50, 49
    P = np.zeros((n, n))
    P[0, 0], P[0, 1], P[0, 2] = 0.95, 0.04, 0.01
    for s in range(1, m):
        wear = s / m
        p_fail = 0.002 + 0.08 * wear**2
        step1, step2 = 0.10, 0.03
        P[s, min(s + 1, m - 1) if s + 1 < m else n - 1] += step1
        P[s, min(s + 2, m - 1) if s + 2 < m else n - 1] += step2
        P[s, n - 1] += p_fail
        P[s, s] += 1.0 - step1 - step2 - p_fail
    P[n - 1, n - 1] = 1.0
    names = tuple(f"s{k}" for k in range(m)) + ("failed",)
    cp = list(10.0 + 15.0 * np.arange(m) / m)
    op = list(0.5 * (np.arange(m) / m) ** 2)
    det = [0.03] + list(0.5 + 0.5 * np.arange(1, m) / m)
    prob = CBMProblem(P, c_i=1.0, c_p=cp, c_c=150.0, states=names, failed=("failed",), operating=op, detection=det,
                      discount=discount)
    # 5 labels by wear band; the label of the true band with probability 0.7, a neighbour otherwise
    band = np.minimum(np.arange(m) * 5 // m, 4)
    Z = np.full((m, 5), 0.0)
    for s in range(m):
        Z[s, band[s]] = 0.7
        for nb in (band[s] - 1, band[s] + 1):
            if 0 <= nb < 5:
                Z[s, nb] += 0.15
        Z[s] /= Z[s].sum()
    labels = ("b0", "b1", "b2", "b3", "b4")
    mapping = {lab: names[int(np.flatnonzero(band == j)[len(np.flatnonzero(band == j)) // 2])]
               for j, lab in enumerate(labels)}
    mapping["b0"] = names[0]
    return prob, ObservationSource.confusion(prob, Z, labels, mapping).bank


def dense_baseline(problem: CBMProblem, policy, bank) -> tuple[float, float]:
    """Cost rate and objective value by a dense numpy solve of the same absorbing chain (the baseline)."""
    tab = policy.tables(bank, problem)
    cond = chain_conditions(problem, bank, False)
    st, T = cond.state, cond.T
    K, ages = len(st), tab.age_actions
    L = len(ages)
    freq = np.zeros((K, 4))
    for k, (r, w) in enumerate(zip(cond.rows, cond.weights, strict=True)):
        for row, wr in zip(r, w, strict=True):
            freq[k, tab.row_actions[row]] += wr
    n = L * K
    Q = np.zeros((n, n))
    r_cost, r_end = np.zeros(n), np.zeros(n)
    for a in range(L):
        pi = freq if ages[a] == Action.NONE else np.tile(np.eye(4)[ages[a]], (K, 1))
        b = tab.age_index(a + 1)
        for k in range(K):
            i = a * K + k
            r_cost[i] += T[k, K] * problem.c_c
            r_end[i] += T[k, K]
            for k2 in np.flatnonzero(T[k, :K]):
                s2, p = st[k2], T[k, k2]
                d = problem.detection[s2]
                go = pi[k2, Action.NONE] + pi[k2, Action.IN] * (1 - d)
                end = pi[k2, Action.PM] + pi[k2, Action.IN_PM] + pi[k2, Action.IN] * d
                ins = pi[k2, Action.IN] + pi[k2, Action.IN_PM]
                Q[i, b * K + k2] += p * go
                r_cost[i] += p * (problem.operating[s2] + end * problem.c_p[s2] + ins * problem.c_i)
                r_end[i] += p * end
    e0 = np.zeros(n)
    e0[0] = 1.0
    x = np.linalg.solve((np.eye(n) - Q).T, e0)
    rate = float(x @ r_cost / x.sum())
    if problem.discount is None:
        return rate, rate
    g = problem.discount
    xg = np.linalg.solve((np.eye(n) - g * Q).T, e0)
    return rate, float((xg @ r_cost) / (1 - g * (xg @ r_end)))


def _seconds(fn, repeats: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tau", type=int, default=40, help="the age of TBR/TBI (chain of tau * 49 states)")
    ap.add_argument("--cycles", type=int, default=1_000_000, help="Monte Carlo cycles")
    args = ap.parse_args()
    numba.set_num_threads(1)
    print("exact evaluation on a 50-state chain (49 non-failed states, 5-label confusion bank); seconds, best of 3")
    print(f"{'objective':10s} {'policy':14s} {'chain':>6s} {'exact s':>9s} {'dense s':>9s} {'dense/exact':>11s} "
          f"{'value exact':>12s} {'value dense':>12s}")
    for discount in (None, 0.99):
        prob, bank = chain50(discount)
        for policy in (TBR(args.tau), TBI(args.tau), CBR0(), CBR2(0.6)):
            t_ex, ev = _seconds(lambda p=policy, pr=prob, b=bank: evaluate_exact(pr, p, b))
            t_dn, (rate, value) = _seconds(lambda p=policy, pr=prob, b=bank: dense_baseline(pr, p, b), 1)
            assert abs(rate - ev.cost_rate) <= 1e-9 * rate and abs(value - ev.value) <= 1e-9 * abs(value)
            size = len(policy.tables(bank, prob).age_actions) * prob.n_alive
            print(f"{prob.objective:10s} {policy.name:14s} {size:6d} {t_ex:9.4f} {t_dn:9.4f} {t_dn / t_ex:10.1f}x "
                  f"{ev.value:12.6g} {value:12.6g}")
    prob, bank = chain50()
    for policy in (TBR(args.tau), CBR2(0.6)):
        evaluate_mc(prob, policy, bank, cycles=1000)  # compile outside the timing
        t, ev = _seconds(lambda p=policy: evaluate_mc(prob, p, bank, cycles=args.cycles, seed=1), 1)
        print(f"MC {policy.name}: {args.cycles / t:.3e} cycles/s, {args.cycles * ev.ecl / t:.3e} steps/s (one "
              f"thread), g = {ev.cost_rate:.5g} +- {ev.cost_rate_half_width:.2g}")


if __name__ == "__main__":
    main()
