"""Physics signatures of the simulated vibration (bearing-physics.md, "Signatures that tests check").

Signals are 0.8 s long at fixed speed and loads (1200 rpm, L = (-100, 0) N) with the default
sensor noise, so the fault frequencies are known exactly: f_r 20, FTF 7.40, BPFO 51.82, BPFI 88.18,
BSF 35.90 Hz. Each check would fail for a wrong kinematic rate, a defect fixed where it should turn
(or the reverse), a missing load zone, or the paper's ball kinematics in place of the physical one.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import find_peaks
from scipy.stats import kurtosis

from simulator.config import Operation
from simulator.defects import Defect
from simulator.envelope import envelope_spectrum, line_level, squared_envelope
from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies
from simulator.signal import simulate_signal

G = BearingGeometry()
OP = Operation(speed_std_rpm=0.0, load_x_std_n=0.0, load_y_std_n=0.0, duration_s=0.8)
F = characteristic_frequencies(G, 1200.0)
BAND = (300.0, 3000.0)


def _signal(defect, op=OP, seed=3):
    return simulate_signal(defect, operation=op, seed=seed)


def _envelope(sig):
    f, e = envelope_spectrum(sig.data, sig.fs_hz, BAND)
    e = e.sum(axis=0)
    background = np.median(e[(f > 5) & (f < 400)])
    return f, e, background


def _impact_period(sig, lo_s, hi_s):
    """Lag (s) of the most prominent autocorrelation peak of the squared envelope within [lo_s, hi_s]."""
    env = squared_envelope(sig.data, sig.fs_hz, BAND).sum(axis=0)
    env -= env.mean()
    ac = np.fft.irfft(np.abs(np.fft.rfft(env, 2 * env.size)) ** 2)[: env.size]
    lags = np.arange(env.size) / sig.fs_hz
    peaks, props = find_peaks(ac, prominence=0)
    sel = (lags[peaks] >= lo_s) & (lags[peaks] <= hi_s)
    return float(lags[peaks[sel][np.argmax(props["prominences"][sel])]])


@pytest.fixture(scope="module")
def healthy():
    return _signal(Defect())


def test_outer_race_in_load_zone_bpfo_harmonics(healthy):
    sig = _signal(Defect("outer", 0.5, -90))
    f, e, bg = _envelope(sig)
    band = (f > 5) & (f < 400)
    top = f[band][np.argsort(e[band])[::-1][:4]]
    harmonics = np.arange(1, 8) * F.bpfo
    assert all(np.min(np.abs(harmonics - t)) <= 1.5 for t in top), top
    for k in (1, 2, 3):
        assert line_level(f, e, k * F.bpfo) > 100 * bg
    # no modulation: the dent is fixed, every ball meets it under the same load
    for side in (F.shaft, F.ftf):
        assert line_level(f, e, F.bpfo + side) < 0.05 * line_level(f, e, F.bpfo)
    # the healthy bearing has a BPFO line too (varying compliance); the defect's is far stronger
    fh, eh, _ = _envelope(healthy)
    assert line_level(f, e, F.bpfo) > 20 * line_level(fh, eh, F.bpfo)
    assert _impact_period(sig, 0.012, 0.03) == pytest.approx(1 / F.bpfo, abs=1.5 / sig.fs_hz)


def test_inner_race_bpfi_with_shaft_sidebands():
    sig = _signal(Defect("inner", 0.5, 0))
    f, e, bg = _envelope(sig)
    lines = [F.shaft, F.bpfi - F.shaft, F.bpfi, F.bpfi + F.shaft]
    for v in lines:
        assert line_level(f, e, v) > 6 * bg, v
    # genuine lines: well above the spectrum half-way between them
    for v in (F.bpfi - F.shaft / 2, F.bpfi + F.shaft / 2):
        assert line_level(f, e, v) < 0.5 * line_level(f, e, F.bpfi)
    # a fixed outer-race dent in the load zone shows no shaft-rate modulation
    fo, eo, _ = _envelope(_signal(Defect("outer", 0.5, -90)))
    assert line_level(fo, eo, F.shaft) < 0.2 * line_level(f, e, F.shaft)


def test_ball_two_bsf_with_cage_sidebands():
    sig = _signal(Defect("ball", 0.5, -90))
    f, e, bg = _envelope(sig)
    for v in (F.ftf, 2 * F.bsf - F.ftf, 2 * F.bsf, 2 * F.bsf + F.ftf):
        assert line_level(f, e, v) > 6 * bg, v
    for v in (2 * F.bsf - F.ftf / 2, 2 * F.bsf + F.ftf / 2):
        assert line_level(f, e, v) < 0.3 * line_level(f, e, 2 * F.bsf)
    # physical kinematics: one strike per half spin revolution relative to the cage, 1 / (2 BSF)
    assert _impact_period(sig, 0.008, 0.016) == pytest.approx(1 / (2 * F.bsf), abs=1.5 / sig.fs_hz)


def test_paper_ball_kinematics_shift_the_strike_rate():
    sig = _signal(Defect("ball", 0.5, -90), OP.replace(ball_kinematics="paper"))
    assert _impact_period(sig, 0.008, 0.016) == pytest.approx(1 / (2 * (F.bsf + F.ftf)), abs=1.5 / sig.fs_hz)


@pytest.mark.parametrize("defect", [Defect("outer", 0.3, -90), Defect("inner", 0.3, 45), Defect("ball", 0.3, 0)])
def test_defects_raise_rms_or_kurtosis(defect, healthy):
    sig = _signal(defect)
    rms_ratio = np.sqrt(np.mean(sig.data.astype(float) ** 2)) / np.sqrt(np.mean(healthy.data.astype(float) ** 2))
    kurt_excess = np.max(kurtosis(sig.data, axis=1)) - np.max(kurtosis(healthy.data, axis=1))
    assert rms_ratio > 1.5 or kurt_excess > 5.0, (rms_ratio, kurt_excess)


@pytest.mark.parametrize("position", [45.0, 90.0])
def test_outer_race_outside_load_zone_is_almost_healthy(position, healthy):
    sig = _signal(Defect("outer", 0.8, position))
    rms = np.sqrt(np.mean(sig.data.astype(float) ** 2, axis=1))
    rms_h = np.sqrt(np.mean(healthy.data.astype(float) ** 2, axis=1))
    assert np.allclose(rms, rms_h, rtol=0.05)
    # while the same dent in the load zone is not
    inside = _signal(Defect("outer", 0.8, -90))
    assert np.sqrt(np.mean(inside.data.astype(float) ** 2)) > 3 * np.sqrt(np.mean(healthy.data.astype(float) ** 2))


def test_start_from_equilibrium_has_no_transient():
    sig = simulate_signal(Defect(), operation=OP.replace(settle_s=0.0, duration_s=0.2), seed=1, noise=False)
    x = sig.data.astype(float)
    n = int(0.02 * sig.fs_hz)
    assert np.abs(x[:, :n]).max() < 1.5 * np.abs(x[:, n:]).max()


def test_seed_reproduces_a_signal():
    a = simulate_signal(Defect("inner", 0.5, 0), seed=5, operation=OP.replace(duration_s=0.05))
    b = simulate_signal(Defect("inner", 0.5, 0), seed=5, operation=OP.replace(duration_s=0.05))
    c = simulate_signal(Defect("inner", 0.5, 0), seed=6, operation=OP.replace(duration_s=0.05))
    assert np.array_equal(a.data, b.data) and not np.array_equal(a.data, c.data)
    assert a.data.dtype == np.float32 and a.data.shape == (2, 1000)
