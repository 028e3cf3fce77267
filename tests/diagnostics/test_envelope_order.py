"""Envelope-order features and the fast kurtogram, against kinematic truth: impacts at a fault rate
exciting a resonance give lines at that rate's shaft order, wherever the resonance lies and whatever
the gain; the kurtogram picks the band holding the resonance."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from diagnostics.features import FeatureSpec, envelope_order_spectra, fast_kurtogram, features
from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies

FS, T = 20000.0, 20000
RPM = 1200.0
FREQ = characteristic_frequencies(BearingGeometry(), RPM)


def impacts(rate_hz: float, f_res: float, gain: float = 1.0, noise: float = 0.3, seed: int = 0) -> np.ndarray:
    """Decaying f_res bursts at ``rate_hz`` in white noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / FS
    x = noise * rng.standard_normal(T)
    burst = np.exp(-2 * np.pi * 0.04 * f_res * t[:300]) * np.sin(2 * np.pi * f_res * t[:300])
    train = np.zeros(T)
    train[(np.arange(0, 1, 1 / rate_hz) * FS).astype(int)] = 1.0
    return x + gain * np.convolve(train, burst)[:T]


SPEC = FeatureSpec(FS, T, kind="envelope-order", n_channels=1, band_min_hz=1000.0)


@pytest.mark.parametrize("f_res, gain", [(3000.0, 1.0), (7000.0, 5.0)])
@pytest.mark.parametrize("name", ["bpfo", "bpfi"])
def test_fault_rate_appears_at_its_shaft_order(f_res, gain, name):
    rate = getattr(FREQ, name)
    x = impacts(rate, f_res, gain)[None, None]
    f = envelope_order_spectra(x, SPEC, FREQ.shaft)[0, 0]
    order = rate / FREQ.shaft  # BPFO 2.591, BPFI 4.409 orders at any speed
    k = int(np.argmax(f[SPEC.orders < order + 0.5]))
    assert abs(SPEC.orders[k] - order) <= SPEC.order_step
    assert f[k] > np.log(5.0)  # five times the spectrum's median


def test_orders_do_not_move_with_speed():
    a = envelope_order_spectra(impacts(FREQ.bpfo, 4000.0)[None, None], SPEC, FREQ.shaft)[0, 0]
    f2 = characteristic_frequencies(BearingGeometry(), 1.2 * RPM)
    b = envelope_order_spectra(impacts(f2.bpfo, 4000.0)[None, None], SPEC, f2.shaft)[0, 0]
    assert np.argmax(a) == np.argmax(b)


def test_kurtogram_picks_the_band_of_the_resonance():
    x = np.stack([impacts(FREQ.bpfo, 6000.0), impacts(FREQ.bpfi, 2500.0)])
    kg, env = fast_kurtogram(x, FS, min_band_hz=500.0)
    assert kg.f_lo_hz[0] <= 6000.0 <= kg.f_hi_hz[0] and kg.f_lo_hz[1] <= 2500.0 <= kg.f_hi_hz[1]
    assert np.all(kg.kurtosis > 1.0)
    noise = np.random.default_rng(3).standard_normal((4, T))
    assert np.all(np.abs(fast_kurtogram(noise, FS, 500.0)[0].kurtosis) < 0.5)  # Gaussian: SK near 0


def test_spec_round_trip_and_checks():
    assert FeatureSpec.from_dict(SPEC.to_dict()) == SPEC
    assert SPEC.n_inputs == 2 and FeatureSpec(FS, T).n_inputs == 2 and FeatureSpec(FS, T, n_channels=1).n_inputs == 1
    with pytest.raises(InputError, match="features"):
        FeatureSpec(FS, T, kind="wavelet")
    with pytest.raises(InputError, match="rpm"):
        features(np.zeros((1, 1, T)), SPEC, None)
    with pytest.raises(InputError, match="channel"):
        envelope_order_spectra(np.zeros((1, 2, T)), SPEC, 20.0)


def test_each_order_is_read_against_its_own_background():
    """The default input is level-invariant (a window 100x louder gives the same features) and reads a
    line against the running median around it; models written without the key keep the old global
    median, so their features do not change."""
    x = impacts(FREQ.bpfo, 6000.0)[None, None].astype(np.float32)
    spec = FeatureSpec(FS, T, kind="envelope-order", n_channels=1)
    assert spec.background == "local"
    f1 = envelope_order_spectra(x, spec, RPM / 60)
    f100 = envelope_order_spectra(100 * x, spec, RPM / 60)
    assert np.allclose(f1, f100, atol=1e-4)
    k = int(round(FREQ.bpfo / (RPM / 60) / spec.order_step)) - 1
    assert np.exp(f1[0, 0, k]) > 5  # the BPFO line stands 5x over its local background
    old = FeatureSpec.from_dict({k: v for k, v in spec.to_dict().items() if k != "background"})
    assert old.background == "median"
    fm = envelope_order_spectra(x, old, RPM / 60)
    med = np.exp(fm[0, 0]) - 1e-4
    assert np.median(med) == pytest.approx(1.0, rel=1e-3)  # divided by the median over all orders
    with pytest.raises(InputError, match="background"):
        FeatureSpec(FS, T, kind="envelope-order", background="mean")
