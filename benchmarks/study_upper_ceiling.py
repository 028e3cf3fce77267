"""How low can HSVI's upper bound go on its own points? The ceiling behind hallway's and tiger-grid's gaps.

Run: ``.venv/bin/python benchmarks/study_upper_ceiling.py [--time-limit S] [--bfs N ...] [PROBLEM ...]``
(default: hallway.POMDP and tiger-grid.POMDP, 60 s, 2000 and 4000 extra beliefs; about 15 minutes).

A 5 % target (upper bound within 5 % of the lower bound on hallway and tiger-grid after 60 s) was once set; HSVI's
upper bound there flattens out (hallway 1.2161 after 1 s, 1.1821 after 60 s, 1.1760 after 180 s, against
the 1.065 that 5 % needs). This study asks whether more backups could help, or whether the points
themselves are the limit.

Math. Given points ``(b_i, v_i)`` and corners ``c``, any decomposition ``q = sum_i w_i b_i + mu`` (``w, mu >=
0``) of a successor ``q = tau(b, a, o)`` bounds ``V*(q) <= sum_i w_i V*(b_i) + mu . V*(e)`` (convexity and
degree-1 homogeneity). With the weights frozen, the Bellman operator over the nodes (points and corners)
is that of a finite MDP, ``(T u)(k) = max_a [R(b_k, a) + gamma sum_o (sum_i w_i u_i + mu . u_c)]``,
monotone and a gamma-contraction, and ``V*`` restricted to the nodes satisfies ``V* <= T V*``; so from
any upper bound ``u >= V*``, every ``T^n u`` (and its minimum with ``u``) is again an upper bound, and the
iteration reaches the fixed point of the interpolated problem: the lowest value that backups with these
mixtures can give, however many. The mixtures are then re-chosen for the new values (the sawtooth's
best point per successor, :func:`cbm_pomdp.finite._hsvi_kernels.sawtooth_argmin`, or the LP lower
envelope, :func:`~cbm_pomdp.finite._hsvi_kernels.lp_weights`), which only lowers it further.

Printed per problem: HSVI's bounds after ``--time-limit``; the upper bound at b0 at the fixed point of
(1) the sawtooth and (2) the LP envelope over HSVI's own points; (3) the sawtooth fixed point with ``N``
more beliefs from a breadth-first search of the reachable beliefs (all actions, most probable first); and
the value that the 5 % target needs. Written: ``benchmarks/results/upper_ceiling.csv``.
"""

from __future__ import annotations

import argparse
import csv
import heapq
import time
from pathlib import Path

import numpy as np

from cbm_pomdp.finite._hsvi_kernels import lp_upper, lp_weights, sawtooth_argmin, support_masks
from cbm_pomdp.finite.hsvi import HSVI, _Points, _Run
from cbm_pomdp.finite.pomdp_io import read_pomdp
from cbm_pomdp.solvers.hull_bound import mixture_matrix

ROOT = Path(__file__).resolve().parents[1]
PLACES = (ROOT / "tests" / "data" / "pomdp", ROOT.parent / "shared" / "pomdp-benchmarks")
OUT = ROOT / "benchmarks" / "results" / "upper_ceiling.csv"


