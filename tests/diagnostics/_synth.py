"""Synthetic two-axis signals with known spectral lines, for tests that must not need the simulator.

Class ``c`` adds harmonics of a class frequency (H: none, O: 51.8 Hz, I: 88.2 Hz, B: 71.8 Hz, the
1200-rpm BPFO, BPFI, 2 BSF) to a 20 Hz shaft line and white noise. Each defect has its own amplitude
and phase; several signals share one defect (``defect_id``), healthy signals have ``-1``.
"""

from __future__ import annotations

import numpy as np

from diagnostics.ingest import Recordings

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
