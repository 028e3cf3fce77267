"""Benchmark of the CBM POMDP layer: time to a 0.1 % gap, and Monte Carlo steps per second.

Run: ``.venv/bin/python benchmarks/bench_cbm_pomdp.py [--quick]`` (one core: BLAS and numba threads
are pinned to 1 before numpy is imported).

1. ``RenewalPBVI(rel_gap=1e-3).solve(MaintenancePOMDP.from_bank(paper case, default bank))``: wall time to the certified
   relative gap (target < 30 s), median of 3 fresh solves, for the default (argmax x max-posterior
   bins) observation model, plus the argmax-only and k-means alternatives once each. Baseline in the
   same process: the same solver with the plain sawtooth lower bound only (no Delaunay
   interpolation), to gaps 1e-3 and 1e-4 (30 s cap): time and gap reached.
2. Monte Carlo evaluation of the solved policy, belief filter included: simulated steps per second
   of the compiled hook (:meth:`POMDPPolicy.mc_kernel`, target >= 1e6 steps/s) against the plain
   Python belief-filter loop through the Policy protocol (``engine="python"``), same streams.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

from cbm_pomdp.evaluation.montecarlo import evaluate_mc, simulate_cycles  # noqa: E402
from cbm_pomdp.model import CBMProblem  # noqa: E402
from cbm_pomdp.observe.bank import default_bank  # noqa: E402
from cbm_pomdp.observe.belief import MaintenancePOMDP  # noqa: E402
from cbm_pomdp.observe.observation import ObservationModel  # noqa: E402
from cbm_pomdp.solvers.dinkelbach import dinkelbach  # noqa: E402
from cbm_pomdp.solvers.pbvi import RenewalPBVI  # noqa: E402
from cbm_pomdp.solvers.renewal_bounds import CBMBounds, CBMRenewal  # noqa: E402


def _solve(problem, bank, obs_kind: str = "bins"):
    t = time.perf_counter()
    pomdp = MaintenancePOMDP.from_bank(problem, bank, kind=obs_kind)  # the model is part of the timed work
    res = RenewalPBVI(rel_gap=1e-3, time_limit=60.0).solve(pomdp)
    return res, time.perf_counter() - t


def bench_solve(problem, bank, repeats: int) -> None:
    print("== CBM POMDP to a relative gap of 1e-3 (paper case, default bank) ==")
    _solve(problem, bank)  # warm-up: numba compilation (cached on disk afterwards)
    times = []
    for _ in range(repeats):
        res, dt = _solve(problem, bank)
        times.append(dt)
    print(f"bins (64 symbols): {res.status.value}, g* in [{res.lower:.5f}, {res.upper:.5f}], rel gap "
          f"{res.rel_gap:.2e}, {res.n_iter} Dinkelbach rounds, {res.extra['n_beliefs']} beliefs, "
          f"{res.extra['n_alpha']} plans; time median {statistics.median(times):.2f} s "
          f"(runs {', '.join(f'{t:.2f}' for t in times)}); target < 30 s")
    for kind in ("argmax", "kmeans"):
        r, dt = _solve(problem, bank, obs_kind=kind)
        print(f"{kind:>6} ({r.extra['n_obs']} symbols): {r.status.value}, [{r.lower:.5f}, {r.upper:.5f}], {dt:.2f} s")
    # baseline: the same solver with the plain sawtooth lower bound (no Delaunay interpolation)
    obs = ObservationModel.from_bank(bank)
    for gap in (1e-3, 1e-4):
        for delaunay in (True, False):
            bd = CBMBounds(MaintenancePOMDP(problem, obs))
            bd.use_delaunay = delaunay
            inner = CBMRenewal(bd, target=0.1 * gap)
            t = time.perf_counter()
            inner.deadline = t + 30.0
            r = dinkelbach(inner, g0=4.5, ecl_max=float(bd.rtf[0]), gap=gap, time_limit=30.0, lower0=2.5)
            rel = (r.upper - r.lower) / r.upper
            label = "sawtooth + Delaunay" if delaunay else "sawtooth only (baseline)"
            print(f"gap {gap:g}, {label:>24}: {r.status.value} after {time.perf_counter() - t:.2f} s, "
                  f"[{r.lower:.5f}, {r.upper:.5f}], rel gap {rel:.2e}, {len(bd.points)} beliefs")
    return res


def bench_mc(problem, bank, res, cycles: int, py_cycles: int) -> None:
    print("== Monte Carlo of the POMDP policy, belief filter included ==")
    pol = res.policy
    evaluate_mc(problem, pol, bank, cycles=1000, seed=0)  # compile
    t = time.perf_counter()
    ev = evaluate_mc(problem, pol, bank, cycles=cycles, seed=0)
    dt = time.perf_counter() - t
    steps = ev.ecl * cycles
    fast = steps / dt
    t = time.perf_counter()
    cyc = simulate_cycles(problem, pol, bank, cycles=py_cycles, seed=0, engine="python")
    dtp = time.perf_counter() - t
    slow = cyc[:, 0].sum() / dtp
    print(f"compiled hook: {cycles:,} cycles, {steps:,.0f} steps in {dt:.2f} s = {fast:,.0f} steps/s "
          f"(target >= 1,000,000); cost rate {ev.cost_rate:.4f} CI [{ev.cost_rate_ci95[0]:.4f}, "
          f"{ev.cost_rate_ci95[1]:.4f}] vs bounds [{res.lower:.4f}, {res.upper:.4f}] (model with smoothing "
          f"{pol.obs.smoothing:g})")
    print(f"plain Python belief-filter loop: {py_cycles:,} cycles, {slow:,.0f} steps/s; ratio {fast / slow:,.0f}x")
    evp = evaluate_mc(problem, pol, bank, cycles=cycles, seed=0, persistent=True)
    print(f"defect-persistent draws: {evp.cost_rate:.4f} CI [{evp.cost_rate_ci95[0]:.4f}, "
          f"{evp.cost_rate_ci95[1]:.4f}] (i.i.d. {ev.cost_rate:.4f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and cycles")
    args = ap.parse_args()
    problem, bank = CBMProblem.paper(), default_bank()
    print(f"bank: {bank.source} ({bank.n} rows{', synthetic' if bank.synthetic else ''})")
    res = bench_solve(problem, bank, 1 if args.quick else 3)
    bench_mc(problem, bank, res, 200_000 if args.quick else 1_000_000, 2_000 if args.quick else 10_000)


if __name__ == "__main__":
    main()
