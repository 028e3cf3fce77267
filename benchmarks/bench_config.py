"""The config layer's cost against bare tomllib / tomli_w, on the default config and on the largest one.

Usage::

    .venv/bin/python benchmarks/bench_config.py

Two documents: the embedded default (the paper's case with the simulator's sections, about 1 kB) and a
fitted config of the largest problem the decision layer takes (``MAX_STATES`` = 200 states in sequential
wear, with ``[fit]`` counts and intervals: four 200 x 200 matrices, about 1.3 MB). For each, in this
process, best of ``REPEAT`` runs:

* reading: :func:`cbm_common.config.read_config` (read the bytes, the UTF-8 and control-character
  scan, :mod:`tomllib`, the section names) and then every section table handed out once (the copies
  that keep readers apart), against ``tomllib.loads`` of the same text, the textbook baseline;
* writing: :func:`cbm_common.config.dumps` (the layout, and the parse that checks the text reads back
  as written), against ``tomli_w.dumps``.

The ratios are machine-independent; the absolute times are printed too (they depend on the machine and
its load). What a command pays besides is the stages' own value checks, which were there before.
"""

from __future__ import annotations

import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from cbm_common.config import dumps, read_config
from cbm_pomdp.model import MAX_STATES

REPEAT = 5


def _default() -> dict:
    from analysis.cli.config_doc import default_config

    return default_config()


def _largest() -> dict:
    n = MAX_STATES
    states = ["new", *[f"wear{k}" for k in range(1, n - 1)], "failed"]
    P = np.zeros((n, n))
    for i in range(n - 1):
        P[i, i], P[i, i + 1] = 0.9, 0.1
    P[-1, -1] = 1.0
    counts = np.round(P * 100.0, 6)
    counts[-1] = 0.0
    return {"model": {"states": states, "new": "new", "failed": ["failed"], "transition": P.tolist()},
            "costs": {"inspection": 2.0, "preventive": 15.0, "corrective": 120.0},
            "observation": {"kind": "none"},
            "fit": {"logs": "logs.csv", "states": states, "log_likelihood": -12345.678,
                    "transition_counts": counts.tolist(), "transition_lo": (0.9 * P).tolist(),
                    "transition_hi": np.minimum(1.1 * P, 1).tolist()}}


def _best(fn) -> float:
    times = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    print(f"{'document':<10} {'size':>10}  {'read':>9} {'tomllib':>9} {'ratio':>6}  {'write':>9} {'tomli_w':>9} "
          f"{'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, data in (("default", _default()), ("largest", _largest())):
            text = dumps(data)
            path = Path(tmp) / f"{name}.toml"
            path.write_text(text, encoding="utf-8")

            def read(path=path) -> None:
                doc = read_config(path)
                for section in doc:
                    doc[section]

            r, r0 = _best(read), _best(lambda text=text: tomllib.loads(text))
            w, w0 = _best(lambda data=data: dumps(data)), _best(lambda data=data: tomli_w.dumps(data))
            print(f"{name:<10} {len(text.encode()):>9,}B  {r * 1e3:8.2f}ms {r0 * 1e3:8.2f}ms {r / r0:6.2f}  "
                  f"{w * 1e3:8.2f}ms {w0 * 1e3:8.2f}ms {w / w0:6.2f}")


if __name__ == "__main__":
    main()
