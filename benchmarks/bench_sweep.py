"""Sweep throughput: the same small cost grid serially, on a local process pool and on a dask LocalCluster.

Prints points per second of each executor and the speed-up over the serial run (same process, same
grid, results checked identical). The POMDP is solved at every point (gap 5 %) unless --no-pomdp.
Run: ``.venv/bin/python benchmarks/bench_sweep.py [--workers 2] [--points 8] [--no-pomdp]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import pandas as pd


def main() -> None:
    from analysis.sweeps.grid import VOLATILE_COLUMNS, SweepSettings, run_sweep
    from cbm_pomdp.observe.bank import default_bank

    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--no-pomdp", action="store_true")
    args = ap.parse_args()
    settings = SweepSettings(pomdp=not args.no_pomdp, rel_gap=0.05, time_limit=120)
    axes = [f"C_I=0.5:8:{args.points}"]
    bank = default_bank()
    # warm-up: numba compilation in this process (the pool's workers compile on their own)
    run_sweep(["C_I=2:2:1"], bank=bank, settings=settings, workers=1, progress=False)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        results["serial"] = run_sweep(axes, bank=bank, settings=settings, store=f"{tmp}/a", workers=1, progress=False)
        t_serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        results["pool"] = run_sweep(axes, bank=bank, settings=settings, store=f"{tmp}/b", workers=args.workers,
                                    progress=False)
        t_pool = time.perf_counter() - t0
        from distributed import LocalCluster

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                          host="127.0.0.1") as cluster:
            t0 = time.perf_counter()
            results["dask"] = run_sweep(axes, bank=bank, settings=settings, store=f"{tmp}/c",
                                        scheduler=cluster.scheduler_address, progress=False)
            t_dask = time.perf_counter() - t0
    ref = results["serial"].frame.drop(columns=list(VOLATILE_COLUMNS))
    for k in ("pool", "dask"):
        pd.testing.assert_frame_equal(results[k].frame.drop(columns=list(VOLATILE_COLUMNS)), ref, check_exact=True)
    n = args.points
    print(f"points={n} workers={args.workers} pomdp={not args.no_pomdp} (results identical across executors)")
    print(f"serial        {t_serial:7.2f} s  {n / t_serial:6.2f} pt/s  1.00x")
    print(f"process pool  {t_pool:7.2f} s  {n / t_pool:6.2f} pt/s  {t_serial / t_pool:.2f}x (with worker start, JIT)")
    print(f"dask cluster  {t_dask:7.2f} s  {n / t_dask:6.2f} pt/s  {t_serial / t_dask:.2f}x (includes worker JIT)")


if __name__ == "__main__":
    main()
