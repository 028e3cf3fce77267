"""Benchmark of the average-cost POMDP solver on a general maintenance chain (issue 11).

Run: ``.venv/bin/python benchmarks/bench_general_pomdp.py [--time-limit S] [--gap G]``

The problem: a 10-state chain, 9 alive states (``w0`` new .. ``w8``) and one failed state. Per step
the wear level rises by 0, 1 or 2 (probabilities 0.80, 0.15, 0.05, truncated at the last level), and
level ``i`` also fails with probability ``0.01 + 0.25 (i / 8)^2`` (sudden failure from new included).
Preventive replacement costs 20 (30 at the last two levels), a failure 150, an inspection 3 (false
alarm 0.02, detection 0.9 at worn levels), operating cost ``0.5 i`` per step at level ``i``. The
sensor gives one of 8 labels, a discretised Gaussian around ``7 i / 8`` with spread 1.2 labels.

Printed: the time of :class:`~cbm_pomdp.solvers.pbvi.RenewalPBVI` to a certified relative gap of
0.1 % and its bounds, against two baselines run in the same process:

* the paper's 5-state problem (4 alive states, its default bank) solved to the same gap;
* the grid LP lower bound (:class:`~cbm_pomdp.solvers.grid_lp.GridLP`) on the 9-state simplex at
  resolution 3 (the largest that fits in a few seconds: ``C(11, 8) = 165`` points), which
  gives an independent lower bound to check against.

Also printed: when the certified gap first fell below 1 %, 0.5 %, ... 0.1 % (from the solver's history).
Measured (2-core shared machine, default ``--time-limit 300``): converged in 37.5 s at a 0.055 % gap
(g* in [4.559491, 4.562001], 2941 beliefs, 3 hull builds); 1 % after 5.2 s, 0.5 % after 24.8 s, 0.1 % at
37.5 s. With ``--gap 1e-4 --time-limit 240``: 0.1 % after 33.6 s and 0.018 % at 240 s ([4.561129,
4.561969], 13 hull builds). The lower bound is the
hull bound (:mod:`cbm_pomdp.solvers.hull_bound`); with the sawtooth and the fast informed bound alone the
gap was 0.40 % at 60 s and 0.24 % at 480 s, and before the informed-bound sawtooth, the support floor
and the Gauss-Seidel sweeps 1.10 % at 60 s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.solvers.grid_lp import GridLP
from cbm_pomdp.solvers.pbvi import RenewalPBVI


def chain_problem() -> tuple[CBMProblem, ObservationModel]:
    k = 9
    n = k + 1
    P = np.zeros((n, n))
    jumps = np.array([0.80, 0.15, 0.05])
    for i in range(k):
        h = 0.01 + 0.25 * (i / (k - 1)) ** 2
        for d, p in enumerate(jumps):
            P[i, min(i + d, k - 1)] += (1 - h) * p
        P[i, k] = h
    P[k, k] = 1.0
    names = [f"w{i}" for i in range(k)] + ["failed"]
    cp = {s: (30.0 if i >= k - 2 else 20.0) for i, s in enumerate(names[:k])}
    det = {"w0": 0.02, **{s: 0.9 for s in names[1:k]}}
    op = {s: 0.5 * i for i, s in enumerate(names[:k])}
    pr = CBMProblem(P, c_i=3.0, c_p=cp, c_c=150.0, states=names, operating=op, detection=det, name="chain10")
    centre = 7.0 * np.arange(k) / (k - 1)
    Z = np.exp(-((np.arange(8)[None, :] - centre[:, None]) ** 2) / (2 * 1.2 ** 2))
    Z /= Z.sum(axis=1, keepdims=True)
    return pr, ObservationModel(Z, kind="matrix", smoothing=0.0, source="bench")


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--gap", type=float, default=1e-3)
    args = ap.parse_args()
    pr, obs = chain_problem()
    pomdp = MaintenancePOMDP(pr, obs)
    paper = MaintenancePOMDP.from_bank(CBMProblem.paper(), default_bank())

    base, t_base = timed(lambda: RenewalPBVI(rel_gap=args.gap, time_limit=args.time_limit).solve(paper))
    grid, t_grid = timed(lambda: GridLP(3).solve(pomdp))
    res, t_res = timed(lambda: RenewalPBVI(rel_gap=args.gap, time_limit=args.time_limit).solve(pomdp))

    print(f"chain10 (9 alive states, 8 labels, imperfect inspection): {res.status.value} in {t_res:.2f} s, "
          f"g* in [{res.lower:.6f}, {res.upper:.6f}], gap {100 * res.rel_gap:.3f} %, "
          f"{res.extra['n_alpha']} plans, {res.extra['n_beliefs']} beliefs, {res.n_iter} rounds, "
          f"{res.extra['hull_builds']} hull builds")
    for target in (1e-2, 5e-3, 3e-3, 2e-3, 1e-3):
        hit = next((h for h in res.history if h["upper"] - h["lower"] <= target * h["upper"]), None)
        print(f"  gap <= {100 * target:.1f} %: " + (f"after {hit['seconds']:.1f} s" if hit else "not reached"))
    print(f"baseline paper (4 alive states, default bank): {base.status.value} in {t_base:.2f} s, "
          f"g* in [{base.lower:.6f}, {base.upper:.6f}]")
    print(f"baseline grid LP at resolution 3 on chain10: lower bound {grid.lower:.6f} in {t_grid:.2f} s "
          f"({grid.extra.get('grid_points')} points); consistent: {grid.lower <= res.upper + 1e-9}")
    print(f"ratios: chain10 / paper time {t_res / t_base:.2f}; chain10 / grid LP(3) time {t_res / t_grid:.2f}")


if __name__ == "__main__":
    main()
