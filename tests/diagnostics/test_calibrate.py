"""cbm calibrate's fit recovers the machine it was given: simulated healthy recordings of a known
transfer path and background give back its resonance (frequency, damping, gain), broadband level
and shaft harmonics within the resolution of the spectrum."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from diagnostics.calibrate import Calibration, calibrate, write_machine
from diagnostics.ingest import Recordings, encode_labels
from simulator.config import Operation, load_config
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


_positive = st.floats(1e-6, 1e6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fs=st.floats(1e3, 2e5), rpm=st.none() | _positive,
       res=st.lists(st.tuples(st.floats(1.0, 500.0), st.floats(1e-3, 0.99), st.floats(0.0, 1e3)), max_size=3),
       broadband=st.floats(0.0, 1e3), harmonics=st.lists(st.floats(0.0, 1e3), max_size=5),
       spread=st.floats(0.0, 2.0), sources=st.lists(st.text(max_size=20), max_size=3))
def test_a_written_machine_reads_back_to_the_same_values(tmp_path, fs, rpm, res, broadband, harmonics, spread,
                                                         sources):
    """Whatever was fitted (and whatever the recordings' names), machine.toml reads back to the same
    [operation], [transfer] and [background] values through the simulator's own reader."""
    cal = Calibration(fs, rpm, 1e-3, tuple(res), broadband, tuple(harmonics), spread, np.zeros(2), np.zeros(2),
                      np.ones(1))
    out = write_machine(cal, tmp_path / "machine.toml", sources)
    assert tomllib.loads(out.read_text()) == cal.sections()
    tp, bg = load_machine(out)
    assert [(r.frequency_hz, r.damping, r.gain) for r in tp.resonances] == list(res)
    assert (bg.broadband_m_s2, bg.shaft_harmonics_m_s2, bg.level_spread) == (broadband, tuple(harmonics), spread)
    assert load_config(out)[1].fs_hz == fs
    assert "resonances = [\n" in out.read_text() or not res  # one resonance per line


def test_mixed_rates_are_calibrated_at_the_lowest(healthy):
    """A recording at half the rate: the machine is fitted at that rate (the others are resampled
    down, none up), and the 9-kHz resonance, below its 10-kHz Nyquist frequency, is still found."""
    from diagnostics.ingest import resample

    half = Recordings(resample(healthy.signals, healthy.fs_hz, 20000.0), 20000.0, None, None, healthy.meta, "half")
    cal = calibrate([healthy, half])
    assert cal.fs_hz == 20000.0
    assert abs(cal.resonances[0][0] - 9000.0) < 100
