"""Step-size convergence study behind the default RK4 step (recorded in docs/simulator.md).

Run: ``.venv/bin/python benchmarks/study_step_size.py [--damping C] [--seeds S] [--duration T]``.

For the 45 defects of the paper's training grid (3 types x 3 widths x 5 positions) and healthy
bearings, each with ``--seeds`` draws of the operating conditions (speed, loads, cage phase), the
signal is simulated noise-free with the step 1/(q fs) and 1/(2q fs); the table gives the largest,
95 %-quantile and median relative change of the RMS and of the amplitude spectrum up to the output
Nyquist frequency (``simulator.convergence``). The default step is the largest with all changes < 1 %.
"""

from __future__ import annotations

import argparse

import numpy as np

from simulator import Defect, Operation, plan
from simulator.convergence import relative_changes
from simulator.signal import simulate_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--damping", type=float, default=Operation().damping_n_s_m)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--q", type=int, nargs="+", default=[1, 2, 3, 4])
    args = ap.parse_args()
    grid = [d for d in plan("paper-train").defects[::3] if d.kind != "none"]
    defects = grid * args.seeds + [Defect()] * (5 * args.seeds)
    seeds = list(range(len(defects)))
    op = Operation(duration_s=args.duration, damping_n_s_m=args.damping)
    cache: dict[int, np.ndarray] = {}

    def run(q: int) -> np.ndarray:
        if q not in cache:
            opq = op.replace(dt_s=1.000001 / (q * op.fs_hz))
            cache[q] = simulate_batch(defects, seeds, None, opq, noise=False)[0].astype(float)
        return cache[q]

    print(f"c = {args.damping:g} N s/m, {len(defects)} signals of {args.duration:g} s, fs = {op.fs_hz:g} Hz")
    print("| q | step (µs) | RMS max | RMS median | spectrum max | spectrum p95 | spectrum median | n > 1 % | worst |")
    print("|---|---|---|---|---|---|---|---|---|")
    for q in args.q:
        ch = np.array([relative_changes(a, b) for a, b in zip(run(q), run(2 * q), strict=True)])
        w = defects[int(np.argmax(ch[:, 1]))]
        worst = f"{w.kind} {w.width_mm:g} mm {w.position_deg:g}°" if w.kind != "none" else "healthy"
        n_bad = int(np.sum(np.max(ch, axis=1) >= 0.01))
        print(f"| {q} | {1e6 / (q * op.fs_hz):.2f} | {ch[:, 0].max():.2%} | {np.median(ch[:, 0]):.3%} | "
              f"{ch[:, 1].max():.2%} | {np.quantile(ch[:, 1], 0.95):.2%} | {np.median(ch[:, 1]):.3%} | "
              f"{n_bad} | {worst} |")


if __name__ == "__main__":
    main()
