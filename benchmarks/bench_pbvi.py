"""Benchmark of the point-based POMDP solver (``cbm_pomdp.finite.pbvi``) on the benchmark files.

Run: ``.venv/bin/python benchmarks/bench_pbvi.py [--quick] [--large] [--time-limit S]``

1. Tiger to an absolute gap of 1e-3 (target: under 1 s), median of 5 solves, beside SARSOP's log
   (0.02 s for precision 1e-3 on 2008-2012 hardware, SARSOP's ``examples/POMDPX/Tiger.log``).
2. Time to a gap of 1e-3 and 1e-5 on the part-A files of ``REFERENCE_VALUES.md``, with the value
   checked against the reference bounds.
3. ``--large``: tiger-grid, hallway, hallway2 and Tag under a time limit, evaluated by simulated
   discounted reward under the part-C protocol (runs from b0, at most 251 steps; a Hallway run ends
   when it enters a goal (reset) state, a Tag run when it enters the absorbing tagged state; tiger-grid
   runs go on through the reset), beside the published PBVI / HSVI / Perseus figures.

Machine-independent ratio: each solve is compared with a baseline run in the same process, plain
synchronous PBVI (Pineau et al. 2003) on a fixed belief set (the beliefs our solver ends with)
without an upper bound, iterated until its lower bound reaches the same value at b0. Peer
packages: none of the pip-installable packages offers offline point-based VI over flat models
(pomdp-py: exact VI and MCTS only; pomdpplanners 0.6.0: online MCTS / sparse sampling only), so no
peer is run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from cbm_pomdp.finite.pbvi import PBVI, backup, blind_lower_bound, transition_ops
from cbm_pomdp.finite.pomdp_io import read_pomdp

BENCH = Path(__file__).resolve().parents[1].parent / "shared" / "pomdp-benchmarks"

#: REFERENCE_VALUES.md part A: (LB, UB, FIB).
PART_A = {
    "tiger.95.POMDP": (19.37137, 19.37137, 87.17949), "tiger.aaai.POMDP": (1.93344, 1.93344, 14.85714),
    "1d.POMDP": (1.26034, 1.26034, 1.47059), "1d.noisy.POMDP": (1.24162, 1.24170, 1.45857),
    "paint.95.POMDP": (3.29360, 3.29360, 6.96304), "stand-tiger.95.POMDP": (50.37724, 50.37724, 292.30769),
    "web-ad.POMDP": (0.80382, 0.80486, 0.81751), "mcc-example1.POMDP": (0.37964, 0.37964, 0.38480),
    "web-mall.POMDP": (6.90422, 6.90423, 15.53846), "network.POMDP": (293.18529, 301.31662, 380.88480),
    "parr95.95.POMDP": (7.20104, 7.20104, 7.20104), "shuttle.95.POMDP": (32.88972, 32.88972, 32.88972),
    "marking.POMDP": (2.75223, 2.75223, 2.83921), "4x3.95.POMDP": (1.88988, 1.90051, 2.11188),
    "cheese.95.POMDP": (3.48620, 3.48621, 3.52157), "saci-s12-a6-z5.95.POMDP": (14.83447, 14.83447, 14.83447),
    "mini-hall2.POMDP": (2.71428, 2.71428, 3.45191), "4x4.95.POMDP": (3.73227, 3.73227, 4.42530),
    "milos-aaai97.POMDP": (44.24611, 80.53320, 87.40064), "4x5x2.95.POMDP": (2.08251, 2.46863, 3.36964),
}

#: REFERENCE_VALUES.md part C (Perseus paper's table): reward / seconds per method.
PART_C = {
    "tiger-grid.POMDP": "PBVI 2.25/3448s  HSVI 2.35/10341s  Perseus 2.34/104s  (best known ~2.3)",
    "hallway.POMDP": "PBVI 0.53/288s  HSVI 0.52/10836s  Perseus 0.51/35s",
    "hallway2.POMDP": "PBVI 0.34/360s  HSVI 0.35/10010s  Perseus 0.35/10s",
    "TagAvoid.pomdp": "PBVI -9.18/180880s  HSVI -6.37/10113s  Perseus -6.17/1670s  (SARSOP ~-6.0)",
}


def baseline_pbvi(model, beliefs: np.ndarray, target: float, time_limit: float) -> float:
    """Seconds of synchronous PBVI on fixed ``beliefs`` until ``alpha . b0 >= target`` (inf if never)."""
    T, Z, R, g = transition_ops(model.T), model.Z, model.rewards(), model.discount
    t0 = time.perf_counter()
    al = blind_lower_bound(T, R, g)
    b0 = model.start
    while time.perf_counter() - t0 < time_limit:
        if (al @ b0).max() >= target:
            return time.perf_counter() - t0
        new, _, val = backup(al, beliefs, T, Z, R, g)
        keep = val >= (beliefs @ al.T).max(1)
        al = np.vstack([new[keep], al[(beliefs @ al.T).argmax(1)[~keep]]])
        al = np.unique(np.round(al, 12), axis=0)
    return float("inf")


def tiger_speed(runs: int = 5) -> None:
    m = read_pomdp(BENCH / "tiger.95.POMDP")
    PBVI(abs_gap=1e-3, time_limit=30).solve(m)                      # warm-up (numba cache, imports)
    times, res = [], None
    for _ in range(runs):
        t = time.perf_counter()
        res = PBVI(abs_gap=1e-3, time_limit=30).solve(m)
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    print(f"Tiger gap 1e-3: median {med:.3f} s over {runs} (min {min(times):.3f}), {res.status.value}, "
          f"[{res.lower:.5f}, {res.upper:.5f}], {res.extra['n_alpha']} vectors, {res.extra['n_beliefs']} beliefs; "
          f"target < 1 s: {'met' if med < 1 else 'NOT met'}; SARSOP's log: 0.02 s, [19.3711, 19.3721]")


def part_a(files: list[str], time_limit: float) -> None:
    print(f"\n{'file':26s} {'gap':>6s} {'status':10s} {'value':>10s} {'lower':>10s} {'upper':>10s} {'sec':>7s} "
          f"{'base s':>7s} {'ratio':>6s} check")
    for f in files:
        m = read_pomdp(BENCH / f)
        lb, ub, fibv = PART_A[f]
        for gap in (1e-3, 1e-5):
            r = PBVI(abs_gap=gap, time_limit=time_limit).solve(m)
            exact = abs(ub - lb) < 2e-5
            ok = (abs(r.value - lb) <= max(1e-4, gap)) if exact else (lb - max(1e-4, gap) <= r.value <= fibv)
            base = baseline_pbvi(m, r.policy.model.start[None] if r.extra["n_beliefs"] == 1 else
                                 _beliefs_of(m, r), r.lower - 1e-12, min(time_limit, 4 * r.wall_time_s + 1))
            ratio = r.wall_time_s / base if np.isfinite(base) else float("nan")
            print(f"{f:26s} {gap:6.0e} {r.status.value:10s} {r.value:10.5f} {r.lower:10.5f} {r.upper:10.5f} "
                  f"{r.wall_time_s:7.2f} {base:7.2f} {ratio:6.2f} {'OK' if ok else 'BAD'}", flush=True)


def _beliefs_of(model, result) -> np.ndarray:
    """Beliefs where the result's vectors are best, plus b0 (a fixed set for the baseline)."""
    rng = np.random.default_rng(0)
    B = [model.start]
    b, s = model.start, int(rng.choice(model.n_states, p=model.start))
    for _ in range(300):
        a = int(result.policy.act(b)) if rng.random() < 0.7 else int(rng.integers(model.n_actions))
        s, o, _ = model.sample_step(rng, s, a)
        b = model.belief_update(b, a, o)
        B.append(b)
    return np.unique(np.round(np.array(B), 12), axis=0)


