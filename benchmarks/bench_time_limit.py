"""How well the point-based solvers keep their wall-time limit (``cbm solve --time-limit``).

Run: ``.venv/bin/python benchmarks/bench_time_limit.py [--limits 5 15] [--files pentagon sunysb]``

For each file and limit it solves with a gap of 0 (so the limit always binds) and prints the solver's
own wall time and the overshoot ``seconds / limit - 1``; the target is 10 % or 1 s, whichever is larger.
Every phase of the solver (trials, point backups, Perseus stages, the upper sweep, the random walk)
checks the clock inside its loop, so the overshoot is one step of a phase, not a whole phase. The
files come from ``../shared/pomdp-benchmarks`` (reference material, not shipped).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cbm_pomdp.finite.pbvi import PBVI
from cbm_pomdp.finite.pomdp_io import read_pomdp

BENCH = Path(__file__).resolve().parents[1].parent / "shared" / "pomdp-benchmarks"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", type=float, nargs="+", default=[5.0, 15.0])
    ap.add_argument("--files", nargs="+", default=["pentagon", "sunysb"])
    args = ap.parse_args()
    print(f"{'file':12s} {'limit s':>8s} {'solver s':>9s} {'overshoot':>10s} {'target':>8s} status")
    for name in args.files:
        model = read_pomdp(BENCH / f"{name}.POMDP")
        for limit in args.limits:
            res = PBVI(abs_gap=0.0, time_limit=limit).solve(model)
            over = res.wall_time_s - limit
            target = max(0.1 * limit, 1.0)
            print(f"{name:12s} {limit:8.1f} {res.wall_time_s:9.2f} {100 * over / limit:9.1f}% "
                  f"{'ok' if over <= target else 'OVER':>8s} {res.status.value}")


if __name__ == "__main__":
    main()
