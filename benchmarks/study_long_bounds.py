"""Ten times the budget: how fast HSVI's bounds still move on hallway and tiger-grid after 60 s.

Run: ``.venv/bin/python benchmarks/study_long_bounds.py [--time-limit S] [--solver hsvi|sarsop] [PROBLEM ...]``
(default: hallway.POMDP and tiger-grid.POMDP, HSVI, 600 s each, one after the other: about 20 minutes).

A 5 % target (upper bound within 5 % of the lower bound on hallway and tiger-grid after 60 s) was once set.
``study_upper_ceiling.py`` shows that more backups on HSVI's points cannot get there; this study asks
whether more *time* (so, a faster implementation of the same search) could. It runs the solver for
``--time-limit`` seconds, keeps the trajectory (seconds, lower, upper) and prints the bounds at 1, 6, 60,
180 and 600 s, the upper bound's drop over the last decade of time (60 s to 600 s) and, at that rate, the
time the 5 % target (``upper <= 1.05 lower``) would take: ``600 * 10 ** ((upper - 1.05 lower) / drop)``.
An upper bound that falls like ``log t`` (as these do) needs a factor ``10 ** ((upper - target) / drop)``
more work, which is the figure to compare with any plausible speed-up of the backups.

Single-threaded BLAS is advisable (``OMP_NUM_THREADS=1``) so that two copies can share a two-core
machine without changing each other's times much. Written: ``benchmarks/results/long_bounds/``
(``PROBLEM_SOLVER.csv`` trajectories and ``summary.csv``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pomdp_suite import locate, trajectory, write_csv

from cbm_pomdp.finite.hsvi import HSVI, SARSOP
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.maintenance_chain import maintenance_chain

OUT = Path(__file__).resolve().parent / "results" / "long_bounds"
MARKS = (1.0, 6.0, 60.0, 180.0, 600.0)


def at(rows: list[tuple[float, float, float]], t: float) -> tuple[float, float]:
    """The bounds (lower, upper) held at ``t`` seconds: the last row at or before ``t``."""
    held = [r for r in rows if r[0] <= t]
    row = held[-1] if held else rows[0]
    return row[1], row[2]


def study(name: str, solver: str, limit: float) -> dict | None:
    path = locate(name)
    if path is None:
        print(f"{name}: missing")
        return None
    cls = HSVI if solver == "hsvi" else SARSOP
    res = cls(rel_gap=1e-3, time_limit=limit).solve(read_pomdp(path))
    rows = trajectory(res)
    write_csv(OUT / f"{name}_{solver}.csv", rows, ["seconds", "lower", "upper"])
    marks = [t for t in MARKS if t <= limit]
    print(f"\n{name} ({solver}, {res.wall_time_s:.0f} s, {res.status.value})")
    for t in marks:
        lo, up = at(rows, t)
        print(f"  {t:5.0f} s: lower {lo:.4f}  upper {up:.4f}  upper/lower - 1 = {up / lo - 1:6.2%}")
    lo_end, up_end = at(rows, limit)
    t_from = limit / 10
    _, up_from = at(rows, t_from)
    drop = up_from - up_end
    target = 1.05 * lo_end
    need = math.inf if drop <= 0 else limit * 10 ** ((up_end - target) / drop)
    print(f"  upper's drop from {t_from:g} s to {limit:g} s: {drop:.4f}; 5 % needs upper <= {target:.4f}; at this "
          f"rate that is {need:.3g} s ({need / 60:.3g}x the 60-s budget)")
    return {"problem": name, "solver": solver, "seconds": limit, "lower": lo_end, "upper": up_end,
            "upper_at_tenth": up_from, "drop_last_decade": drop, "target_upper": target,
            "seconds_needed_at_rate": need}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", default=["hallway.POMDP", "tiger-grid.POMDP"])
    ap.add_argument("--time-limit", type=float, default=600.0)
    ap.add_argument("--solver", choices=("hsvi", "sarsop"), default="hsvi")
    args = ap.parse_args()
    HSVI(time_limit=5).solve(maintenance_chain(3))  # compile the numba kernels before the clock runs
    rows = [r for p in args.problems if (r := study(p, args.solver, args.time_limit)) is not None]
    if rows:
        write_csv(OUT / "summary.csv", [list(r.values()) for r in rows], list(rows[0]))
        print(f"\nwritten: {OUT}")


if __name__ == "__main__":
    main()
