"""Benchmark of the CBM grid LP bound: build + solve time and the certified gap as the resolution m grows.

Run: ``.venv/bin/python benchmarks/bench_grid_lp.py [--resolutions 5 10 20 30] [--no-pbvi]``

Baselines measured in the same run (machine-independent ratios):

* barycentric coordinates: the vectorised Lovejoy algorithm vs the Python-loop reference
  (:func:`cbm_pomdp.finite.grid.barycentric_loop`) on the successor beliefs of the m = 10 grid;
* transition matrix: the sparse COO construction vs a dense ``(rows, states)`` array filled in a
  Python loop over grid points (m = 10);
* Clarabel's ``faer`` (supernodal) vs the default ``qdldl`` factorisation on the m = 15 grid LP
  (each solved twice, best time: the first faer call pays its start-up).

Then, per m: grid points, LP states (reachable), nonzeros, build and LP seconds, the certified lower
bound and (unless ``--no-pbvi``) the relative gap to the point-based upper bound.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd


def _timeit(fn, repeat: int = 1) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> pd.DataFrame:
    from cbm_pomdp.finite.grid import FreudenthalGrid, barycentric_loop
    from cbm_pomdp.finite.lp_mdp import average_cost_lp
    from cbm_pomdp.model import CBMProblem
    from cbm_pomdp.observe.bank import default_bank
    from cbm_pomdp.observe.belief import MaintenancePOMDP
    from cbm_pomdp.observe.observation import ObservationModel
    from cbm_pomdp.solvers.grid_lp import GRID_SOLVER_OPTS, GridLP, build_grid_mdp, merge_symbols

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", type=int, nargs="+", default=[5, 10, 20, 30])
    ap.add_argument("--no-pbvi", action="store_true", help="skip the point-based upper bound")
    args = ap.parse_args(argv)

    problem = CBMProblem.paper()
    bank = default_bank()
    obs = ObservationModel.from_bank(bank)
    print(f"bank: {bank.source} ({bank.n} rows, synthetic={bank.synthetic}); {obs.n_obs} symbols "
          f"({merge_symbols(obs).n_obs} after merging proportional ones)")

    # --- baseline 1: barycentric coordinates, vectorised vs loop
    grid = FreudenthalGrid(4, 10)
    pomdp = MaintenancePOMDP(problem, obs)
    succ = pomdp.successors(grid.points)[2].reshape(-1, 4)
    t_vec = _timeit(lambda: grid.barycentric(succ), repeat=3)
    sub = succ[:2000]
    t_loop = _timeit(lambda: barycentric_loop(grid, sub)) * len(succ) / len(sub)
    print(f"barycentric, {len(succ)} beliefs (m=10): vectorised {t_vec * 1e3:.1f} ms, loop {t_loop:.2f} s "
          f"(extrapolated from {len(sub)}): ratio {t_loop / t_vec:.0f}x")

    # --- baseline 2: transition matrix, sparse vs dense loop
    t_sparse = _timeit(lambda: build_grid_mdp(MaintenancePOMDP(problem, obs), 10), repeat=2)

    def dense():
        N = grid.size
        D = np.zeros((N, N + 1))
        for i in range(N):
            p_fail, joint, s = pomdp.successors(grid.points[i:i + 1])
            idx, lam = barycentric_loop(grid, s[0])
            for o in range(obs.n_obs):
                for k in range(4):
                    D[i, idx[o, k]] += joint[0, o] * lam[o, k]
            D[i, N] += p_fail[0]
        return D

    t_dense = _timeit(dense)
    print(f"grid MDP build (m=10, {grid.size} points): sparse/vectorised {t_sparse:.3f} s, dense loop "
          f"{t_dense:.2f} s (continue rows only): ratio {t_dense / t_sparse:.0f}x")

    # --- baseline 3: factorisation
    gm = build_grid_mdp(MaintenancePOMDP(problem, obs), 15)
    faer = {**GRID_SOLVER_OPTS, "direct_solve_method": "faer"}
    t_faer = _timeit(lambda: average_cost_lp(gm.mdp, renewal=gm.renewal_state, solver_opts=faer), repeat=2)
    t_qdldl = _timeit(lambda: average_cost_lp(gm.mdp, renewal=gm.renewal_state, solver_opts=GRID_SOLVER_OPTS),
                      repeat=2)
    print(f"grid LP m=15 ({gm.mdp.n_states} states, {gm.mdp.P.nnz} nnz): qdldl (default) {t_qdldl:.2f} s, faer "
          f"{t_faer:.2f} s: ratio faer/qdldl {t_faer / t_qdldl:.2f}")

    upper = np.nan
    if not args.no_pbvi:
        from cbm_pomdp.solvers.pbvi import RenewalPBVI

        pb = RenewalPBVI(rel_gap=1e-4, time_limit=60.0).solve(MaintenancePOMDP(problem, obs))
        upper = pb.upper
        print(f"point-based upper bound: {upper:.6f} ({pb.status.value}, {pb.wall_time_s:.1f} s)")

    rows = []
    for m in args.resolutions:
        r = GridLP(m).solve(MaintenancePOMDP(problem, obs))
        rows.append({"m": m, "grid_points": r.extra["grid_points"], "lp_states": r.extra["lp_states"],
                     "nnz": r.extra["nnz"], "build_s": r.extra["build_seconds"], "lp_s": r.extra["lp_seconds"],
                     "total_s": r.wall_time_s, "lower_bound": r.lower, "status": r.status.value,
                     "rel_gap": (upper - r.lower) / upper})
        print(pd.DataFrame(rows[-1:]).to_string(index=False, header=len(rows) == 1), flush=True)
    df = pd.DataFrame(rows)
    print()
    print(df.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    return df


if __name__ == "__main__":
    main()
