"""How well the solvers keep their wall-time limit (``cbm solve --time-limit``).

Run: ``.venv/bin/python benchmarks/bench_time_limit.py [--sections files cbm] [--limits 5 15]
[--files pentagon sunysb] [--cbm-limits 3 10]``

``files``: for each ``.POMDP`` file and limit it solves with a gap of 0 (so the limit always binds) and
prints the solver's own wall time and the overshoot ``seconds / limit - 1``. Every phase of the solver
(trials, point backups, Perseus stages, the upper sweep, the random walk) checks the clock inside its
loop, so the overshoot is one step of a phase, not a whole phase. The files come from
``../shared/pomdp-benchmarks`` (reference material, not shipped).

``cbm``: the whole command ``cbm solve --config pump.toml --rel-gap 0 --time-limit T`` (the shipped pump
example) for pbvi and hsvi, in a fresh process each, timed from outside: start-up (imports, reading
the config) and the exit count, as the user waits for them. The limit is the command's: the solver gets
what start-up left, less a reserve of a tenth (at most 1 s) for saving and exiting.

The target is 10 % or 1 s over the limit, whichever is larger.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1].parent / "shared" / "pomdp-benchmarks"


def _files(names: list[str], limits: list[float]) -> None:
    from cbm_pomdp.finite.pbvi import PBVI
    from cbm_pomdp.finite.pomdp_io import read_pomdp

    print(f"{'file':12s} {'limit s':>8s} {'solver s':>9s} {'overshoot':>10s} {'target':>8s} status")
    for name in names:
        path = BENCH / f"{name}.POMDP"
        if not path.is_file():
            print(f"{name:12s} (not found: {path})")
            continue
        model = read_pomdp(path)
        for limit in limits:
            res = PBVI(abs_gap=0.0, time_limit=limit).solve(model)
            over = res.wall_time_s - limit
            target = max(0.1 * limit, 1.0)
            print(f"{name:12s} {limit:8.1f} {res.wall_time_s:9.2f} {100 * over / limit:9.1f}% "
                  f"{'ok' if over <= target else 'OVER':>8s} {res.status.value}")


def _cbm(limits: list[float]) -> None:
    import os

    root = str(Path(__file__).resolve().parents[1])  # this checkout's cbm, whatever the folder it runs in
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "pump.toml"
        cfg.write_text(subprocess.run([sys.executable, "-m", "analysis.cli", "config", "show", "--example", "pump"],
                                      capture_output=True, text=True, check=True, env=env).stdout)
        print(f"{'solver':8s} {'limit s':>8s} {'command s':>10s} {'overshoot':>10s} {'target':>8s}")
        for solver in ("pbvi", "hsvi"):
            for limit in limits:
                t = time.perf_counter()
                subprocess.run([sys.executable, "-m", "analysis.cli", "solve", "--config", str(cfg), "--solver",
                                solver, "--rel-gap", "0", "--time-limit", str(limit), "--out",
                                str(Path(tmp) / "p.json")], capture_output=True, cwd=tmp, env=env)
                wall = time.perf_counter() - t
                over = wall - limit
                print(f"{solver:8s} {limit:8.1f} {wall:10.2f} {100 * over / limit:9.1f}% "
                      f"{'ok' if over <= max(0.1 * limit, 1.0) else 'OVER':>8s}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", nargs="+", choices=("files", "cbm"), default=["files", "cbm"])
    ap.add_argument("--limits", type=float, nargs="+", default=[5.0, 15.0])
    ap.add_argument("--files", nargs="+", default=["pentagon", "sunysb"])
    ap.add_argument("--cbm-limits", type=float, nargs="+", default=[3.0, 10.0])
    args = ap.parse_args()
    if "files" in args.sections:
        _files(args.files, args.limits)
    if "cbm" in args.sections:
        _cbm(args.cbm_limits)


if __name__ == "__main__":
    main()
