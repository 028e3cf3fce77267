"""Simulator performance: throughput, speed-up over solve_ivp, peak memory of a 1,000-signal run.

Run: ``.venv/bin/python benchmarks/bench_simulator.py`` (``--quick`` for a smaller run).

1. Throughput: simulated signal-seconds per wall-clock second of ``simulator.simulate`` (random
   protocol, default settings: 1 s signals, 20 kHz, RK4 step 16.7 µs, noise), with 1 and 2 threads;
   also per CPU second of the process, which on a shared machine tells what dedicated cores give.
2. Speed-up: the same signal (same initial-value problem, same decimated output) integrated by the
   compiled RK4 kernel (1 thread) and by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol scaled
   to the state, NumPy right-hand side in ``simulator.reference``), side by side in this process;
   reports the ratio of wall times per simulated second and how far the two outputs differ.
3. Machine overhead: the same signals with a transfer path (two resonances) and a healthy
   background (broadband, shaft harmonics) switched on, against the bare bearing, same process.
4. Peak memory: ``cbm simulate --protocol random --n 1000`` in a subprocess, maximum resident set
   size from ``resource.getrusage(RUSAGE_CHILDREN)``, against the RSS of an idle interpreter that
   imports the same libraries.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def machine_overhead(n: int) -> tuple[float, float]:
    """Wall seconds of ``n`` 1 s signals without and with the transfer path and background (1 thread)."""
    from simulator import Operation, simulate
    from simulator.machine import Background, Resonance, TransferPath

    op = Operation()
    tp = TransferPath((Resonance(4000.0, 0.05, 6.0), Resonance(8000.0, 0.03, 10.0)))
    bg = Background(1.0, (0.5, 0.2), 0.2)
    simulate("random", n=2, seed=0, operation=op.replace(duration_s=0.05), workers=1)
    t = time.perf_counter()
    simulate("random", n=n, seed=1, operation=op, workers=1)
    bare = time.perf_counter() - t
    t = time.perf_counter()
    simulate("random", n=n, seed=1, operation=op, workers=1, transfer=tp, background=bg)
    return bare, time.perf_counter() - t


def throughput(n: int, threads: int) -> tuple[float, float]:
    """(signal-seconds per wall second, signal-seconds per CPU second of this process)."""
    from simulator import Operation, simulate

    op = Operation()
    simulate("random", n=2, seed=0, operation=op.replace(duration_s=0.05), workers=threads)  # compile / warm up
    t, c = time.perf_counter(), time.process_time()
    bank = simulate("random", n=n, seed=1, operation=op, workers=threads)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    return len(bank) * op.duration_s / wall, len(bank) * op.duration_s / cpu


def versus_solve_ivp(duration_s: float, reps: int) -> dict:
    import numba

    from simulator import BearingGeometry, Defect, Operation
    from simulator import signal as sig
    from simulator.reference import integrate_reference

    g = BearingGeometry()
    op = Operation(duration_s=duration_s)
    d = Defect("inner", 0.5, -90)
    prep = sig.prepare([d], [5], g, op)
    numba.set_num_threads(1)
    sig._run_kernel(prep, np.arange(1), g, op)  # compile
    t = time.perf_counter()
    for _ in range(reps):
        kern = sig._run_kernel(prep, np.arange(1), g, op)[0]  # integration + decimation, as in production
    t_kernel = (time.perf_counter() - t) / reps
    t = time.perf_counter()
    ref = integrate_reference(prep, 0, g, op, method="RK45", rtol=1e-6)
    t_ivp = time.perf_counter() - t
    sim_s = prep.n_steps * prep.dt
    return {
        "simulated_s": sim_s,
        "kernel_s_per_sim_s": t_kernel / sim_s,
        "solve_ivp_s_per_sim_s": t_ivp / sim_s,
        "speedup": t_ivp / t_kernel,
        "relative_difference": float(np.linalg.norm(kern - ref) / np.linalg.norm(ref)),
    }


def peak_memory(n: int, duration_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bank.npz"
        cbm = [sys.executable, "-c", "from analysis.cli.app import main; main()"]
        idle = subprocess.run(
            [sys.executable, "-c", "import resource, numpy, scipy.signal, pandas, numba, simulator, analysis.cli.app;"
             "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"],
            capture_output=True, text=True, check=True, cwd=ROOT)
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t = time.perf_counter()
        subprocess.run([*cbm, "simulate", "--protocol", "random", "--n", str(n), "--duration", str(duration_s),
                        "--out", str(out), "--no-progress"], check=True, cwd=ROOT, capture_output=True)
        wall = time.perf_counter() - t
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        size = out.stat().st_size
    return {
        "n_signals": n,
        "duration_s": duration_s,
        "peak_rss_mb": peak_kb / 1024 if peak_kb > before else float("nan"),
        "idle_rss_mb": int(idle.stdout.strip()) / 1024,
        "file_mb": size / 2**20,
        "wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller runs (CI smoke test)")
    ap.add_argument("--mem-n", type=int, default=1000)
    ap.add_argument("--mem-duration", type=float, default=1.0)
    args = ap.parse_args()
    n = 8 if args.quick else 64
    print(f"== throughput: {n} signals of 1 s, default settings (os.cpu_count() = {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f})")
    for threads in (1, 2):
        wall, cpu = throughput(n, threads)
        print(f"  {threads} thread(s): {wall:7.1f} signal-s per wall s; {cpu:7.1f} per CPU s, i.e. "
              f"{cpu * threads:7.1f} per wall s on {threads} dedicated core(s)")
    bare, machine = machine_overhead(n)
    print(f"== transfer path (2 resonances) + background, {n} signals, 1 thread: {machine:.2f} s against "
          f"{bare:.2f} s bare ({(machine / bare - 1) * 100:+.0f} %)")
    print("== compiled RK4 vs solve_ivp (RK45, rtol 1e-6), same model and output, 1 thread")
    r = versus_solve_ivp(0.05 if args.quick else 0.2, 3 if args.quick else 10)
    print(f"  simulated {r['simulated_s']:.3f} s: kernel {r['kernel_s_per_sim_s'] * 1e3:.2f} ms per simulated s, "
          f"solve_ivp {r['solve_ivp_s_per_sim_s']:.2f} s per simulated s")
    print(f"  speed-up {r['speedup']:.0f}x; outputs differ by {r['relative_difference']:.2e} (relative L2)")
    print(f"== peak memory: cbm simulate --protocol random --n {args.mem_n} --duration {args.mem_duration}")
    m = peak_memory(10 if args.quick else args.mem_n, args.mem_duration)
    print(f"  peak RSS {m['peak_rss_mb']:.0f} MB (idle interpreter with the same imports {m['idle_rss_mb']:.0f} MB); "
          f"file {m['file_mb']:.0f} MB; wall {m['wall_s']:.1f} s "
          f"({m['n_signals'] * m['duration_s'] / m['wall_s']:.1f} signal-s/s incl. start-up and writing)")


if __name__ == "__main__":
    main()
