"""Benchmark of the average-cost POMDP solver on a general maintenance chain.

Run: ``.venv/bin/python benchmarks/bench_general_pomdp.py [--time-limit S] [--gap G] [--chains K ...]``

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
Measured (2-core machine, otherwise idle, default ``--time-limit 300``, 23 December 2026): converged in
7.9 s at a 0.088 % gap (g* in [4.558063, 4.562067], 2052 beliefs, 6 rounds, 5 hull builds); 1 % and 0.5 %
after 3.4 s, 0.1 % at 7.9 s. The lower bound is the hull bound (:mod:`cbm_pomdp.solvers.hull_bound`), built
from the second round on; while it waited for the rate to settle within 1 %, the same run took 37.5 s
(0.5 % after 24.8 s). With the sawtooth and the fast informed bound alone the gap was 0.40 % at 60 s and
0.24 % at 480 s, and before the informed-bound sawtooth, the support floor and the Gauss-Seidel sweeps
1.10 % at 60 s.

``--chains K ...`` (the paper's structure scaled up): RenewalPBVI, RenewalHSVI and RenewalSARSOP
(:mod:`cbm_pomdp.solvers.hsvi_renewal`) in the same process on the paper's case and on
``chain_problem(K)`` (``K`` alive wear levels + failure; ``K = 9`` is the chain above), each at
``--time-limit``; printed: the relative gap at the end, the time to 1 %, 0.5 %, 0.1 % and the ratios
hsvi / pbvi and sarsop / pbvi. Measured with ``--time-limit 60 --chains 8 16 32``, then ``64`` (the 2-core
machine otherwise idle, single runs, 23 December 2026), pbvi / hsvi / sarsop:

* paper (5 states): 0.1 % after 0.2 / 0.2 / 0.2 s;
* chain9 (8 alive): 0.5 % after 1.6 / 4.6 / 5.1 s, 0.1 % after 8.1 / 11.4 / 11.4 s;
* chain17: 0.5 % after 4.8 / 34.3 / 10.5 s, 0.1 % after 38.6 s / -- / -- (0.173 / 0.137 % at 60 s);
* chain33: 0.5 % after 8.7 / 47.8 / 50.6 s; gap at 60 s 0.161 / 0.321 / 0.321 %;
* chain65: gap at 60 s 0.635 / 1.040 / 1.028 % (1 % after 34.5 s for pbvi).

Before the hull bound was built from the second round (15 December 2026): chain9 0.1 % after 21.8 / 40.6 /
36.8 s, chain17 0.90 / 0.31 / 0.30 % at 60 s, chain33 1.69 / 2.01 / 1.98 %, chain65 2.6 / 3.2 / 3.2 %.
RenewalPBVI certifies first everywhere, so ``auto`` keeps it.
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
from cbm_pomdp.solvers.hsvi_renewal import RenewalHSVI, RenewalSARSOP
from cbm_pomdp.solvers.pbvi import RenewalPBVI

#: the average-cost solvers compared on the scaled chains (``--chains``)
RENEWAL_SOLVERS = {"pbvi": RenewalPBVI, "hsvi": RenewalHSVI, "sarsop": RenewalSARSOP}
TARGETS = (1e-2, 5e-3, 1e-3)


def chain_problem(k: int = 9) -> tuple[CBMProblem, ObservationModel]:
    """The wear chain on ``k`` alive levels + failure (``k = 9``: the 10-state chain of the docstring).

    The same structure at any ``k``: jumps of 0, 1, 2 levels, failure ``0.01 + 0.25 (i / (k - 1))^2``,
    preventive cost 30 at the last two levels (else 20), operating cost ``4 i / (k - 1)`` (``0.5 i`` at
    ``k = 9``), 8 sensor labels around ``7 i / (k - 1)``."""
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
    op = {s: 4.0 * i / (k - 1) for i, s in enumerate(names[:k])}
    pr = CBMProblem(P, c_i=3.0, c_p=cp, c_c=150.0, states=names, operating=op, detection=det, name=f"chain{n}")
    centre = 7.0 * np.arange(k) / (k - 1)
    Z = np.exp(-((np.arange(8)[None, :] - centre[:, None]) ** 2) / (2 * 1.2 ** 2))
    Z /= Z.sum(axis=1, keepdims=True)
    return pr, ObservationModel(Z, kind="matrix", smoothing=0.0, source="bench")


def first_hit(history, target: float) -> float | None:
    """Seconds until the certified relative gap first fell to ``target`` (``None``: never)."""
    hit = next((h for h in history if h["upper"] - h["lower"] <= target * h["upper"]), None)
    return None if hit is None else hit["seconds"]


def compare_renewal(pomdp: MaintenancePOMDP, label: str, time_limit: float, gap: float = 1e-3) -> dict:
    """Run RenewalPBVI, RenewalHSVI and RenewalSARSOP on ``pomdp`` in this process; print the relative gap
    at the end, the time to each of :data:`TARGETS` and the ratios to pbvi; returns the results by name."""
    out = {}
    for name, cls in RENEWAL_SOLVERS.items():
        res, t = timed(lambda cls=cls: cls(rel_gap=gap, time_limit=time_limit).solve(pomdp))
        out[name] = res
        hits = ", ".join(f"{100 * x:g} %: " + (f"{s:.1f} s" if (s := first_hit(res.history, x)) is not None else "--")
                         for x in TARGETS)
        print(f"{label} {name:6s}: {res.status.value} in {t:.1f} s, gap {100 * res.rel_gap:.3f} % "
              f"[{res.lower:.6f}, {res.upper:.6f}], {res.extra['n_beliefs']} beliefs; time to {hits}", flush=True)
    for name in ("hsvi", "sarsop"):
        ratios = []
        for x in TARGETS:
            a, b = first_hit(out["pbvi"].history, x), first_hit(out[name].history, x)
            ratios.append(f"{100 * x:g} %: " + (f"{b / a:.2f}" if a and b else "--"))
        print(f"{label} {name} / pbvi: gap at the end {out[name].rel_gap / max(out['pbvi'].rel_gap, 1e-12):.2f}; "
              f"time to " + ", ".join(ratios))
    return out


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--gap", type=float, default=1e-3)
    ap.add_argument("--chains", type=int, nargs="*", default=None, metavar="K",
                    help="instead: compare pbvi, hsvi and sarsop on the paper's case and on the chains with "
                         "K alive levels (e.g. 8 16 32 64: 9, 17, 33, 65 states)")
    args = ap.parse_args()
    if args.chains is not None:
        paper = MaintenancePOMDP.from_bank(CBMProblem.paper(), default_bank())
        RenewalPBVI(rel_gap=1e-2, time_limit=5).solve(paper)  # compile the kernels first
        compare_renewal(paper, "paper (5 states)", args.time_limit, args.gap)
        for k in args.chains:
            compare_renewal(MaintenancePOMDP(*chain_problem(k)), f"chain{k + 1}", args.time_limit, args.gap)
        return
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