def terminal_states(model) -> np.ndarray:
    """Goal/reset states (every row equals the start belief) and absorbing states (T[a, s, s] = 1 for all a)."""
    T = model.T
    reset = np.all(np.abs(T - model.start[None, None, :]).max(axis=2) < 1e-6, axis=0)
    absorbing = np.all(np.isclose(np.einsum("ass->as", T), 1.0), axis=0)
    return np.flatnonzero(reset | absorbing)


def large(time_limit: float, runs: int) -> None:
    print("\nLarge problems: simulated discounted reward (part-C protocol: <= 251 steps, runs end at the goal)")
    # tiger-grid's published figures (~2.3) match alpha.b0 of runs that go on after the goal (the
    # reset is part of that problem); hallway/hallway2 runs end at the goal; Tag's end when tagged.
    # Tag: a larger random-walk belief set (as Perseus), one Perseus stage per iteration, 4x the time.
    tag = {"max_beliefs": 3000, "n_random": 2500, "stages": 1, "upper_budget": 1e7}
    for f, opts, stop, tl in (("tiger-grid.POMDP", {}, False, 1), ("hallway.POMDP", {}, True, 1),
                              ("hallway2.POMDP", {}, True, 1), ("TagAvoid.pomdp", tag, True, 4)):
        m = read_pomdp(BENCH / f)
        opts = {"max_beliefs": 2000, "n_random": 500, **opts}
        r = PBVI(abs_gap=1e-3, time_limit=tl * time_limit, **opts).solve(m)
        term = terminal_states(m) if stop else np.zeros(0, dtype=int)
        est = r.policy.simulate(n_runs=runs, max_steps=251, seed=1, terminal=term)
        print(f"{f:18s} S={m.n_states} {r.status.value} in {r.wall_time_s:.0f} s: alpha.b0 {r.lower:.4f} "
              f"(upper {r.upper:.4f}), {r.extra['n_alpha']} vectors, {r.extra['n_beliefs']} beliefs; simulated "
              f"{est.mean:.3f} +- {est.half_width:.3f} ({runs} runs, {len(term)} terminal states) | {PART_C[f]}",
              flush=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="Tiger and a few small files only")
    p.add_argument("--large", action="store_true", help="also tiger-grid, hallway, hallway2 and Tag")
    p.add_argument("--time-limit", type=float, default=60.0, help="per solve (seconds)")
    p.add_argument("--runs", type=int, default=1000, help="simulated runs per large problem")
    a = p.parse_args(argv)
    if not BENCH.is_dir():
        sys.exit(f"{BENCH} not found")
    tiger_speed()
    files = ["tiger.95.POMDP", "1d.POMDP", "cheese.95.POMDP", "4x4.95.POMDP"] if a.quick else list(PART_A)
    part_a(files, a.time_limit)
    if a.large:
        large(a.time_limit, a.runs)


if __name__ == "__main__":
    main()
