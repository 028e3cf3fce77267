"""The realistic-contrast shift benchmark of ``bench_transfer.py`` (its docstring describes it).

Run through ``.venv/bin/python benchmarks/bench_transfer.py [--quick] [--seed S]``.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pandas as pd
from bench_transfer import auroc

from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.calibrate import calibrate, calibrate_envelope
from diagnostics.ingest import Recordings, encode_labels, resample
from diagnostics.predict import diagnose
from diagnostics.train import TrainConfig, fit
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.envelope import envelope_spectrum
from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies
from simulator.machine import Background, Resonance, TransferPath

FULL, HALF, WINDOW, REC_S = 48000.0, 24000.0, 0.5, 2.0
CLASSES = ("H", "O", "I")
MIX = (1 / 3, 1 / 3, 1 / 3, 0.0)
SEVERITY_TRAIN, SEVERITY_TEST = (1.1, 3.0), (1.2, 3.0)
SPEED_ERROR = 0.02
A = {
    "operation": Operation(fs_hz=HALF, duration_s=WINDOW, noise_std_m_s2=0.3),
    "transfer": TransferPath((Resonance(4000.0, 0.05, 6.0),)),
    "background": Background(0.5, (0.3, 0.1), 0.2),
    "position_range_deg": (-135.0, -45.0),
}
C = {
    "operation": Operation(fs_hz=FULL, duration_s=REC_S, noise_std_m_s2=1.5, speed_rpm=1500.0, speed_std_rpm=15.0,
                           load_x_n=-180.0, profile="rectangular"),
    "transfer": TransferPath((Resonance(7000.0, 0.04, 10.0), Resonance(15000.0, 0.03, 12.0))),
    "background": Background(2.5, (0.8, 0.4), 0.3),
    "position_range_deg": (-120.0, -60.0),
}
GEOMETRY = BearingGeometry()


def _rec(bank, name: str) -> Recordings:
    meta = bank.meta.reset_index(drop=True)
    return Recordings(bank.signals, bank.fs_hz, encode_labels(bank.labels), meta["defect_id"].to_numpy(), meta, name)


def _sim(machine: dict, n: int, seed: int, severity=None, healthy: bool = False, per_defect: int = 1):
    kw = {k: machine[k] for k in ("operation", "transfer", "background")}
    if healthy:
        return _rec(simulate(None, n=n, seed=seed, channels=1, **kw), f"healthy {seed}")
    return _rec(simulate("random", n=n, mix=MIX, signals_per_defect=per_defect, seed=seed, channels=1,
                         position_range_deg=machine["position_range_deg"], severity_range=severity, **kw), f"{seed}")


def _half_rate(rec: Recordings, every: int = 3) -> list[Recordings]:
    """One recording per entry; every ``every``-th one resampled to the half rate (anti-aliased)."""
    out = []
    for i in range(rec.n):
        one = rec.subset([i])
        if i % every == every - 1:
            one = replace(one, signals=resample(one.signals, one.fs_hz, HALF), fs_hz=HALF)
        out.append(one)
    return out


def _told_speed(rec: Recordings, rng: np.random.Generator) -> np.ndarray:
    return rec.meta["speed_rpm"].to_numpy() * (1.0 + rng.uniform(-SPEED_ERROR, SPEED_ERROR, rec.n))


def _frame(model, parts: list[Recordings], speeds: np.ndarray, method: str) -> pd.DataFrame:
    frames = []
    for i, (r, s) in enumerate(zip(parts, speeds, strict=True)):
        if method == "envelope":
            f = diagnose(model, r, method="envelope", rpm=float(s))
        else:
            f = diagnose(model, r, k=30, rpm=float(s), device="cpu")
        f["rec"] = i
        frames.append(f)
    return pd.concat(frames, ignore_index=True)


def textbook_ratios(x: np.ndarray, fs_hz: float, rpm: float) -> dict[str, float]:
    """The textbook number of one window: per family O, I, the largest of the first 3 harmonics' SES
    peaks (band-pass 2-20 kHz capped at 0.45 fs, squared Hilbert envelope; within 3 % + one bin of the
    line) over the local median (+-1 shaft order)."""
    freqs, ses = envelope_spectrum(x, fs_hz, (2000.0, min(20000.0, 0.45 * fs_hz)))
    df = freqs[1]
    f = characteristic_frequencies(GEOMETRY, float(rpm))
    best = {}
    for lab, f0 in (("O", f.bpfo), ("I", f.bpfi)):
        ratios = []
        for k in (1, 2, 3):
            fk = k * f0
            tol = 0.03 * fk + df
            line = ses[(freqs >= fk - tol) & (freqs <= fk + tol)].max()
            local = np.median(ses[(freqs >= fk - f.shaft) & (freqs <= fk + f.shaft)])
            ratios.append(line / max(local, 1e-300))
        best[lab] = float(max(ratios))
    return best


def textbook(parts: list[Recordings], speeds: np.ndarray) -> pd.DataFrame:
    """The textbook rule (module docstring of bench_transfer) on 0.5-s windows of every recording:
    H if both ratios of :func:`textbook_ratios` are below 8, else the family of the larger."""
    rows = []
    for i, (r, rpm) in enumerate(zip(parts, speeds, strict=True)):
        n = int(round(WINDOW * r.fs_hz))
        x = r.signals[0, 0]
        for w in range(len(x) // n):
            best = textbook_ratios(x[w * n:(w + 1) * n], r.fs_hz, float(rpm))
            pred = "H" if max(best.values()) < 8 else max(best, key=best.get)
            rows.append({"rec": i, "state": DIAGNOSTIC_LABELS[int(r.labels[0])], "pred": pred})
    return pd.DataFrame(rows)


def scores(frame: pd.DataFrame) -> dict:
    """Per-window and per-recording (majority) accuracy per class and balanced."""
    y = frame["state"].astype(str).to_numpy()
    p = frame["pred"].astype(str).to_numpy()
    win = {c: float(np.mean(p[y == c] == c)) for c in CLASSES}
    win["balanced"] = float(np.mean([win[c] for c in CLASSES]))
    per = []
    for _, g in frame.groupby("rec"):
        counts = g["pred"].astype(str).value_counts()
        top = counts[counts == counts.max()].index
        probs = [c for c in g.columns if c.startswith("p_")]
        if len(top) > 1 and probs:  # a tie: the label of larger mean posterior
            mean = g[[f"p_{c}" for c in top if f"p_{c}" in g.columns]].mean()
            vote = mean.idxmax()[2:] if len(mean) else top[0]
        else:
            vote = top[0]
        per.append((str(g["state"].iloc[0]), vote))
    per = np.array(per)
    rec = {c: float(np.mean(per[per[:, 0] == c, 1] == c)) for c in CLASSES}
    rec["balanced"] = float(np.mean([rec[c] for c in CLASSES]))
    return {"window": win, "recording": rec}


def _windows(rec: Recordings, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = rec.signals[:, :1]
    k = x.shape[-1] // n
    w = x[:, :, : k * n].reshape(rec.n, 1, k, n).transpose(0, 2, 1, 3).reshape(-1, 1, n)
    return w, np.repeat(rec.meta["speed_rpm"].to_numpy(), k)


def run_realistic(quick: bool, epochs: int, seed: int) -> None:
    s0 = 100 * seed
    n_rec = 30 if quick else 60
    n_train = 180 if quick else 360
    rng = np.random.default_rng(s0 + 1)
    t = {}
    t0 = time.perf_counter()
    test = _sim(C, n_rec, s0 + 21, SEVERITY_TEST)
    parts = _half_rate(test)
    told = _told_speed(test, rng)
    c_healthy = _sim(C, 12, s0 + 22, healthy=True)
    c_cal_parts = _half_rate(c_healthy)
    a_healthy = _sim({**A, "operation": A["operation"].replace(duration_s=REC_S)}, 12, s0 + 23, healthy=True)
    t["simulate test + healthy"] = time.perf_counter() - t0
    print(f"test machine C: {n_rec} recordings of {REC_S:g} s (H/O/I), {sum(p.fs_hz == HALF for p in parts)} at "
          f"{HALF:g} Hz; severity reached: median {np.median(test.meta['severity'][test.meta['label'] != 'H']):.2f}, "
          f"range {test.meta['severity'][test.meta['label'] != 'H'].min():.2f}-"
          f"{test.meta['severity'][test.meta['label'] != 'H'].max():.2f}")

    results, ood = {}, {}
    t0 = time.perf_counter()
    cal_a = calibrate([a_healthy])
    env_a = calibrate_envelope([a_healthy], cal_a, GEOMETRY, window_s=WINDOW, classes=CLASSES, seed=s0 + 31,
                               rpm=[None])
    cal_c = calibrate(c_cal_parts)
    env_c = calibrate_envelope(c_cal_parts, cal_c, GEOMETRY, window_s=WINDOW, classes=CLASSES, seed=s0 + 32,
                               rpm=[None] * len(c_cal_parts))
    t["calibrate envelope (A and C)"] = time.perf_counter() - t0
    print(f"calibration of C at {cal_c.fs_hz:g} Hz (truth 7000 Hz, zeta 0.04, gain 10; 15 kHz above its Nyquist): "
          f"resonances {[(round(f), round(z, 3), round(g, 1)) for f, z, g in cal_c.resonances]}, broadband "
          f"{cal_c.broadband_m_s2:.3g} m/s^2")
    t0 = time.perf_counter()
    for name, m in (("envelope, calibrated on A", env_a), ("envelope, calibrated on C", env_c)):
        results[name] = _frame(m, parts, told, "envelope")
    results["textbook rule (baseline)"] = textbook(parts, told)
    t["diagnose envelope + textbook"] = time.perf_counter() - t0
    # OOD of the envelope model calibrated on A: C's windows against held-out A windows
    held_a = _sim({**A, "operation": A["operation"].replace(duration_s=REC_S)}, 30, s0 + 24, SEVERITY_TRAIN)
    own = _frame(env_a, [held_a.subset([i]) for i in range(held_a.n)], held_a.meta["speed_rpm"].to_numpy(), "envelope")
    ood["envelope, calibrated on A"] = auroc(own["ood_score"].to_numpy(), results["envelope, calibrated on A"]
                                             ["ood_score"].to_numpy())
    held_c = _half_rate(_sim(C, 9, s0 + 25, healthy=True))
    own_c = _frame(env_c, held_c, np.array([h.meta["speed_rpm"].iloc[0] for h in held_c]), "envelope")
    print(f"held-out healthy windows of C scored by the envelope model calibrated on C: median ood_score "
          f"{own_c['ood_score'].median():.2f}")

    t0 = time.perf_counter()
    sec = cal_c.sections()
    c_fit = {"operation": A["operation"].replace(noise_std_m_s2=0.0, speed_rpm=cal_c.rpm, load_x_n=-100.0,
                                                 profile="rectangular"),
             "transfer": TransferPath.from_dict(sec["transfer"]), "background": Background.from_dict(sec["background"]),
             "position_range_deg": A["position_range_deg"]}
    train_a = _sim(A, n_train, s0 + 41, SEVERITY_TRAIN, per_defect=3)
    train_c = _sim(c_fit, n_train, s0 + 42, SEVERITY_TRAIN, per_defect=3)
    t["simulate CNN training sets"] = time.perf_counter() - t0
    for features in ("fft", "envelope-order"):
        cfg = TrainConfig(seed=0, features=features, max_epochs=epochs, patience=15, device="cpu", classes=CLASSES)
        for cal_name, train in (("A", train_a), ("C (calibrated)", train_c)):
            t0 = time.perf_counter()
            model = fit(train, cfg)
            name = f"CNN {features}, trained on {cal_name}"
            results[name] = _frame(model, parts, told, "cnn")
            if cal_name == "A":
                held = diagnose(model, held_a, k=30, device="cpu")
                ood[name] = auroc(held["ood_score"].to_numpy(), results[name]["ood_score"].to_numpy())
            else:
                own_cal = _frame(model, held_c, np.array([h.meta["speed_rpm"].iloc[0] for h in held_c]), "cnn")
                print(f"{name}: held-out healthy windows of C, median ood_score {own_cal['ood_score'].median():.2f} "
                      f"(ood_features {own_cal['ood_features'].median():.2f}, ood_spectrum "
                      f"{own_cal['ood_spectrum'].median():.2f})")
            t[name] = time.perf_counter() - t0

    base = scores(results["textbook rule (baseline)"])
    print(f"\naccuracy on machine C ({n_rec} recordings, {sum(len(f) for f in [results['textbook rule (baseline)']])}"
          " windows); per recording (majority) | per window")
    print(f"{'method':>36} {'H':>6} {'O':>6} {'I':>6} {'bal.':>6} | {'H':>6} {'O':>6} {'I':>6} {'bal.':>6} "
          f"{'vs baseline':>11} {'OOD AUROC':>9}")
    for name, frame in results.items():
        sc = scores(frame)
        r, w = sc["recording"], sc["window"]
        ratio = r["balanced"] / max(base["recording"]["balanced"], 1e-12)
        print(f"{name:>36} " + " ".join(f"{r[c]:6.3f}" for c in (*CLASSES, "balanced")) + " | "
              + " ".join(f"{w[c]:6.3f}" for c in (*CLASSES, "balanced"))
              + f" {ratio:10.3f}x" + (f" {ood[name]:9.3f}" if name in ood else ""))
    print("\nwall time (s): " + ", ".join(f"{k} {v:.1f}" for k, v in t.items()) + f"; total {sum(t.values()):.1f}")
