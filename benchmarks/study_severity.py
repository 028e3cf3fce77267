"""How loud is a dent? Depth against RMS ratio and envelope peak ratio on a calibrated machine.

Usage::

    .venv/bin/python benchmarks/study_severity.py [--seeds 5]

The machine is ``cbm calibrate``'s fit of 12 healthy recordings of the realistic-contrast test
machine C of ``bench_transfer.py`` (its rate: 24 kHz, the lowest of its recordings). On it, outer-
and inner-race dents of 0.5 mm (cap 5.5 µm) at -90° (the bottom of the load zone), rectangular
profile (a spall's sharp edges), are simulated at several depths; each signal's RMS is divided by
that of its healthy twin (same seed, no dent: the ``severity`` of ``simulator.severity``), and its
textbook envelope peak ratio (``bench_transfer_realistic.textbook_ratios``: the largest of the first
3 BPFO or BPFI harmonics over the local median) is measured on 0.5-s windows. Medians over seeds;
the healthy twins give the floor of the peak ratio.
"""

from __future__ import annotations

import argparse

import numpy as np
from bench_transfer_realistic import REC_S, WINDOW, C, _half_rate, _sim, textbook_ratios

from diagnostics.calibrate import calibrate
from simulator.config import Operation
from simulator.defects import Defect, depth_cap
from simulator.geometry import BearingGeometry
from simulator.machine import Background, TransferPath
from simulator.signal import simulate_batch

DEPTHS_UM = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    cal = calibrate(_half_rate(_sim(C, 12, 22, healthy=True)))
    sec = cal.sections()
    op = Operation(fs_hz=cal.fs_hz, duration_s=REC_S, noise_std_m_s2=0.0, speed_rpm=cal.rpm, profile="rectangular")
    machine = {"transfer": TransferPath.from_dict(sec["transfer"]),
               "background": Background.from_dict(sec["background"])}
    seeds = list(range(100, 100 + args.seeds))
    n = int(round(WINDOW * op.fs_hz))

    def measure(defect):
        sig, meta = simulate_batch([defect] * len(seeds), seeds, BearingGeometry(), op, channels=1, **machine)
        rms = np.sqrt(np.mean(sig.astype(float) ** 2, axis=(1, 2)))
        peaks = [[textbook_ratios(s[0, w * n:(w + 1) * n], op.fs_hz, rpm)
                  for w in range(s.shape[-1] // n)] for s, rpm in zip(sig, meta["speed_rpm"], strict=True)]
        return rms, peaks

    rms_h, peaks_h = measure(Defect())
    res = [(round(f), round(z, 3), round(g, 1)) for f, z, g in cal.resonances]
    print(f"calibrated machine: {cal.fs_hz:g} Hz, resonances {res}, "
          f"broadband {cal.broadband_m_s2:.3g} m/s^2, healthy RMS {np.median(rms_h):.2f} m/s^2; cap of a 0.5 mm dent "
          f"{depth_cap(0.5e-3, BearingGeometry().ball_diameter_m) * 1e6:.2f} um")
    print(f"healthy: BPFO peak ratio {np.median([p['O'] for r in peaks_h for p in r]):.1f}, BPFI "
          f"{np.median([p['I'] for r in peaks_h for p in r]):.1f} (median over windows)")
    print(f"{'depth um':>9} | {'O: RMS ratio':>12} {'BPFO peak':>9} | {'I: RMS ratio':>12} {'BPFI peak':>9}")
    for d in DEPTHS_UM:
        cells = []
        for kind, lab in (("outer", "O"), ("inner", "I")):
            rms, peaks = measure(Defect(kind, 0.5, -90.0, d * 1e-6))
            cells.append((np.median(rms / rms_h), np.median([p[lab] for r in peaks for p in r])))
        print(f"{d:9.2f} | {cells[0][0]:12.2f} {cells[0][1]:9.1f} | {cells[1][0]:12.2f} {cells[1][1]:9.1f}")


if __name__ == "__main__":
    main()
