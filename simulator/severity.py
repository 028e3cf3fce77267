"""Faults as quiet as real ones: dent depths chosen so that each signal has a drawn severity.

The *severity* of a faulty signal is its RMS over the RMS of its **healthy twin**, the same signal
(same seed: speed, load, phases, background and sensor noise) without the dent:

    severity = RMS(faulty signal) / RMS(healthy twin) >= 1,

measured on what the sensor records (after the transfer path, background and noise, over every
channel kept). Real localised faults are 1.2-3x the healthy level; a deep simulated dent in the
load zone is 5-40x (``docs/simulator.md`` has the measured table).

:func:`simulate_with_severity` takes one target per faulty signal and finds the dent depth that
gives it: the depth is searched in log space between :data:`MIN_DEPTH_M` (sub-micron, a barely
visible dent) and the geometric cap of the dent's width, by a safeguarded secant on
``log(excess)`` against ``log(depth)``, with ``excess = sqrt(severity^2 - 1)`` (the RMS of what the
dent adds; for shallow dents nearly proportional to the depth, so the secant converges in a few
steps). Every step simulates all unfinished signals in one batch. A target above the severity at
the cap (an outer-race dent outside the load zone stays at 1 whatever its depth) keeps the cap; the
achieved value is always what the ``severity`` column reports, never the target.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from simulator.config import Operation
from simulator.defects import Defect, depth_cap
from simulator.geometry import BearingGeometry

__all__ = ["MIN_DEPTH_M", "REL_TOL", "simulate_with_severity"]

#: Shallowest dent searched (m): 0.01 µm.
MIN_DEPTH_M = 1e-8
#: Relative tolerance on the severity.
REL_TOL = 0.01
#: Secant steps after the evaluation at the cap.
MAX_STEPS = 8


def _rms(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return np.sqrt(np.mean((x - x.mean(axis=-1, keepdims=True)) ** 2, axis=(1, 2)))


def simulate_with_severity(
    defects: Sequence[Defect],
    seeds: Sequence[int],
    targets: np.ndarray,
    geometry: BearingGeometry,
    operation: Operation,
    defect_ids: Sequence[int],
    *,
    run,
    progress: bool = False,
) -> tuple[np.ndarray, pd.DataFrame]:
    """Simulate ``defects`` with their depths set so that each faulty signal reaches ``targets[i]``.

    Parameters
    ----------
    defects, seeds, defect_ids:
        As :func:`simulator.signal.simulate_batch`.
    targets:
        ``(N,)`` severities (>= 1; ignored for healthy signals).
    run:
        ``run(defects, seeds, defect_ids, bar) -> (signals, meta)``, the batch simulator with the
        machine, channels and workers bound (``bar``: show progress).
    progress:
        Show a bar over the search steps (stderr).

    Returns
    -------
    ``(signals, meta)`` as :func:`simulate_batch`, with a ``severity`` column.
    """
    defects = list(defects)
    seeds = list(seeds)
    ids = list(defect_ids)
    n = len(defects)
    targets = np.asarray(targets, dtype=np.float64)
    faulty = np.array([d.kind != "none" for d in defects])
    twin_sig, _ = run([Defect()] * n, seeds, [-1] * n, progress)
    rms_h = _rms(twin_sig)
    signals, meta = run(defects, seeds, ids, False)  # healthy rows are final here
    fidx = np.flatnonzero(faulty)
    if len(fidx) == 0:
        meta = meta.assign(severity=1.0)
        return signals, meta
    # the depth is free up to the geometric cap of the dent's width (the nominal depth is not used)
    caps = np.array([depth_cap(defects[i].width_mm * 1e-3, geometry.ball_diameter_m) for i in fidx])
    # evaluate at the cap
    at_cap = [Defect(defects[i].kind, defects[i].width_mm, defects[i].position_deg, float(c)) for i, c in
              zip(fidx, caps, strict=True)]
    sig_c, meta_c = run(at_cap, [seeds[i] for i in fidx], [ids[i] for i in fidx], False)
    sev_c = _rms(sig_c) / rms_h[fidx]
    goal = np.maximum(targets[fidx], 1.0 + 1e-6)
    g_ex = np.log(np.sqrt(goal**2 - 1.0))

    def lex(sev):
        return np.log(np.sqrt(np.maximum(sev**2 - 1.0, 1e-12)))

    best_sig, best_meta, best_sev = sig_c.copy(), meta_c.copy(), sev_c.copy()
    lo_d = np.full(len(fidx), math.log(MIN_DEPTH_M))
    lo_e = np.full(len(fidx), -np.inf)
    hi_d, hi_e = np.log(caps), lex(sev_c)
    prev_d, prev_e = hi_d.copy(), hi_e.copy()
    active = sev_c > goal * (1 + REL_TOL)  # unreachable targets keep the cap
    guess = np.clip(hi_d + (g_ex - hi_e), lo_d, hi_d)  # slope 1: excess proportional to depth
    for _ in range(MAX_STEPS):
        act = np.flatnonzero(active)
        if len(act) == 0:
            break
        trial = [Defect(defects[fidx[j]].kind, defects[fidx[j]].width_mm, defects[fidx[j]].position_deg,
                        float(math.exp(guess[j]))) for j in act]
        sig_t, meta_t = run(trial, [seeds[fidx[j]] for j in act], [ids[fidx[j]] for j in act], False)
        sev_t = _rms(sig_t) / rms_h[fidx[act]]
        e_t = lex(sev_t)
        for k, j in enumerate(act):
            if abs(sev_t[k] - goal[j]) < abs(best_sev[j] - goal[j]):
                best_sig[j], best_sev[j] = sig_t[k], sev_t[k]
                best_meta.iloc[j] = meta_t.iloc[k]
            if e_t[k] > g_ex[j]:
                hi_d[j], hi_e[j] = guess[j], e_t[k]
            else:
                lo_d[j], lo_e[j] = guess[j], e_t[k]
            if abs(best_sev[j] / goal[j] - 1.0) <= REL_TOL or hi_d[j] - lo_d[j] < 1e-3:
                active[j] = False
                continue
            # secant through the last two evaluations, kept inside the bracket (else bisect)
            slope = (e_t[k] - prev_e[j]) / (guess[j] - prev_d[j]) if guess[j] != prev_d[j] else 1.0
            nxt = guess[j] + (g_ex[j] - e_t[k]) / slope if slope > 1e-3 else np.nan
            prev_d[j], prev_e[j] = guess[j], e_t[k]
            if not (np.isfinite(nxt) and lo_d[j] < nxt < hi_d[j]):
                nxt = 0.5 * (lo_d[j] + hi_d[j])
            guess[j] = nxt
    signals[fidx] = best_sig
    meta = meta.copy()
    for c in meta.columns:
        meta.loc[fidx, c] = best_meta[c].to_numpy()
    sev = np.ones(n)
    sev[fidx] = best_sev
    meta["severity"] = sev
    return signals, meta
