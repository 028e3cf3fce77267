"""Synthetic signals with known spectral lines, for tests that must not need the simulator.

:func:`synth_recordings`: two-axis signals with spectral lines at the fault frequencies.
:func:`bearing_signal` / :func:`batch`: one channel of ringing impulses at the Table-1 bearing's fault
rates (with slip), the inner race's modulated by the shaft, the ball's by the cage (McFadden & Smith
1984), for the envelope method.

Class ``c`` adds harmonics of a class frequency (H: none, O: 51.8 Hz, I: 88.2 Hz, B: 71.8 Hz, the
1200-rpm BPFO, BPFI, 2 BSF) to a 20 Hz shaft line and white noise. Each defect has its own amplitude
and phase; several signals share one defect (``defect_id``), healthy signals have ``-1``.
"""

from __future__ import annotations

import numpy as np

from diagnostics.ingest import Recordings
from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies

CLASS_HZ = {0: None, 1: 51.818, 2: 88.182, 3: 71.806}


def synth_recordings(n_healthy=24, n_defects=6, per_defect=3, fs=4000.0, duration=0.5, noise=1.0, amp=0.6,
                     seed=0) -> Recordings:
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(fs * duration))) / fs
    sig, lab, ids = [], [], []

    def one(c, a, ph):
        x = noise * rng.standard_normal((2, t.size)) + 0.5 * np.sin(2 * np.pi * 20.0 * t)
        if CLASS_HZ[c] is not None:
            for h in (1, 2, 3):
                x += a / h * np.sin(2 * np.pi * h * CLASS_HZ[c] * t + ph + np.array([[0.0], [np.pi / 2]]))
        return x

    for _ in range(n_healthy):
        sig.append(one(0, 0, 0))
        lab.append(0)
        ids.append(-1)
    did = 0
    for c in (1, 2, 3):
        for _ in range(n_defects):
            a = amp * rng.uniform(0.7, 1.3)
            ph = rng.uniform(0, 2 * np.pi)
            for _ in range(per_defect):
                sig.append(one(c, a, ph))
                lab.append(c)
                ids.append(did)
            did += 1
    return Recordings(np.asarray(sig, dtype=np.float32), fs, np.asarray(lab), np.asarray(ids), source="synthetic")


def write_signal_bank(rec: Recordings, path) -> None:
    """Write ``rec`` with every key of the simulator's signal-bank format (``docs/formats.md``)."""
    import json

    n = rec.n
    lab = np.array(["HOIB"[c] for c in rec.labels])
    kinds = {"H": "none", "O": "outer", "I": "inner", "B": "ball"}
    np.savez(
        path,
        schema_version=np.int64(1),
        signals=rec.signals.astype(np.float32),
        fs=np.float64(rec.fs_hz),
        header=np.str_(json.dumps({"protocol": "synthetic"})),
        labels=lab.astype("<U1"),
        defect=np.array([kinds[s] for s in lab]).astype("<U5"),
        width_mm=np.where(rec.labels > 0, 0.5, 0.0),
        position_deg=np.where(rec.labels > 0, -90.0, 0.0),
        depth_m=np.where(rec.labels > 0, 5e-6, 0.0),
        defect_id=rec.defect_ids.astype(np.int64),
        speed_rpm=np.full(n, 1200.0),
        load_x_n=np.full(n, -100.0),
        load_y_n=np.zeros(n),
        seed=np.arange(n, dtype=np.int64),
    )


FS, T, RPM = 24000.0, 1.0, 1500.0
GEOM = BearingGeometry()


def bearing_signal(kind: str, rng, amp: float = 1.0, rpm: float = RPM, fs: float = FS, dur: float = T,
                   slip: float = 0.01, f_res: float = 6000.0) -> np.ndarray:
    """One channel: noise (std 1) + shaft line + (for a fault) ringing impulses at the fault rate."""
    n = int(round(fs * dur))
    t = np.arange(n) / fs
    x = rng.standard_normal(n) + 0.3 * np.sin(2 * np.pi * rpm / 60 * t)
    if kind == "H":
        return x
    f = characteristic_frequencies(GEOM, rpm)
    rate = {"O": f.bpfo, "I": f.bpfi, "B": 2 * f.bsf}[kind]
    period = 1.0 / rate
    times = np.cumsum(period * (1 + slip * rng.standard_normal(int(dur * rate) + 2)))
    times = times[times < dur - 0.01] + rng.uniform(0, period)
    ring = np.exp(-2 * np.pi * 0.04 * f_res * np.arange(int(0.004 * fs)) / fs) * np.sin(
        2 * np.pi * f_res * np.arange(int(0.004 * fs)) / fs)
    for tk in times:
        k = int(tk * fs)
        if k + len(ring) >= n:
            continue
        if kind == "I":
            gain = 0.5 * (1 + np.cos(2 * np.pi * f.shaft * tk))  # the dent passes the load zone once per turn
        elif kind == "B":
            gain = 0.5 * (1 + np.cos(2 * np.pi * f.ftf * tk))  # the ball passes it once per cage turn
        else:
            gain = 1.0
        x[k:k + len(ring)] += 4.0 * amp * gain * ring
    return x


def batch(kind: str, n: int, seed: int, **kw) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([bearing_signal(kind, rng, **kw) for _ in range(n)])[:, None].astype(np.float32)
