"""cbm calibrate's fit recovers the machine it was given: simulated healthy recordings of a known
transfer path and background give back its resonance (frequency, damping, gain), broadband level
and shaft harmonics within the resolution of the spectrum."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from diagnostics.calibrate import calibrate, write_machine
from diagnostics.ingest import Recordings, encode_labels
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.machine import Background, Resonance, TransferPath, load_machine

OP = Operation(fs_hz=40000.0, duration_s=0.5, noise_std_m_s2=0.0)
TRUE = TransferPath((Resonance(9000.0, 0.03, 12.0),))
BG = Background(3.0, (0.8, 0.3), 0.1)


@pytest.fixture(scope="module")
def healthy():
    b = simulate(None, n=8, operation=OP, transfer=TRUE, background=BG, channels=1, seed=1)
    return Recordings(b.signals, b.fs_hz, encode_labels(b.labels), None, b.meta, "sim")


def test_recovers_resonance_floor_and_harmonics(healthy, tmp_path):
    cal = calibrate([healthy])
    assert len(cal.resonances) == 1
    f, zeta, gain = cal.resonances[0]
    df = cal.freqs_hz[1] - cal.freqs_hz[0]
    assert abs(f - 9000.0) <= 3 * df
    assert zeta == pytest.approx(0.03, rel=0.25)
    assert gain == pytest.approx(12.0, rel=0.25)  # the running median flattens the peak a little
    assert cal.broadband_m_s2 == pytest.approx(3.0, rel=0.15)
    assert cal.shaft_harmonics_m_s2[:2] == pytest.approx((0.8, 0.3), rel=0.2)
    assert cal.rpm == pytest.approx(1200.0, rel=0.02)
    out = write_machine(cal, tmp_path / "machine.toml", ["sim"])
    tp, bg = load_machine(out)  # the written file is a valid simulator config
    assert tp.resonances[0].frequency_hz == pytest.approx(f) and bg.broadband_m_s2 == pytest.approx(cal.broadband_m_s2)


def test_refuses_faulty_recordings(healthy):
    faulty = Recordings(healthy.signals, healthy.fs_hz, np.full(healthy.n, 1), None, None, "f")
    with pytest.raises(InputError, match="healthy"):
        calibrate([faulty])
    with pytest.raises(InputError, match="healthy"):
        calibrate([])


def test_mixed_rates_are_calibrated_at_the_lowest(healthy):
    """A recording at half the rate: the machine is fitted at that rate (the others are resampled
    down, none up), and the 9-kHz resonance, below its 10-kHz Nyquist frequency, is still found."""
    from diagnostics.ingest import resample

    half = Recordings(resample(healthy.signals, healthy.fs_hz, 20000.0), 20000.0, None, None, healthy.meta, "half")
    cal = calibrate([healthy, half])
    assert cal.fs_hz == 20000.0
    assert abs(cal.resonances[0][0] - 9000.0) < 100
