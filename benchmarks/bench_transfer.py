"""Domain-shift benchmarks: train on one simulated machine, diagnose another.

Usage::

    .venv/bin/python benchmarks/bench_transfer.py                # the realistic-contrast machine (below)
    .venv/bin/python benchmarks/bench_transfer.py --quick        # smaller sets
    .venv/bin/python benchmarks/bench_transfer.py --loud         # the loud-fault machine pair (further below)

Realistic contrast (the default)
--------------------------------
The test machine C is what a real rig looks like to a model trained on simulation: faults only
1.2-3x the healthy RMS (``severity_range``), sharp-edged spalls (rectangular dents, whose impacts
reach the structure's resonances), its own two resonances, floor and load, a third of its
recordings at half the rate, one channel, and each recording's speed known only to +-2 %. Every
model works at the lowest rate of the recordings it is meant for (half the full rate), as
``cbm calibrate`` and ``cbm simulate`` choose it, and never sees a recording upsampled.

=================  ==============================  ==========================================
                   training machine A              test machine C
=================  ==============================  ==========================================
resonances         4 kHz, zeta 0.05, gain 6        7 kHz (zeta 0.04, gain 10) and 15 kHz
                                                   (zeta 0.03, gain 12; above half-rate Nyquist)
broadband floor    0.5 m/s^2 (+ 0.3 sensor)        2.5 m/s^2 (+ 1.5 sensor)
shaft harmonics    0.3, 0.1 m/s^2                  0.8, 0.4 m/s^2
speed              1200 +- 12 rpm                  1500 +- 15 rpm, told with a +-2 % error
load L_X           -100 N                          -180 N
dents              cosine, severity 1.1-3           rectangular, severity 1.2-3
rate               24 kHz                          48 kHz (2/3 of the recordings), 24 kHz (1/3)
=================  ==============================  ==========================================

Methods, all run in this script on the same recordings (2 s each, four 0.5-s windows):
the envelope method calibrated on machine A (healthy A recordings, fault side simulated on A's
fit) and calibrated on machine C (``cbm calibrate`` of healthy C recordings that the test never
sees); the CNN with FFT and with envelope-order features, trained on A or on the simulation of
C's calibrated machine, both at severities 1.1-3; and the textbook rule as the baseline (band-pass
2-20 kHz, capped at 0.45 fs, squared Hilbert envelope, the peak over the local median at the first
3 harmonics of BPFO and BPFI, H if both are below 8, else the larger). Printed: per-recording
(majority of windows) and per-window accuracy per class and balanced, and the OOD AUROC of C's
windows against held-out windows of the model's own training machine.

Loud faults (``--loud``: the benchmark of the multi-axis machine pair)
----------------------------------------------------------------------

Both machines carry the same bearing (Table 1) and one accelerometer channel (a_x) at 40 kHz, 0.5 s
windows, labels H, O, I (the public rig recordings have no ball faults).

=================  ==============================  ==========================================
                   source (training) machine A     shifted (test) machine B
=================  ==============================  ==========================================
resonance          4 kHz, zeta 0.05, gain 6        11 kHz, zeta 0.03, gain 15
broadband floor    0.5 m/s^2 (+ 0.3 sensor)        3.5 m/s^2 (+ 2.1 sensor): 7x A's floor
shaft harmonics    0.3, 0.1 m/s^2 (spread 0.2)     1.0, 0.5 m/s^2 (spread 0.3)
speed              1200 +- 12 rpm                  1236 +- 12 rpm (+3 %)
load L_X           -100 +- 10 N                    -250 +- 10 N
dent positions     -135 .. -45 deg                   -120 .. -60 deg (load zone only)
=================  ==============================  ==========================================

Every model is told each test recording's shaft speed (as a manifest's ``rpm`` column would give
it): the fft models rescale the time axis to the nominal speed, the envelope-order models read
their orders at it. Four models are trained (FFT or envelope-order features; on machine A,
or on machine A's protocol simulated with the ``cbm calibrate`` fit of 20 healthy recordings of
machine B, whose seed is disjoint from the test set's) and tested on machine B. The OOD score of the
uncalibrated models ranks machine-B windows against in-domain machine-A test windows (AUROC, the
probability that a shifted window scores above an in-domain one). Printed: per-class and overall
accuracy, AUROC, and the wall time of each step. No setting here was tuned on the test set.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from diagnostics.calibrate import calibrate
from diagnostics.ingest import Recordings, encode_labels
from diagnostics.predict import diagnose
from diagnostics.train import TrainConfig, fit
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.machine import Background, Resonance, TransferPath

FS, DURATION, CLASSES, TEST_RPM = 40000.0, 0.5, ("H", "O", "I"), 1236.0  # TEST_RPM: machine B nominal
MIX = (1 / 3, 1 / 3, 1 / 3, 0.0)
SOURCE = {
    "operation": Operation(fs_hz=FS, duration_s=DURATION, noise_std_m_s2=0.3),
    "transfer": TransferPath((Resonance(4000.0, 0.05, 6.0),)),
    "background": Background(0.5, (0.3, 0.1), 0.2),
    "position_range_deg": (-135.0, -45.0),
}
TARGET = {
    "operation": Operation(fs_hz=FS, duration_s=DURATION, noise_std_m_s2=2.1, speed_rpm=TEST_RPM, load_x_n=-250.0),
    "transfer": TransferPath((Resonance(11000.0, 0.03, 15.0),)),
    "background": Background(3.5, (1.0, 0.5), 0.3),
    "position_range_deg": (-120.0, -60.0),
}


def _recordings(bank, name: str) -> Recordings:
    meta = bank.meta.reset_index(drop=True)
    return Recordings(bank.signals, bank.fs_hz, encode_labels(bank.labels), meta["defect_id"].to_numpy(), meta, name)


def _sim(machine: dict, n: int, seed: int, per_defect: int, protocol: str | None = "random") -> Recordings:
    kw = {k: machine[k] for k in ("operation", "transfer", "background")}
    if protocol is None:
        bank = simulate(None, n=n, seed=seed, channels=1, **kw)
    else:
        bank = simulate(protocol, n=n, mix=MIX, signals_per_defect=per_defect, seed=seed, channels=1,
                        position_range_deg=machine["position_range_deg"], **kw)
    return _recordings(bank, f"seed {seed}")


def auroc(neg: np.ndarray, pos: np.ndarray) -> float:
    """P(pos > neg) + P(pos = neg) / 2 (the Mann-Whitney statistic)."""
    from scipy.stats import rankdata

    r = rankdata(np.concatenate([neg, pos]))
    n0, n1 = len(neg), len(pos)
    return float((r[n0:].sum() - n1 * (n1 + 1) / 2) / (n0 * n1))


def _scores(frame, classes=CLASSES) -> dict:
    y = frame["state"].to_numpy(str)
    pred = frame["pred"].to_numpy(str)
    out = {c: float(np.mean(pred[y == c] == c)) for c in classes}
    out["overall"] = float(np.mean(pred == y))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller training and test sets")
    ap.add_argument("--loud", action="store_true", help="the loud-fault machine pair instead")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0, help="offset of every simulation seed (a fresh draw of all sets)")
    args = ap.parse_args()
    if not args.loud:
        from bench_transfer_realistic import run_realistic

        run_realistic(args.quick, args.epochs, args.seed)
        return
    s0 = 10 * args.seed
    n_train, n_test = (180, 60) if args.quick else (360, 150)
    t = {}
    t0 = time.perf_counter()
    src_train = _sim(SOURCE, n_train, s0 + 11, 3)
    src_test = _sim(SOURCE, n_test, s0 + 12, 1)
    tgt_test = _sim(TARGET, n_test, s0 + 13, 1)
    tgt_healthy = _sim(TARGET, 20, s0 + 14, 1, protocol=None)
    t["simulate source + target"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cal = calibrate([tgt_healthy])
    sec = cal.sections()
    cal_machine = {
        "operation": SOURCE["operation"].replace(noise_std_m_s2=sec["operation"]["noise_std_m_s2"]),
        "transfer": TransferPath.from_dict(sec["transfer"]),
        "background": Background.from_dict(sec["background"]),
        "position_range_deg": SOURCE["position_range_deg"],
    }
    cal_train = _sim(cal_machine, n_train, s0 + 15, 3)
    t["calibrate + simulate calibrated"] = time.perf_counter() - t0
    print("calibration of machine B (truth: 11000 Hz, zeta 0.03, gain 15; broadband 3.5 m/s^2, harmonics 1.0, 0.5):")
    print(f"  resonances {[(round(f), round(z, 4), round(g, 2)) for f, z, g in cal.resonances]}, broadband "
          f"{cal.broadband_m_s2:.3g} m/s^2, harmonics {[round(a, 3) for a in cal.shaft_harmonics_m_s2]}, "
          f"speed {cal.rpm:.1f} rpm")

    tgt_speed = tgt_test.meta["speed_rpm"].to_numpy()  # each recording's speed, as a manifest gives it
    rows, auc = [], {}
    for features in ("fft", "envelope-order"):
        cfg = TrainConfig(seed=0, features=features, max_epochs=args.epochs, patience=15, device="cpu",
                          classes=CLASSES)
        for calibrated, train in ((False, src_train), (True, cal_train)):
            t0 = time.perf_counter()
            model = fit(train, cfg)
            t[f"train {features}{' calibrated' if calibrated else ''}"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            shifted = diagnose(model, tgt_test, k=30, rpm=tgt_speed, device="cpu")
            rows.append((features, "yes" if calibrated else "no", _scores(shifted),
                         model.metrics["val_mc_dropout"]["accuracy"]))
            if not calibrated:
                own = diagnose(model, src_test, k=30, device="cpu")
                auc[features] = ({c: auroc(own[c].to_numpy(), shifted[c].to_numpy())
                                  for c in ("ood_score", "ood_features", "ood_spectrum")}, _scores(own)["overall"],
                                 float((own["ood_score"] > 1).mean()))
            t[f"diagnose {features}{' calibrated' if calibrated else ''}"] = time.perf_counter() - t0

    print(f"\naccuracy on machine B ({n_test} windows, H/O/I), MC dropout K = 30")
    print(f"{'features':>15} {'calibrated':>10} {'H':>6} {'O':>6} {'I':>6} {'overall':>8} {'val (own)':>10}")
    for features, calibrated, s, val in rows:
        print(f"{features:>15} {calibrated:>10} {s['H']:6.3f} {s['O']:6.3f} {s['I']:6.3f} {s['overall']:8.3f} "
              f"{val:10.3f}")
    print("\nOOD score, uncalibrated models: AUROC machine B vs in-domain machine A test windows")
    for features, (a, acc, fpr) in auc.items():
        print(f"{features:>15}: AUROC ood_score {a['ood_score']:.3f} (ood_features {a['ood_features']:.3f}, "
              f"ood_spectrum {a['ood_spectrum']:.3f}); in-domain windows above 1: {fpr:.3f}; in-domain test "
              f"accuracy {acc:.3f}")
    print("\nwall time (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items()) + f"; total {sum(t.values()):.1f}")


if __name__ == "__main__":
    main()
