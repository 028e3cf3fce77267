"""``cbm decide`` throughput: a fleet of 100,000 pumps x 50 steps (5M rows) read, filtered and decided.

It solves the pump example (``cbm_pomdp/data/examples/pump.toml``), simulates a fleet (each asset's
true wear path over its non-failed states, a label per step from the vendor's confusion matrix; a
history since the last renewal, so no replacement inside it), writes it as ``fleet.csv`` into a
temporary directory and measures, in this process:

* ``read``: :func:`cbm_pomdp.policies.fleet.read_fleet` (pandas with the pyarrow CSV engine);
* ``decide``: :func:`cbm_pomdp.policies.fleet.decide_fleet` (validation, the belief filter vectorised
  over all assets per step, the decision and cost-to-go);
* ``loop``: a plain Python per-asset loop over the rows with :meth:`POMDPPolicy.update` and
  :meth:`POMDPPolicy.act` (the reference), on the first ``--loop-assets`` assets, extrapolated per row;
  its beliefs are checked against the vectorised ones.

Prints rows/s of each, the speed-up of read+decide over the loop, and absolute seconds.
Run: ``.venv/bin/python benchmarks/bench_decide.py [--assets 100000] [--steps 50]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cbm_pomdp import solve
from cbm_pomdp.case import example
from cbm_pomdp.policies.fleet import decide_fleet, read_fleet


def simulate_fleet(policy, n_assets: int, n_steps: int, seed: int = 0) -> pd.DataFrame:
    """A fleet: per asset, a wear path conditioned on not failing, one label per step from ``Z``."""
    rng = np.random.default_rng(seed)
    m = policy.pomdp.m
    Q = policy.problem.transition[:m, :m]
    cq = np.cumsum(Q / Q.sum(axis=1, keepdims=True), axis=1)
    cz = np.cumsum(policy.pomdp.Z, axis=1)
    s = np.zeros(n_assets, dtype=np.int64)
    lab = np.empty((n_assets, n_steps), dtype=np.int64)
    for t in range(n_steps):
        s = (rng.random(n_assets)[:, None] > cq[s]).sum(axis=1)
        lab[:, t] = (rng.random(n_assets)[:, None] > cz[s]).sum(axis=1)
    labels = np.asarray(policy.obs.labels, dtype=object)
    return pd.DataFrame({"asset": np.repeat(np.array([f"P{i:06d}" for i in range(n_assets)]), n_steps),
                         "step": np.tile(np.arange(1, n_steps + 1), n_assets), "label": labels[lab.ravel()]})


def python_loop(policy, frame: pd.DataFrame) -> dict[str, np.ndarray]:
    """The reference: row by row through the policy's own update, per asset."""
    out: dict[str, np.ndarray] = {}
    names = list(policy.obs.labels)
    eye = np.eye(len(names))
    info = b = None
    last = None
    for asset, label in zip(frame["asset"].tolist(), frame["label"].tolist(), strict=True):
        if asset != last:
            if last is not None:
                out[last] = b
                policy.act(b)
            info, last = policy.initial_info(), asset
        post = eye[names.index(label)]
        b = policy.belief_after(info, post)
        info = policy.update(info, policy.act(b), post, None)
    out[last] = b
    policy.act(b)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--loop-assets", type=int, default=400)
    args = ap.parse_args()
    policy = solve(example("pump").pomdp, "pbvi", rel_gap=1e-3, time_limit=60.0).policy
    fleet = simulate_fleet(policy, args.assets, args.steps)
    n = len(fleet)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.csv"
        fleet.to_csv(path, index=False)
        size = path.stat().st_size
        t0 = time.perf_counter()
        frame = read_fleet(path)
        t1 = time.perf_counter()
        result = decide_fleet(policy, frame)
        t2 = time.perf_counter()
    sub = fleet[fleet["asset"].isin(fleet["asset"].unique()[: args.loop_assets])]
    t3 = time.perf_counter()
    ref = python_loop(policy, sub)
    t4 = time.perf_counter()
    cols = [f"belief_{s}" for s in policy.problem.alive]
    got = result.set_index("asset").loc[list(ref), cols].to_numpy()
    err = float(np.abs(got - np.array(list(ref.values()))).max())
    read_s, dec_s, loop_row = t1 - t0, t2 - t1, (t4 - t3) / len(sub)
    print(f"fleet: {args.assets:,} assets x {args.steps} steps = {n:,} rows ({size / 2**20:.0f} MiB CSV)")
    print(f"read    {read_s:7.2f} s   {n / read_s:12,.0f} rows/s")
    print(f"decide  {dec_s:7.2f} s   {n / dec_s:12,.0f} rows/s   (validation, vectorised filter, decision)")
    print(f"total   {read_s + dec_s:7.2f} s   {n / (read_s + dec_s):12,.0f} rows/s")
    print(f"loop    {loop_row * 1e6:7.2f} us/row {1 / loop_row:10,.0f} rows/s   (plain Python per asset, "
          f"{len(sub):,} rows; {loop_row * n:.0f} s extrapolated to the fleet)")
    print(f"speed-up read+decide vs loop: {loop_row * n / (read_s + dec_s):.0f}x; decide alone: "
          f"{loop_row * n / dec_s:.0f}x; max belief difference {err:.1e}")
    print("actions today: " + ", ".join(f"{k} {v:,}" for k, v in result["action"].value_counts().items()))


if __name__ == "__main__":
    main()
