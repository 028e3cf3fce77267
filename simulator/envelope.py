"""Envelope analysis: band-pass around the contact resonance, squared envelope, its spectrum.

The standard bearing diagnostic (Randall & Antoni, 2011): impacts from a localised defect excite
the shaft–bearing resonance (here about 0.5–1 kHz); band-passing around it and demodulating with the
Hilbert transform recovers the impact rate (BPFO, BPFI, 2·BSF) and its modulation (f_r, FTF) as
lines of the squared-envelope spectrum. Implemented with :func:`scipy.signal.butter` (zero-phase
second-order sections) and :func:`scipy.signal.hilbert`.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, hilbert, sosfiltfilt

from cbm_common import InputError

__all__ = ["envelope_spectrum", "line_level", "squared_envelope"]


def squared_envelope(
    x: np.ndarray, fs_hz: float, band_hz: tuple[float, float] = (300.0, 3000.0), order: int = 4
) -> np.ndarray:
    """Squared envelope |hilbert(bandpass(x))|² of ``x`` (..., T), same shape; see :func:`envelope_spectrum`."""
    lo, hi = band_hz
    if not (0 < lo < hi < fs_hz / 2):
        raise InputError("band_hz", band_hz, f"must satisfy 0 < low < high < fs/2 = {fs_hz / 2:g}")
    sos = butter(order, [lo, hi], btype="bandpass", fs=fs_hz, output="sos")
    y = sosfiltfilt(sos, np.asarray(x, dtype=float), axis=-1)
    return np.abs(hilbert(y, axis=-1)) ** 2


def envelope_spectrum(
    x: np.ndarray, fs_hz: float, band_hz: tuple[float, float] = (300.0, 3000.0), order: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of the squared envelope of ``x`` after band-pass filtering.

    Parameters
    ----------
    x : (..., T) array
        Signal(s) in any unit; the last axis is time.
    fs_hz : float
        Sampling rate (Hz).
    band_hz : (low, high)
        Pass band of the Butterworth filter (Hz), around the contact resonance.
    order : int
        Butterworth order (applied forward and backward).

    Returns
    -------
    freqs : (T // 2 + 1,) array
        Frequencies (Hz).
    spectrum : (..., T // 2 + 1) array
        |FFT| of the mean-removed, Hann-windowed squared envelope, scaled by 2 / sum(window).
    """
    env = squared_envelope(x, fs_hz, band_hz, order)
    env = env - env.mean(axis=-1, keepdims=True)
    w = np.hanning(env.shape[-1])
    spec = np.abs(np.fft.rfft(env * w, axis=-1)) * 2.0 / w.sum()
    return np.fft.rfftfreq(env.shape[-1], 1.0 / fs_hz), spec


def line_level(freqs: np.ndarray, spectrum: np.ndarray, f_hz: float, tol_hz: float = 1.5) -> float:
    """Largest spectrum value within ``tol_hz`` of ``f_hz`` (a line's amplitude despite leakage)."""
    sel = np.abs(freqs - f_hz) <= tol_hz
    return float(np.max(spectrum[..., sel]))
