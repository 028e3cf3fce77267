"""FFT features: amplitudes of known sinusoids, bin layout, rate robustness, standardisation."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from diagnostics.features import FeatureSpec, Normalizer, spectra
from diagnostics.ingest import Recordings, to_model_windows


def _tone(fs, n, f, amp, phase=0.0):
    t = np.arange(n) / fs
    return amp * np.sin(2 * np.pi * f * t + phase)


@pytest.mark.parametrize("window", ["hann", "rect"])
def test_bin_centred_sinusoid_gives_its_amplitude(window):
    spec = FeatureSpec(4000.0, 4000, 500.0, window)  # df = 1 Hz
    x = np.stack([_tone(4000, 4000, 88.0, 2.5), _tone(4000, 4000, 52.0, 0.7, 1.0)])[None] + 3.0  # DC offset
    m = spectra(x, spec)[0]
    assert spec.n_bins == 500 and spec.freqs_hz[87] == pytest.approx(88.0)
    assert m[0, 87] == pytest.approx(2.5, rel=1e-4)
    assert m[1, 51] == pytest.approx(0.7, rel=1e-4)
    assert np.argmax(m[0]) == 87 and np.argmax(m[1]) == 51
    if window == "rect":  # no leakage at bin centres: all other bins vanish
        assert np.delete(m[0], 87).max() < 1e-6


def test_bins_stop_at_cutoff_and_reject_bad_specs():
    spec = FeatureSpec(20000.0, 20000, 2000.0)
    assert spec.n_bins == 2000 and spec.freqs_hz[-1] == pytest.approx(2000.0) and spec.df_hz == 1.0
    with pytest.raises(InputError, match="f_cutoff_hz"):
        FeatureSpec(2000.0, 2000, 1000.0)  # at Nyquist
    with pytest.raises(InputError, match="fs_hz"):
        FeatureSpec(-1.0, 2000, 100.0)
    with pytest.raises(InputError, match="signals"):
        spectra(np.zeros((3, 2, 100)), spec)


def test_other_sampling_rate_maps_to_the_same_bins():
    """A 25.6 kHz recording resampled to the model rate gives the 20 kHz spectrum (same bins, amplitude)."""
    spec = FeatureSpec(20000.0, 20000, 1000.0)
    f_lines = (88.182, 176.36, 51.818)
    native = sum(_tone(20000, 20000, f, a) for f, a in zip(f_lines, (1.0, 0.5, 0.3), strict=True))
    other = sum(_tone(25600, 25600, f, a) for f, a in zip(f_lines, (1.0, 0.5, 0.3), strict=True))
    ref = spectra(np.stack([native, native])[None], spec)
    w, src = to_model_windows(Recordings(np.stack([other, other])[None], 25600.0), spec)
    got = spectra(w, spec)
    assert w.shape == (1, 2, 20000) and src.tolist() == [0]
    np.testing.assert_allclose(got, ref, atol=2e-3)


def test_speed_normalisation_moves_a_shaft_line_to_its_nominal_bin():
    spec = FeatureSpec(20000.0, 20000, 1000.0)
    # BPFI at 1500 rpm is 88.182 * 1.25 Hz; after normalising to 1200 rpm it sits at 88.18 Hz
    x = _tone(20000, 40000, 88.182 * 1.25, 1.0)
    w, src = to_model_windows(Recordings(np.stack([x, x])[None], 20000.0), spec, rpm=1500.0, rpm_nominal=1200.0)
    m = spectra(w, spec)
    assert src.tolist() == [0, 0]  # 50 revolutions: 2 s at 1500 rpm = 2.5 s at 1200 rpm, two 1-s windows
    assert spec.freqs_hz[np.argmax(m[0, 0])] == pytest.approx(88.0, abs=1.0)


def test_normalizer_standardises_training_features_and_survives_constant_bins():
    rng = np.random.default_rng(0)
    f = rng.gamma(2.0, 1.0, size=(50, 2, 70)).astype(np.float32)
    f[:, 1, 5] = 3.0  # constant bin
    norm = Normalizer.fit(f)
    z = norm(f)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-5)
    sd = z.std(axis=0)
    sd[1, 5] = 1.0
    np.testing.assert_allclose(sd, 1.0, atol=1e-4)
    assert np.all(z[:, 1, 5] == 0.0)
    with pytest.raises(InputError):
        norm(np.zeros((2, 2, 69)))


def test_normalizer_file_roundtrip(tmp_path):
    norm = Normalizer.fit(np.random.default_rng(1).normal(size=(10, 2, 64)))
    norm.save(tmp_path / "n.npz")
    back = Normalizer.load(tmp_path / "n.npz")
    np.testing.assert_array_equal(back.mean, norm.mean)
    np.testing.assert_array_equal(back.std, norm.std)
