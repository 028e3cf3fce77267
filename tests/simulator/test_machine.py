"""Transfer path and healthy background (simulator.machine), checked against their parameters and
against the bearing's kinematics: the resonator's peak sits at f_r with gain 1 + g and a -3 dB width
of 2 zeta f_r; the fault lines (BPFO, BPFI) survive the path at their kinematic frequencies; the load
zone still decides whether an outer-race dent is seen; shaft harmonics appear at k f_r with their
amplitudes; and the opt-in pieces change nothing when absent."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.defects import Defect
from simulator.envelope import envelope_spectrum, line_level
from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies
from simulator.machine import Background, Resonance, TransferPath, load_machine
from simulator.signal import simulate_signal

FS = 40000.0
OP = Operation(fs_hz=FS, duration_s=0.8, speed_std_rpm=0.0, load_x_std_n=0.0, load_y_std_n=0.0)
F = characteristic_frequencies(BearingGeometry(), 1200.0)
PATH = TransferPath((Resonance(8000.0, 0.04, 12.0),))


@pytest.mark.parametrize("f_r, zeta, gain", [(3000.0, 0.05, 5.0), (12000.0, 0.02, 20.0)])
def test_resonator_peak_gain_and_bandwidth_match_the_parameters(f_r, zeta, gain):
    tp = TransferPath((Resonance(f_r, zeta, gain),), direct_gain=0.0)
    n = 2**16
    impulse = np.zeros(n + 100)
    impulse[100] = 1.0  # the path starts at rest (x[0] = 0): the output from sample 100 is the impulse response
    h = np.abs(np.fft.rfft(tp.apply(impulse, FS)[100:]))
    f = np.fft.rfftfreq(n, 1 / FS)
    k = int(np.argmax(h))
    assert abs(f[k] - f_r) < 0.01 * f_r
    assert h[k] == pytest.approx(gain, rel=0.01)
    above = f[h >= gain / np.sqrt(2)]
    assert above.max() - above.min() == pytest.approx(2 * zeta * f_r, rel=0.05)


def test_identity_path_and_silent_background_leave_signals_bit_identical():
    base = simulate("random", n=4, seed=1)
    same = simulate("random", n=4, seed=1, transfer=TransferPath(), background=Background())
    np.testing.assert_array_equal(base.signals, same.signals)


def test_resonance_above_nyquist_and_unknown_keys_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="Nyquist"):
        simulate(None, operation=Operation(), transfer=TransferPath((Resonance(15000.0),)))
    p = tmp_path / "m.toml"
    p.write_text("[transfer]\nresonances = [[5000.0, 0.05, 10.0]]\nbogus = 1\n")
    with pytest.raises(InputError, match="transfer.bogus"):
        load_machine(p)
    p.write_text("[transfer]\nresonances = [[5000.0, 1.5, 10.0]]\n")
    with pytest.raises(InputError, match="damping"):
        load_machine(p)
    p.write_text("[[transfer.resonances]]\nfrequency_hz = 5000.0\ndamping = 0.05\ngain = 3.0\n"
                 "[background]\nbroadband_m_s2 = 2.0\nshaft_harmonics_m_s2 = [0.5]\n")
    tp, bg = load_machine(p)
    assert tp.resonances == (Resonance(5000.0, 0.05, 3.0),) and bg.broadband_m_s2 == 2.0
    assert TransferPath.from_dict(tp.to_dict()) == tp and Background.from_dict(bg.to_dict()) == bg


def test_fault_lines_survive_the_transfer_path_at_their_kinematic_frequencies():
    bg = Background(broadband_m_s2=1.0)
    band = (6000.0, 10000.0)  # around the structural resonance, far above the contact resonance
    for defect, line in ((Defect("outer", 0.5, -90.0), F.bpfo), (Defect("inner", 0.5, -90.0), F.bpfi)):
        sig = simulate_signal(defect, operation=OP, seed=2, transfer=PATH, background=bg, channels=1)
        f, e = envelope_spectrum(sig.data[0], FS, band)
        floor = np.median(e[(f > 5) & (f < 400)])
        assert line_level(f, e, line) > 5 * floor
    healthy = simulate_signal(Defect(), operation=OP, seed=2, transfer=PATH, background=bg, channels=1)
    f, e = envelope_spectrum(healthy.data[0], FS, band)
    assert line_level(f, e, F.bpfo) < 4 * np.median(e[(f > 5) & (f < 400)])


def test_load_zone_still_decides_with_a_transfer_path():
    def rms(pos):
        d = Defect("outer", 0.5, pos)
        return simulate_signal(d, operation=OP, seed=4, transfer=PATH, channels=1).data.std()

    healthy = simulate_signal(Defect(), operation=OP, seed=4, transfer=PATH, channels=1).data.std()
    assert rms(-90.0) > 3 * healthy
    assert rms(90.0) < 1.2 * healthy


def test_shaft_harmonics_at_multiples_of_the_shaft_frequency():
    op = OP.replace(noise_std_m_s2=0.0)
    amps = (0.8, 0.3)
    sig = simulate_signal(Defect(), operation=op, seed=5, background=Background(shaft_harmonics_m_s2=amps),
                          channels=1, noise=False)
    base = simulate_signal(Defect(), operation=op, seed=5, channels=1, noise=False)
    x = sig.data[0].astype(float) - base.data[0]
    w = np.hanning(len(x))
    mag = np.abs(np.fft.rfft(x * w)) * 2 / w.sum()
    f = np.fft.rfftfreq(len(x), 1 / FS)
    for k, a in enumerate(amps, start=1):
        assert mag[np.argmin(abs(f - k * F.shaft))] == pytest.approx(a, rel=0.02)


def test_background_is_reproducible_and_one_channel_is_the_x_axis():
    kw = {"operation": Operation(duration_s=0.2), "background": Background(1.0, (0.5,), 0.3),
          "transfer": TransferPath((Resonance(5000.0),))}
    a = simulate("random", n=6, seed=3, workers=1, **kw)
    b = simulate("random", n=6, seed=3, workers=2, **kw)
    np.testing.assert_array_equal(a.signals, b.signals)
    one = simulate("random", n=6, seed=3, channels=1, **kw)
    assert one.signals.shape[1] == 1 and one.header["channels"] == ["a_x"]
    np.testing.assert_array_equal(one.signals[:, 0], a.signals[:, 0])
