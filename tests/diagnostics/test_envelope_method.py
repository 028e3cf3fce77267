"""The physics-first envelope method on synthetic bearing signals whose fault frequencies come from the
geometry (BPFO, BPFI, 2 BSF, FTF of the Table-1 bearing), independent of the simulator's dynamics:
impulse trains at the fault rate (with slip), each impulse ringing a structural resonance, the
inner race's amplitude-modulated by the shaft rotation through the load zone and the ball's by the
cage, over white noise and a shaft line (McFadden & Smith 1984)."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from diagnostics.envelope import EnvelopeModel, EnvelopeSettings, fault_orders, fit_envelope, indicators
from simulator.kinematics import characteristic_frequencies

from ._synth import FS, GEOM, RPM, T, batch


def test_fault_orders_are_the_geometry_s():
    o = fault_orders(GEOM)
    f = characteristic_frequencies(GEOM, 1200.0)
    assert o["BPFO"] == pytest.approx(f.bpfo / 20.0) and o["BPFI"] == pytest.approx(f.bpfi / 20.0)
    assert o["BPFO"] + o["BPFI"] == pytest.approx(GEOM.n_balls)
    assert 2 * o["BSF"] == pytest.approx(71.806 / 20.0, rel=1e-4)


@pytest.mark.parametrize("kind", ["O", "I", "B"])
def test_the_fault_family_stands_out_of_the_healthy_null(kind):
    healthy = indicators(batch("H", 12, 1), FS, RPM, GEOM)
    fault = indicators(batch(kind, 6, 2, amp=0.6), FS, RPM, GEOM)
    mu, sd = np.median(healthy.z, axis=0), np.std(healthy.z, axis=0)
    t = (fault.z - mu) / sd
    j = "OIB".index(kind)
    assert np.all(np.argmax(t, axis=1) == j), t
    assert np.all(t[:, j] > 3)
    # the textbook number: the carrier stands above the local median, well above any healthy line
    assert fault.peak[:, j].min() > healthy.peak[:, j].max() and np.all(healthy.peak < 8)


@pytest.mark.parametrize("error", [0.02, -0.02])
def test_speed_known_to_two_percent_is_tolerated(error):
    x = batch("O", 4, 3, amp=0.5)
    wrong = RPM * (1 + error)  # the operator's speed is 2 % off
    searched = indicators(x, FS, wrong, GEOM)
    exact = indicators(x, FS, RPM, GEOM)
    assert searched.z[:, 0] == pytest.approx(exact.z[:, 0], abs=0.2)
    assert np.all(np.abs(searched.speed_factor[:, 0] - 1) <= 0.02 + 1e-12)


def test_without_the_speed_search_a_five_percent_error_loses_the_lines():
    x = batch("O", 4, 3, amp=0.5)
    wrong = RPM * 1.05
    searched = indicators(x, FS, wrong, GEOM, EnvelopeSettings(speed_tolerance=0.05))
    fixed = indicators(x, FS, wrong, GEOM, EnvelopeSettings(speed_tolerance=0.0))
    assert np.all(searched.z[:, 0] > fixed.z[:, 0] + 0.5)


def test_fixed_band_and_kurtogram_agree_on_a_clear_fault():
    x = batch("I", 4, 4, amp=0.6)
    kg = indicators(x, FS, RPM, GEOM)
    fixed = indicators(x, FS, RPM, GEOM, EnvelopeSettings(band_hz=(4000.0, 8000.0)))
    kurt = indicators(x, FS, RPM, GEOM, EnvelopeSettings(band_selection="kurtogram"))
    for ind in (kg, fixed, kurt):
        assert np.all(np.argmax(ind.z, axis=1) == 1)
    for ind in (kg, kurt):  # the band read holds the 6-kHz resonance the impacts ring
        assert np.all((ind.band_hz[:, 1, 0] < 6500) & (ind.band_hz[:, 1, 1] > 5500))


@pytest.fixture(scope="module")
def model():
    sim_f = np.concatenate([batch(k, 12, 10 + i, amp=a) for i, k in enumerate("OIB") for a in (0.6, 1.0)])
    labels = np.repeat(list("OIB"), 24)
    return fit_envelope(batch("H", 24, 5), RPM, FS, GEOM, sim_healthy=batch("H", 36, 6), sim_healthy_rpm=RPM,
                        sim_faults=sim_f, sim_fault_labels=labels, sim_fault_rpm=RPM)


def test_posterior_is_right_on_unseen_faults(model):
    x = np.concatenate([batch("H", 10, 20)] + [batch(k, 10, 21 + i, amp=0.7) for i, k in enumerate("OIB")])
    y = np.repeat(list("HOIB"), 10)
    p = model.posterior(model.indicators(x, RPM))
    assert p.shape == (40, 4) and np.allclose(p.sum(axis=1), 1)
    pred = np.array(model.classes)[np.argmax(p, axis=1)]
    assert np.mean(pred == y) >= 0.9
    assert np.sum(pred[:10] == "H") >= 9  # the null's upper tail: about one false alarm in 20 windows


def test_a_louder_null_is_recalibrated_away(model):
    """Another machine: twice the noise floor and a 10 % faster shaft. Its healthy windows look faulty
    to the model until its null is measured on them; the fault side is kept."""
    loud = batch("H", 12, 30) * 1.0
    rng = np.random.default_rng(31)
    loud = (loud + 0.7 * np.sin(2 * np.pi * RPM / 60 * 2 * np.arange(int(FS * T)) / FS)
            + 1.5 * rng.standard_normal(loud.shape)).astype(np.float32)
    re = model.recalibrated(loud[:8], RPM)
    assert re.fault == model.fault and re.null != model.null
    p = re.posterior(re.indicators(loud[8:], RPM))
    assert np.all(np.argmax(p, axis=1) == 0)


def test_the_table_round_trips(model, tmp_path):
    back = EnvelopeModel.from_dict(model.to_dict(), GEOM, model.ood)
    x = batch("O", 3, 40, amp=0.4)
    assert np.allclose(back.posterior(back.indicators(x, RPM)), model.posterior(model.indicators(x, RPM)))
    model.save_ood(tmp_path / "ood.npz")
    term = EnvelopeModel.load_ood(tmp_path / "ood.npz")
    assert np.allclose(term.score(np.ones((1, 1, 24))), model.ood.score(np.ones((1, 1, 24))))


def test_ood_score_is_about_one_in_domain_and_large_elsewhere(model):
    own = model.ood_score(batch("H", 10, 50))
    other = model.ood_score(batch("H", 10, 51) * 20.0)  # a machine 20x louder
    assert np.median(own) < 1.5 and np.all(other > 3)


def test_bad_input_names_the_parameter():
    x = batch("O", 1, 60)
    with pytest.raises(InputError, match="rpm"):
        indicators(x, FS, -5.0, GEOM)
    with pytest.raises(InputError, match="band_min_hz"):  # BPFI's lines need a band wider than what is left
        indicators(x, FS, 60000.0, GEOM)
    with pytest.raises(InputError, match="band_hz"):
        indicators(x, FS, RPM, GEOM, EnvelopeSettings(band_hz=(5000.0, 5200.0)))
    with pytest.raises(InputError, match="speed_tolerance"):
        EnvelopeSettings(speed_tolerance=0.5)
    with pytest.raises(InputError, match="rpm"):  # too short to resolve the shaft order
        indicators(x[:, :, :400], FS, RPM, GEOM)