def frozen_fixed_point(run: _Run, U: _Points, lp: bool, rounds: int, sweeps: int = 400) -> float:
    """Lower ``U``'s point and corner values to the fixed point of the interpolated problem (``rounds`` times
    re-choosing the mixtures, ``sweeps`` value-iteration steps each); returns the bound at b0."""
    A, S, O, g, P = run.A, run.S, run.O, run.g, U.P
    nodes = np.vstack([np.eye(S), U.dense[:P]])                # corners, then points (mixture_matrix's order)
    N = len(nodes)
    TS = run.T.transpose(1, 0, 2).reshape(S, A * S)
    rew = (nodes @ run.R.T).reshape(N * A)
    mask = support_masks(U.dense[:P])
    u = np.concatenate([U.c, U.val[:P]])
    step = max(1, 200_000 // (A * O * S))
    for _ in range(rounds):
        c, v = u[:S], u[S:]
        exc = v - U.dense[:P] @ c
        order = np.argsort(exc, kind="stable")
        parts = []
        for i0 in range(0, N, step):
            n = min(step, N - i0)
            Q = np.ascontiguousarray(((nodes[i0:i0 + n] @ TS).reshape(n, A, 1, S) * run.ZT[None]).reshape(-1, S))
            if lp:
                idx, w = np.empty(Q.shape, dtype=np.int64), np.empty(Q.shape)
                lp_weights(Q, Q.sum(axis=1), U.dense[:P], v, c, mask, np.ones(P, dtype=np.bool_), U.lp_iter, idx, w)
            else:
                idx, w = np.empty((len(Q), 1), dtype=np.int64), np.empty((len(Q), 1))
                sawtooth_argmin(Q, Q.sum(axis=1), order, U.ptr[:P + 1], U.ind[:U.nnz], U.inv[:U.nnz], exc,
                                idx[:, 0], w[:, 0])
            src = i0 * A + np.arange(n * A * O) // O              # row (node, action): the symbols summed
            parts.append(mixture_matrix(Q, U.dense[:P], idx, w, src, S, N * A, N))
        M = sum(parts[1:], parts[0])
        for _ in range(sweeps):
            u = np.minimum(u, (rew + g * (M @ u)).reshape(N, A).max(axis=1))
        U.val[:P] = u[S:]
        U.set_corners(u[:S].copy())
    if lp:
        out = np.empty(1)
        lp_upper(run.b0[None].copy(), np.ones(1), U.dense[:P], U.val[:P], U.c, mask, np.ones(P, dtype=np.bool_), out,
                 U.lp_iter)
        return float(min(out[0], U(run.b0[None])[0]))
    return float(U(run.b0[None])[0])


def reachable(run: _Run, n: int) -> np.ndarray:
    """``n`` beliefs reachable from b0 (every action and observation of probability > 1e-4), the most
    probable (discounted path probability) first, floored like HSVI's points."""
    seen, out, heap, tick = set(), [], [(-1.0, 0, run.b0)], 1
    while heap and len(out) < n:
        w, _, b = heapq.heappop(heap)
        key = np.round(b, 6).tobytes()
        if key in seen:
            continue
        seen.add(key)
        out.append(b)
        tau = (b @ run.T)[:, None, :] * run.ZT
        p = tau.sum(axis=2)
        for a, o in zip(*np.nonzero(p > 1e-4), strict=True):
            heapq.heappush(heap, (w * run.g * p[a, o], tick, run.floored(tau[a, o] / p[a, o])))
            tick += 1
    return np.array(out)


def copy_points(U: _Points, extra: np.ndarray | None = None) -> _Points:
    """A fresh sawtooth point set with ``U``'s points and values, plus ``extra`` beliefs at ``U``'s bound."""
    V = _Points(U.S, U.c.copy(), U.planesT.T.copy())
    for i in range(U.P):
        V.set(U.dense[i].copy(), float(U.val[i]), b"p%d" % i)
    if extra is not None:
        for i, (b, v) in enumerate(zip(extra, U(extra), strict=True)):
            V.set(b, float(v), b"x%d" % i)
    return V


def study(name: str, time_limit: float, bfs: list[int]) -> list[dict]:
    path = next((d / name for d in PLACES if (d / name).exists()), None)
    if path is None:
        print(f"{name}: not found in {', '.join(map(str, PLACES))}; skipped")
        return []
    run = _Run(HSVI(time_limit=time_limit, rel_gap=1e-4), read_pomdp(path))
    res = run.run()
    need = 1.05 * res.lower
    rows = [{"problem": name, "bound": f"HSVI after {time_limit:g} s", "points": run.U.P, "upper_b0": res.upper,
             "lower_b0": res.lower, "target_upper": need, "seconds": res.wall_time_s}]
    for label, lp, extra in [("sawtooth fixed point, HSVI's points", False, None),
                             ("LP-envelope fixed point, HSVI's points", True, None)] + \
            [(f"sawtooth fixed point, + {n} reachable beliefs", False, n) for n in bfs]:
        t0 = time.perf_counter()
        U = copy_points(run.U, None if extra is None else reachable(run, extra))
        ub = frozen_fixed_point(run, U, lp, rounds=3 if extra else 4)
        rows.append({"problem": name, "bound": label, "points": U.P, "upper_b0": ub, "lower_b0": res.lower,
                     "target_upper": need, "seconds": time.perf_counter() - t0})
    for r in rows:
        print(f"{r['problem']:18s} {r['bound']:45s} points {r['points']:6d}  upper {r['upper_b0']:.4f}  "
              f"(lower {r['lower_b0']:.4f}, 5 % needs <= {r['target_upper']:.4f})  {r['seconds']:.1f} s", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems", nargs="*", default=["hallway.POMDP", "tiger-grid.POMDP"])
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--bfs", type=int, nargs="*", default=[2000, 4000])
    args = ap.parse_args()
    rows = [r for p in args.problems for r in study(p, args.time_limit, args.bfs)]
    if rows:
        OUT.parent.mkdir(parents=True, exist_ok=True)
        with open(OUT, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        print(f"written: {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
