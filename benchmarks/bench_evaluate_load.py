"""``cbm evaluate`` on large problems: where its time goes, against a small baseline run alongside.

Run: ``.venv/bin/python benchmarks/bench_evaluate_load.py [--chain 200] [--confusion 120] [--repeat 1]``

Three cases, each evaluated as ``cbm evaluate --config CASE`` does without ``--policy`` (TBR and TBI at
their exact optimal tau, CBR1 and CBR2 at their optimal eta, then CBR0, RTF and Oracle):

* ``baseline``: the shipped pump example (4 states, a 3-label confusion matrix);
* ``chain``: a wear chain of ``--chain`` states (the last one failed), no condition monitoring;
* ``confusion``: a wear chain of ``--confusion`` states whose monitor has one label per alive state and
  reads it within two states (a banded confusion matrix).

For each it prints the seconds of the searches (``optimize``), of evaluating the seven policies, and
of both, and the ratio of each to the baseline's, measured in the same run (the ratios carry over
between machines, the seconds do not). Every run is in this process, after one warm-up run of the
baseline (imports and numba's cache are not timed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def chain_config(n_states: int, confusion: bool) -> str:
    """A config (TOML text): ``n_states - 1`` wear states and a failed one, costlier as they wear."""
    alive = n_states - 1
    states = [f"s{i}" for i in range(alive)] + ["failed"]
    T = np.zeros((n_states, n_states))
    for i in range(alive):
        pf = 0.001 + 0.02 * i / alive  # failure more likely as it wears
        if i < alive - 1:
            T[i, i + 1] = 0.3 * (1.0 - pf)
        T[i, -1] = pf
        T[i, i] = 1.0 - T[i].sum()
    T[-1, -1] = 1.0
    mat = ",\n".join("  [" + ", ".join(repr(float(v)) for v in row) + "]" for row in T)
    cp = ", ".join(f"{s} = {10 + 10 * i / alive:.4g}" for i, s in enumerate(states[:-1]))
    det = ", ".join(f"{s} = {min(0.99, 0.2 + 0.8 * i / alive):.4g}" for i, s in enumerate(states[1:-1], 1))
    text = (f"[model]\nstates = [{', '.join(repr(s) for s in states)}]\nnew = 's0'\nfailed = ['failed']\n"
            f"transition = [\n{mat}\n]\n\n[costs]\ninspection = 1.0\npreventive = {{{cp}}}\ncorrective = 200.0\n\n"
            f"[inspection]\ndetection = {{{det}}}\nfalse_alarm = 0.01\n\n[observation]\n")
    if not confusion:
        return text + 'kind = "none"\n'
    rows = []
    for i in range(alive):
        w = np.array([np.exp(-abs(i - j)) if abs(i - j) <= 2 else 0.0 for j in range(alive)])
        rows.append("  [" + ", ".join(repr(float(v)) for v in w / w.sum()) + "]")
    labels = [f"l{i}" for i in range(alive)]
    return text + (f"kind = 'confusion'\nlabels = [{', '.join(repr(x) for x in labels)}]\n"
                   f"map = {{{', '.join(f'{x} = {s!r}' for x, s in zip(labels, states, strict=False))}}}\n"
                   f"matrix = [\n{','.join(rows)}\n]\n")


def run(case) -> tuple[float, float]:
    """Seconds of the searches and of evaluating the policies, as `cbm evaluate` does them."""
    from analysis.cli.commands.evaluate import default_policies
    from cbm_pomdp import evaluate

    t = time.perf_counter()
    policies = default_policies(case, persistent=False)
    search = time.perf_counter() - t
    t = time.perf_counter()
    evaluate(case, policies, "exact")
    return search, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chain", type=int, default=200, help="states of the chain case")
    ap.add_argument("--confusion", type=int, default=120, help="states of the confusion case")
    ap.add_argument("--repeat", type=int, default=1, help="runs per case (the fastest counts)")
    args = ap.parse_args()
    from analysis.cli.inputs import load_case
    from cbm_pomdp.case import example

    with tempfile.TemporaryDirectory() as tmp:
        cases = {"baseline": example("pump")}
        for name, n, conf in (("chain", args.chain, False), ("confusion", args.confusion, True)):
            path = Path(tmp) / f"{name}.toml"
            path.write_text(chain_config(n, conf))
            cases[name] = load_case(path)
        run(cases["baseline"])  # warm-up: imports, numba's cache
        times = {name: min((run(c) for _ in range(max(1, args.repeat))), key=sum) for name, c in cases.items()}
    base = times["baseline"]
    print(f"{'case':10s} {'states':>6s} {'search s':>9s} {'policies s':>10s} {'total s':>8s} "
          f"{'x search':>9s} {'x policies':>10s} {'x total':>8s}")
    for name, (s, e) in times.items():
        n = cases[name].problem.n_states
        print(f"{name:10s} {n:6d} {s:9.2f} {e:10.2f} {s + e:8.2f} {s / base[0]:9.1f} {e / base[1]:10.1f} "
              f"{(s + e) / sum(base):8.1f}")


if __name__ == "__main__":
    main()
