"""Suite benchmark of the finite-POMDP solvers: HSVI/SARSOP beside today's PBVI and a plain PBVI baseline.

Run: ``.venv/bin/python benchmarks/bench_pomdp_suite.py [--quick] [--sections certify,values,chains,correctness]
[--problems NAME ...] [--time-limit S] [--chains 8,16,32,64] [--out DIR]``

Everything runs in one process, so the ratios compare solvers on the same machine under the same load.

1. ``certify``: seconds to certify ``upper - lower <= 1e-3 |V*|`` at b0 on tiger.95, 4x4.95, cheese.95,
   shuttle.95, mini-hall2 and 4x5x2.95 for HSVI and SARSOP sampling (``cbm_pomdp.finite.hsvi``) and today's
   PBVI (``cbm_pomdp.finite.pbvi``); beside them the seconds that the plain vectorised PBVI of
   ``benchmarks/baseline_pbvi.py`` needs to reach the same lower bound without a certificate (medians of
   5 runs where a run takes under 2 s). Target: HSVI's time <= the baseline's.
2. ``values``: lower and upper bounds at b0 after ``--time-limit`` seconds (default 60) on hallway,
   hallway2, tiger-grid and RockSample_4_4 (targets: lower >= 1.00, 0.47, 2.25, 17.92; upper within 5 % of
   the lower bound on hallway and tiger-grid), for HSVI and PBVI; trajectories (seconds, lower, upper) to
   ``DIR/trajectories/*.csv`` and ``DIR/values.png``.
3. ``chains``: maintenance chains (``cbm_pomdp.maintenance_chain``) with 8, 16, 32 and 64 wear levels
   plus failure, relative gap after ``--time-limit`` seconds (target 0.5 % for 9, 17 and 33 states), HSVI
   (LP upper bound) beside HSVI with the sawtooth (``hsvi-st``, ``lp_upper_budget=0``) and PBVI;
   ``DIR/chains.png``.
4. ``correctness``: every reference problem's bounds bracket the reference value (REFERENCE_VALUES part A,
   ``tests/data/pomdp/reference_values.csv`` plus the CC BY-NC rows), and the simulated discounted return of
   the returned policy (``--runs`` runs, default 5000, to a horizon where ``gamma^t`` is below 1e-6) is
   compatible with the bounds: its 99.75 % interval (95 % jointly over the 20 problems, Bonferroni) meets
   ``[lower, upper]``.

5. ``maintenance``: the realistic maintenance problems of ``benchmarks/problems/`` (gearbox: 4 alive states,
   3 labels mapped to non-adjacent states; bearing: 5 and 4; transformer: 6 and 3; conveyor: 7 and 4; all
   with imperfect inspection, sudden failure and per-state costs), long-run average and discounted
   (:data:`DISCOUNTS`), relative gap after ``--time-limit`` seconds (target 0.1 %) for ``auto``
   (:mod:`cbm_pomdp.solvers.auto`) beside the in-run baseline, the policy solver alone (RenewalPBVI; the
   flat model's HSVI-then-PBVI when discounted), which was ``auto`` before; which method gave each bound, and
   the load average at the end of each run (the machine is shared).
6. ``startup``: whole-process seconds of ``cbm solve --pomdp FILE --abs-gap 1e-3`` (second of two runs, from
   the command to the certified answer) on tiger.95, cheese.95, shuttle.95, mini-hall2, 4x5x2.95 and network,
   against the bare interpreter's start (``python -c pass``) in the same run, and SARSOP's ``pomdpsol``
   (``--precision 1e-3``) when a binary is given.
7. ``versus``: bounds after ``--time-limit`` seconds, ``auto`` against SARSOP's ``pomdpsol`` on the same files
   one after the other (hallway, hallway2, tiger-grid, RockSample_4_4, TagAvoid); without a binary
   (``--sarsop PATH``, else ``pomdpsol`` on the PATH) it says so and runs ours alone.

Files come from ``tests/data/pomdp`` first, else ``../shared/pomdp-benchmarks``; a problem found in neither is
reported as missing.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline_pbvi import pbvi_time_to

from cbm_pomdp.finite.hsvi import HSVI, SARSOP
from cbm_pomdp.finite.pbvi import PBVI
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.maintenance_chain import maintenance_chain

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "benchmarks" / "problems"
#: discount per step of the discounted runs (weekly, weekly, monthly, daily steps)
DISCOUNTS = {"gearbox": 0.998, "bearing": 0.998, "transformer": 0.995, "conveyor": 0.9995}
STARTUP = ["tiger.95.POMDP", "cheese.95.POMDP", "shuttle.95.POMDP", "mini-hall2.POMDP", "4x5x2.95.POMDP",
           "network.POMDP"]
VERSUS = ["hallway.POMDP", "hallway2.POMDP", "tiger-grid.POMDP", "RockSample_4_4.pomdp", "TagAvoid.pomdp"]
DATA = ROOT / "tests" / "data" / "pomdp"
SHARED = ROOT.parent / "shared" / "pomdp-benchmarks"

#: REFERENCE_VALUES.md part A: (LB, UB); LB == UB is V*(b0) to 5 d.p.
PART_A = {
    "tiger.95.POMDP": (19.37137, 19.37137), "tiger.aaai.POMDP": (1.93344, 1.93344), "1d.POMDP": (1.26034, 1.26034),
    "1d.noisy.POMDP": (1.24162, 1.24170), "paint.95.POMDP": (3.29360, 3.29360),
    "stand-tiger.95.POMDP": (50.37724, 50.37724), "web-ad.POMDP": (0.80382, 0.80486),
    "mcc-example1.POMDP": (0.37964, 0.37964), "web-mall.POMDP": (6.90422, 6.90423),
    "network.POMDP": (293.18529, 301.31662), "parr95.95.POMDP": (7.20104, 7.20104),
    "shuttle.95.POMDP": (32.88972, 32.88972), "marking.POMDP": (2.75223, 2.75223),
    "4x3.95.POMDP": (1.88988, 1.90051), "cheese.95.POMDP": (3.48620, 3.48621),
    "saci-s12-a6-z5.95.POMDP": (14.83447, 14.83447), "mini-hall2.POMDP": (2.71428, 2.71428),
    "4x4.95.POMDP": (3.73227, 3.73227), "milos-aaai97.POMDP": (44.24611, 80.53320),
    "4x5x2.95.POMDP": (2.08251, 2.46863),
}
CERTIFY = ["tiger.95.POMDP", "4x4.95.POMDP", "cheese.95.POMDP", "shuttle.95.POMDP", "mini-hall2.POMDP",
           "4x5x2.95.POMDP"]
#: lower-bound targets after 60 s; upper within 5 % of the lower bound where marked
#: normal quantile of a 99.75 % interval: 95 % jointly over the 20 problems of section 4 (Bonferroni)
Z_FAMILY = 3.0233
VALUES = {"hallway.POMDP": (1.00, True), "hallway2.POMDP": (0.47, False), "tiger-grid.POMDP": (2.25, True),
          "RockSample_4_4.pomdp": (17.92, False)}


def locate(name: str) -> Path | None:
    for folder in (DATA, SHARED):
        if (folder / name).is_file():
            return folder / name
    return None


def models(names: list[str], width: int):
    """``(name, model)`` for each file found; a line ``NAME missing`` for the others."""
    for name in names:
        path = locate(name)
        if path is None:
            print(f"{name:{width}s} missing")
            continue
        yield name, read_pomdp(path)


def write_csv(path: Path, rows, header) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def trajectory(res) -> list[tuple[float, float, float]]:
    """(seconds, lower, upper) rows of a result (PBVI's history rows start with the iteration)."""
    return [tuple(h[-3:]) for h in res.history]


def time_to(res, target_gap: float) -> float:
    for t, lo, up in trajectory(res):
        if up - lo <= target_gap:
            return t
    return res.wall_time_s if res.success else math.inf


def certify(names: list[str], limit: float, out: Path, repeats: int = 5) -> list[dict]:
    print(f"\n1. Time to certify a gap of 1e-3 |V*| at b0 (limit {limit:g} s per solver; median of {repeats} "
          "runs where a run takes under 2 s)")
    print(f"{'problem':18s} {'V*':>9s} {'hsvi s':>7s} {'sarsop s':>8s} {'pbvi s':>7s} {'base s':>7s} "
          f"{'hsvi/base':>9s} {'hsvi/pbvi':>9s} {'hsvi [lower, upper]':>22s} bracket")
    rows = []
    for name, m in models(names, 18):
        ref = PART_A[name][0]
        gap = 1e-3 * abs(ref)
        solvers = {"hsvi": HSVI(abs_gap=gap, rel_gap=None, time_limit=limit),
                   "sarsop": SARSOP(abs_gap=gap, rel_gap=None, time_limit=limit),
                   "pbvi": PBVI(abs_gap=gap, time_limit=limit)}
        res, secs = {}, {}
        for tag, solver in solvers.items():
            runs = [solver.solve(m)]
            while runs[0].wall_time_s < 2.0 and len(runs) < repeats:   # short solves: median of `repeats`
                runs.append(solver.solve(m))
            res[tag] = runs[0]
            secs[tag] = statistics.median(r.wall_time_s if r.success else math.inf for r in runs)
        h = res["hsvi"]
        base = [pbvi_time_to(m, h.lower, time_limit=limit)[0]]
        while base[0] < 2.0 and len(base) < repeats:
            base.append(pbvi_time_to(m, h.lower, time_limit=limit)[0])
        tb = statistics.median(base)
        th, ts, tp = secs["hsvi"], secs["sarsop"], secs["pbvi"]
        s, p = res["sarsop"], res["pbvi"]
        ok = h.lower <= PART_A[name][1] + 1e-5 and h.upper >= PART_A[name][0] - 1e-5
        rows.append({"problem": name, "v_ref": ref, "hsvi_s": th, "sarsop_s": ts, "pbvi_s": tp, "baseline_s": tb,
                     "hsvi_over_baseline": th / tb, "hsvi_over_pbvi": th / tp, "lower": h.lower, "upper": h.upper,
                     "bracket": ok})
        print(f"{name:18s} {ref:9.5f} {th:7.2f} {ts:8.2f} {tp:7.2f} {tb:7.2f} {th / tb:9.2f} {th / tp:9.2f} "
              f"[{h.lower:9.5f}, {h.upper:9.5f}] {'OK' if ok else 'BAD'}", flush=True)
        for res, tag in ((h, "hsvi"), (s, "sarsop"), (p, "pbvi")):
            write_csv(out / "trajectories" / f"certify_{name}_{tag}.csv", trajectory(res),
                      ["seconds", "lower", "upper"])
    write_csv(out / "certify.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    return rows


def values(names: list[str], limit: float, out: Path) -> list[dict]:
    print(f"\n2. Bounds at b0 after {limit:g} s (lower-bound target; upper within 5 % where marked)")
    print(f"{'problem':20s} {'solver':6s} {'lower':>9s} {'upper':>9s} {'up/lo-1':>8s} {'t(lower>=target)':>16s} "
          "verdict")
    rows, curves = [], {}
    for name, m in models(names, 20):
        target, need_up = VALUES[name]
        for tag, solver in (("hsvi", HSVI(rel_gap=1e-3, time_limit=limit)),
                            ("pbvi", PBVI(abs_gap=1e-3, time_limit=limit, max_beliefs=2000, n_random=500))):
            r = solver.solve(m)
            tr = trajectory(r)
            t_hit = next((t for t, lo, _ in tr if lo >= target), math.inf)
            rel = r.upper / r.lower - 1.0
            ok = r.lower >= target and (not need_up or rel <= 0.05)
            rows.append({"problem": name, "solver": tag, "lower": r.lower, "upper": r.upper, "rel": rel,
                         "t_target_s": t_hit, "ok": ok})
            curves[(name, tag)] = tr
            print(f"{name:20s} {tag:6s} {r.lower:9.5f} {r.upper:9.5f} {rel:8.2%} {t_hit:16.1f} "
                  f"{'met' if ok else 'NOT met'}", flush=True)
            write_csv(out / "trajectories" / f"values_{name}_{tag}.csv", tr, ["seconds", "lower", "upper"])
    write_csv(out / "values.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    plot(curves, out / "values.png", "bounds at b0 (reward)")
    return rows


def chains(levels: list[int], limit: float, out: Path) -> list[dict]:
    print(f"\n3. Maintenance chains (k wear levels + failure, discount 0.95, costs): relative gap after {limit:g} s")
    print(f"{'states':>6s} {'solver':7s} {'lower':>9s} {'upper':>9s} {'rel gap':>8s} {'t(0.5 %)':>9s}")
    rows, curves = [], {}
    for k in levels:
        m = maintenance_chain(k)
        for tag, solver in (("hsvi", HSVI(rel_gap=5e-3, time_limit=limit)),
                            ("hsvi-st", HSVI(rel_gap=5e-3, time_limit=limit, lp_upper_budget=0)),
                            ("pbvi", PBVI(abs_gap=0.0, time_limit=limit))):
            r = solver.solve(m)
            tr = trajectory(r)
            t_hit = next((t for t, lo, up in tr if up - lo <= 5e-3 * max(abs(lo), abs(up))), math.inf)
            rel = (r.upper - r.lower) / max(abs(r.upper), abs(r.lower))
            rows.append({"states": k + 1, "solver": tag, "lower": r.lower, "upper": r.upper, "rel_gap": rel,
                         "t_half_percent_s": t_hit})
            curves[(f"chain{k + 1}", tag)] = tr
            print(f"{k + 1:6d} {tag:7s} {r.lower:9.4f} {r.upper:9.4f} {rel:8.3%} {t_hit:9.1f}", flush=True)
            write_csv(out / "trajectories" / f"chain{k + 1}_{tag}.csv", tr, ["seconds", "lower", "upper"])
    write_csv(out / "chains.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    plot(curves, out / "chains.png", "bounds at b0 (cost)")
    return rows


def correctness(limit: float, runs: int) -> int:
    print(f"\n4. Correctness: bounds bracket the reference; simulated return ({runs} runs, 99.75 % interval) "
          "meets [lower, upper]")
    bad = 0
    for name, m in models(list(PART_A), 26):
        lb, ub = PART_A[name]
        r = HSVI(rel_gap=1e-4, time_limit=limit).solve(m)
        steps = int(math.log(1e-6) / math.log(m.discount)) + 1
        est = r.policy.simulate(n_runs=runs, max_steps=steps, seed=1)
        bracket = r.lower <= ub + 1e-5 and r.upper >= lb - 1e-5
        hw = est.half_width * Z_FAMILY / 1.959963984540054            # Bonferroni over the problems
        sim_ok = est.mean + hw >= r.lower - 1e-9 and est.mean - hw <= r.upper + 1e-9
        bad += not (bracket and sim_ok)
        print(f"{name:26s} {r.status.value:10s} [{r.lower:10.5f}, {r.upper:10.5f}] ref [{lb:.5f}, {ub:.5f}] "
              f"{'OK ' if bracket else 'BAD'} sim {est.mean:9.4f} +- {hw:.4f} {'OK' if sim_ok else 'BAD'}",
              flush=True)
    return bad


def maintenance(names: list[str], limit: float, out: Path) -> list[dict]:
    """Section 5 (module docstring)."""
    from cbm_pomdp.case import load_case
    from cbm_pomdp.observe.belief import MaintenancePOMDP
    from cbm_pomdp.solvers.auto import AutoMaintenance
    from cbm_pomdp.solvers.discounted import DiscountedSolver
    from cbm_pomdp.solvers.pbvi import RenewalPBVI

    print(f"\n5. Realistic maintenance problems: relative gap after {limit:g} s (target 0.1 %); auto against the "
          "policy solver alone (the in-run baseline)")
    print(f"{'problem':12s} {'objective':10s} {'solver':9s} {'lower':>13s} {'upper':>13s} {'rel gap':>8s} "
          f"{'seconds':>8s} {'gap/base':>8s} lower / upper bound from")
    rows = []
    for name in names:
        case = load_case(PROBLEMS / f"{name}.toml")
        base_pomdp = case.pomdp
        for objective in ("average", "discounted"):
            pomdp = base_pomdp if objective == "average" else MaintenancePOMDP(
                dataclasses.replace(case.problem, discount=DISCOUNTS[name]), base_pomdp.obs)
            baseline = (RenewalPBVI(rel_gap=1e-3, time_limit=limit) if objective == "average"
                        else DiscountedSolver(method="auto", rel_gap=1e-3, time_limit=limit))
            res = {"baseline": baseline.solve(pomdp), "auto": AutoMaintenance(rel_gap=1e-3, time_limit=limit)
                   .solve(pomdp)}
            gap = {k: (r.upper - r.lower) / max(abs(r.upper), abs(r.lower)) for k, r in res.items()}
            for tag in ("baseline", "auto"):
                r = res[tag]
                src = r.extra.get("lower_source", r.method)
                up = r.extra.get("upper_source", r.method)
                rows.append({"problem": name, "alive": pomdp.m, "labels": pomdp.n_obs, "objective": objective,
                             "solver": tag, "lower": r.lower, "upper": r.upper, "rel_gap": gap[tag],
                             "seconds": r.wall_time_s, "certified": gap[tag] <= 1e-3, "lower_from": src,
                             "upper_from": up, "load": os.getloadavg()[0]})
                ratio = gap[tag] / gap["baseline"] if gap["baseline"] > 0 else math.nan
                print(f"{name:12s} {objective:10s} {tag:9s} {r.lower:13.6g} {r.upper:13.6g} {gap[tag]:8.3%} "
                      f"{r.wall_time_s:8.1f} {ratio:8.2f} {src} / {up}  (load {os.getloadavg()[0]:.1f})", flush=True)
            ok = res["auto"].lower <= res["baseline"].upper * (1 + 1e-9) and \
                res["baseline"].lower <= res["auto"].upper * (1 + 1e-9)
            if not ok:
                print(f"{name:12s} {objective:10s} BAD: the two solvers' intervals do not overlap")
    write_csv(out / "maintenance.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    return rows


def sarsop_binary(given: str | None) -> str | None:
    """The SARSOP ``pomdpsol`` to run beside ours: ``--sarsop PATH``, else ``pomdpsol`` on the PATH."""
    path = given or shutil.which("pomdpsol")
    return path if path and Path(path).is_file() else None


def run_sarsop(binary: str, path: Path, precision: float, limit: float | None) -> dict:
    """Wall seconds and the final ``[LBound, UBound]`` of one ``pomdpsol`` run (its policy goes to a temp dir)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [binary, str(path), "--precision", f"{precision:g}", "-o", str(Path(tmp) / "out.policy")]
        if limit is not None:
            cmd += ["--timeout", f"{limit:g}"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
        secs = time.perf_counter() - t0
    rows = re.findall(r"^\s*([0-9.e+-]+)\s+\d+\s+\d+\s+(-?[0-9.e+-]+)\s+(-?[0-9.e+-]+)\s+[0-9.e+-]+\s+\d+\s+\d+\s*$",
                      proc.stdout, flags=re.M)
    lo, up = (float(rows[-1][1]), float(rows[-1][2])) if rows else (math.nan, math.nan)
    return {"seconds": secs, "lower": lo, "upper": up, "returncode": proc.returncode}


def whole_process(path: Path, abs_gap: float = 1e-3) -> tuple[float, dict]:
    """Wall seconds of ``cbm solve --pomdp FILE --abs-gap G --format json`` and its JSON."""
    import json

    cbm = Path(sys.executable).with_name("cbm")
    t0 = time.perf_counter()
    proc = subprocess.run([str(cbm), "solve", "--pomdp", str(path), "--abs-gap", f"{abs_gap:g}", "--format",
                           "json"], capture_output=True, text=True)
    secs = time.perf_counter() - t0
    return secs, json.loads(proc.stdout) if proc.stdout.strip() else {}


def startup(names: list[str], sarsop: str | None, out: Path) -> list[dict]:
    """Section 6 (module docstring)."""
    print("\n6. Whole process, command to certified answer (abs gap 1e-3; second of two runs)")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = time.perf_counter() - t0
    print(f"bare interpreter start: {bare:.3f} s" + ("" if sarsop else "; SARSOP binary absent (--sarsop PATH)"))
    print(f"{'problem':18s} {'ours s':>7s} {'status':>10s} {'ours/bare':>9s} {'sarsop s':>8s} {'ours/sarsop':>11s}")
    rows = []
    for name, _ in models(names, 18):
        path = locate(name)
        whole_process(path)                                            # the first run fills the caches
        secs, d = whole_process(path)
        ss = run_sarsop(sarsop, path, 1e-3, None)["seconds"] if sarsop else math.nan
        rows.append({"problem": name, "ours_s": secs, "status": d.get("status"), "bare_s": bare, "sarsop_s": ss})
        print(f"{name:18s} {secs:7.2f} {str(d.get('status')):>10s} {secs / bare:9.1f} {ss:8.2f} {secs / ss:11.2f}",
              flush=True)
    write_csv(out / "startup.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    return rows


def versus(names: list[str], limit: float, sarsop: str | None, out: Path) -> list[dict]:
    """Section 7 (module docstring)."""
    from cbm_pomdp import solve

    print(f"\n7. Bounds at b0 after {limit:g} s: auto beside SARSOP's pomdpsol, one after the other"
          + ("" if sarsop else " (SARSOP binary absent: --sarsop PATH; ours alone)"))
    print(f"{'problem':20s} {'ours lower':>11s} {'ours upper':>11s} {'sarsop lower':>12s} {'sarsop upper':>12s} "
          "verdict")
    rows = []
    for name, m in models(names, 20):
        r = solve(m, "auto", abs_gap=1e-3, rel_gap=None, time_limit=limit)
        s = run_sarsop(sarsop, locate(name), 1e-3, limit) if sarsop else {"lower": math.nan, "upper": math.nan}
        tight = r.lower >= s["lower"] - 1e-9 and r.upper <= s["upper"] + 1e-9 if sarsop else None
        rows.append({"problem": name, "lower": r.lower, "upper": r.upper, "sarsop_lower": s["lower"],
                     "sarsop_upper": s["upper"], "at_least_as_tight": tight})
        verdict = "" if tight is None else ("as tight or tighter on both" if tight else "looser on a bound")
        print(f"{name:20s} {r.lower:11.4f} {r.upper:11.4f} {s['lower']:12.4f} {s['upper']:12.4f} {verdict}",
              flush=True)
    write_csv(out / "versus.csv", [list(r.values()) for r in rows], list(rows[0]) if rows else [])
    return rows


def plot(curves: dict, path: Path, ylabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({k[0] for k in curves})
    if not names:
        return
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        for (n, tag), tr in curves.items():
            if n != name or not tr:
                continue
            t, lo, up = np.array(tr).T
            line, = ax.step(t, lo, where="post", label=f"{tag} lower")
            ax.step(t, up, where="post", ls="--", color=line.get_color(), label=f"{tag} upper")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("seconds")
        ax.set_ylabel(ylabel)
        lo_all = [v for (n, _), tr in curves.items() if n == name for _, v, _ in tr]
        up_all = [v for (n, _), tr in curves.items() if n == name for _, _, v in tr]
        if lo_all:
            span = max(up_all) - min(lo_all)
            ax.set_ylim(np.percentile(lo_all, 30) - 0.05 * span, np.percentile(up_all, 70) + 0.05 * span)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="certify on three small problems, 10-s values, 2 chains")
    p.add_argument("--sections", default="certify,values,chains,correctness,maintenance,startup,versus")
    p.add_argument("--problems", nargs="*", help="restrict sections 1-2 to these files")
    p.add_argument("--time-limit", type=float, default=60.0, help="seconds for sections 2-3 (per solver)")
    p.add_argument("--certify-limit", type=float, default=60.0, help="seconds per solver in section 1")
    p.add_argument("--chains", default="8,16,32,64", help="wear levels of the maintenance chains")
    p.add_argument("--runs", type=int, default=5000, help="simulated runs per problem in section 4")
    p.add_argument("--maintenance", default="gearbox,bearing,transformer,conveyor",
                   help="problems of benchmarks/problems/ for section 5")
    p.add_argument("--sarsop", default=None, help="path of SARSOP's pomdpsol (default: pomdpsol on the PATH)")
    p.add_argument("--out", type=Path, default=Path("bench-pomdp-suite"), help="folder for CSV and PNG files")
    a = p.parse_args(argv)
    sections = set(a.sections.split(","))
    cert, vals, levels = CERTIFY, list(VALUES), [int(x) for x in a.chains.split(",") if x]
    limit = a.time_limit
    if a.quick:
        cert, vals, levels, limit = CERTIFY[:3], ["tiger-grid.POMDP"], [8], min(limit, 10.0)
    maint, start, vs = [x for x in a.maintenance.split(",") if x], STARTUP, VERSUS
    if a.quick:
        maint, start, vs = maint[:1], start[:2], vs[-1:]
    if a.problems:
        cert = [n for n in cert if n in a.problems] or [n for n in a.problems if n in PART_A]
        vals = [n for n in vals if n in a.problems]
        start = [n for n in start if n in a.problems]
        vs = [n for n in vs if n in a.problems]
    sarsop = sarsop_binary(a.sarsop)
    a.out.mkdir(parents=True, exist_ok=True)
    HSVI(time_limit=5).solve(maintenance_chain(3))                  # compile the numba kernels first
    PBVI(abs_gap=1e-2, time_limit=5).solve(maintenance_chain(3))
    t0 = time.perf_counter()
    if "certify" in sections:
        certify(cert, a.certify_limit, a.out)
    if "values" in sections:
        values(vals, limit, a.out)
    if "chains" in sections:
        chains(levels, limit, a.out)
    if "maintenance" in sections:
        maintenance(maint, limit, a.out)
    if "startup" in sections:
        startup(start, sarsop, a.out)
    if "versus" in sections:
        versus(vs, limit, sarsop, a.out)
    bad = correctness(min(limit, 20.0), a.runs) if "correctness" in sections else 0
    print(f"\ntotal {time.perf_counter() - t0:.0f} s; outputs in {a.out}/")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
