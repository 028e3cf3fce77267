"""FFT magnitude features and their per-bin standardisation (paper section 3.2.1).

Math
----
For a window of ``n`` samples of one channel ``a(t)`` at rate ``f_s`` the feature is the single-sided
amplitude spectrum

    m_k = 2 |sum_t w_t (a_t - mean(a)) e^{-2 pi i k t / n}| / sum_t w_t,      f_k = k f_s / n,

kept for ``1 <= k`` and ``f_k <= f_cutoff``. With the Hann window ``w`` (default) a sinusoid of
amplitude ``A`` at a bin centre gives ``m_k = A``; the rectangular window (``w = 1``) is the paper's
plain FFT. The DC bin is dropped because the channel mean is removed (sensor offsets carry no fault
information), so it would be identically zero.

Bins are defined by the *model's* rate and window: a :class:`FeatureSpec` fixes ``fs_hz`` and
``n_samples`` (so the bin spacing ``df = fs/n``), and every input is first resampled to ``fs_hz``
(:mod:`diagnostics.ingest`) and cut to ``n_samples``. A recording at any other rate therefore maps
onto exactly the same frequency bins.

Cut-off
-------
The default ``f_cutoff = 2000 Hz`` covers the characteristic frequencies at 1200 rpm (FTF 7.4,
BSF 35.9, 2 BSF 71.8, BPFO 51.8, BPFI 88.2 Hz) up to the 22nd BPFI harmonic with its +-f_r
sidebands, and the first contact resonance of the shaft-bearing system (about 0.9 kHz for the
default mass) with its upper flank, where defect impacts put most of their energy: an outer-race
dent at the edge of the load zone raises the 1-2 kHz band tenfold over a healthy bearing while
barely changing the band below 500 Hz (measurements in ``docs/diagnostics.md``).

Standardisation
---------------
``x_k = (m_k - mu_k) / sigma_k`` with the per-channel, per-bin mean and standard deviation of the
*training* features (:class:`Normalizer`); ``sigma_k`` is floored at ``1e-8 * max(sigma)`` so constant
bins map to zero instead of dividing by zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cbm_common import InputError, atomic_output

__all__ = ["DEFAULT_F_CUTOFF_HZ", "FeatureSpec", "Normalizer", "spectra"]

DEFAULT_F_CUTOFF_HZ = 2000.0
WINDOWS = ("hann", "rect")
SCALES = ("linear", "log")
#: Floor added before the logarithm (signal units, m/s^2): far below any noise floor.
LOG_FLOOR = 1e-9


@dataclass(frozen=True)
class FeatureSpec:
    """Which frequency bins form the model input.

    Attributes
    ----------
    fs_hz:
        Sampling rate (Hz) the model works at; inputs are resampled to it.
    n_samples:
        Window length in samples at ``fs_hz``; longer inputs are cut into windows of this length.
    f_cutoff_hz:
        Highest frequency kept (Hz); must lie below the Nyquist frequency ``fs_hz / 2``.
    window:
        ``"hann"`` (default) or ``"rect"`` (the plain FFT).
    scale:
        ``"linear"`` amplitudes (default, the paper) or ``"log"`` (``log(m + LOG_FLOOR)``).
    """

    fs_hz: float
    n_samples: int
    f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ
    window: str = "hann"
    scale: str = "linear"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise InputError("fs_hz", self.fs_hz, "sampling rate must be a positive finite number (Hz)")
        if int(self.n_samples) != self.n_samples or self.n_samples < 16:
            raise InputError("n_samples", self.n_samples, "window must be an integer >= 16 samples")
        object.__setattr__(self, "n_samples", int(self.n_samples))
        if not (math.isfinite(self.f_cutoff_hz) and 0 < self.f_cutoff_hz < self.fs_hz / 2):
            raise InputError(
                "f_cutoff_hz", self.f_cutoff_hz, f"cut-off must lie in (0, fs/2 = {self.fs_hz / 2:g}) Hz"
            )
        if self.window not in WINDOWS:
            raise InputError("window", self.window, f"must be one of {WINDOWS}")
        if self.scale not in SCALES:
            raise InputError("scale", self.scale, f"must be one of {SCALES}")
        if self.n_bins < 64:
            raise InputError(
                "f_cutoff_hz", self.f_cutoff_hz,
                f"keeps only {self.n_bins} bins at df = {self.df_hz:g} Hz; the CNN needs >= 64 (longer window "
                "or higher cut-off)",
            )

    @property
    def df_hz(self) -> float:
        """Bin spacing ``fs / n`` (Hz)."""
        return self.fs_hz / self.n_samples

    @property
    def duration_s(self) -> float:
        """Window length in seconds."""
        return self.n_samples / self.fs_hz

    @property
    def n_bins(self) -> int:
        """Number of bins per channel (``k = 1 .. floor(f_cutoff / df)``)."""
        return int(math.floor(self.f_cutoff_hz / self.df_hz + 1e-9))

    @property
    def freqs_hz(self) -> np.ndarray:
        """``(n_bins,)`` bin frequencies (Hz)."""
        return np.arange(1, self.n_bins + 1) * self.df_hz

    def to_dict(self) -> dict:
        """The ``features`` entry of a model's ``config.json``."""
        return {"fs_hz": self.fs_hz, "n_samples": self.n_samples, "f_cutoff_hz": self.f_cutoff_hz,
                "window": self.window, "scale": self.scale}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureSpec:
        """Inverse of :meth:`to_dict` (``window`` and ``scale`` default to ``hann``/``linear``)."""
        return cls(float(d["fs_hz"]), int(d["n_samples"]), float(d["f_cutoff_hz"]), str(d.get("window", "hann")),
                   str(d.get("scale", "linear")))


def spectra(signals: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    """Amplitude spectra of two-axis signals already at ``spec.fs_hz``.

    Parameters
    ----------
    signals:
        ``(N, 2, T)`` accelerations ``a_x, a_y`` sampled at ``spec.fs_hz``, with ``T == spec.n_samples``
        (cut longer recordings with :func:`diagnostics.ingest.to_model_windows` first).

    Returns
    -------
    ``(N, 2, spec.n_bins)`` float32 amplitudes (units of the signal) at ``spec.freqs_hz``, or their
    natural logarithm (``log(m + LOG_FLOOR)``) with ``spec.scale == "log"``.
    """
    x = np.asarray(signals)
    if x.ndim != 3 or x.shape[1] != 2:
        raise InputError("signals", x.shape, "must have shape (N, 2, T): N recordings of a_x, a_y")
    if x.shape[2] != spec.n_samples:
        raise InputError("signals", x.shape, f"window must have T = {spec.n_samples} samples at {spec.fs_hz:g} Hz")
    if not np.all(np.isfinite(x)):
        raise InputError("signals", "NaN/inf", "signals must be finite")
    x = x.astype(np.float64, copy=False)
    x = x - x.mean(axis=2, keepdims=True)
    w = np.hanning(spec.n_samples) if spec.window == "hann" else np.ones(spec.n_samples)
    mag = np.abs(np.fft.rfft(x * w, axis=2))[:, :, 1 : spec.n_bins + 1] * (2.0 / w.sum())
    if spec.scale == "log":
        mag = np.log(mag + LOG_FLOOR)
    return mag.astype(np.float32)


@dataclass(frozen=True, eq=False)
class Normalizer:
    """Per-channel, per-bin standardisation fitted on training features.

    Attributes
    ----------
    mean, std:
        ``(2, n_bins)`` float32 training mean and (floored) standard deviation.
    """

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        if mean.ndim != 2 or mean.shape != std.shape:
            raise InputError("normalization", (mean.shape, std.shape), "mean and std must both be (2, n_bins)")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise InputError("normalization.std", "non-positive or NaN", "std must be finite and > 0")
        for a in (mean, std):
            a.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    @classmethod
    def fit(cls, features: np.ndarray) -> Normalizer:
        """Fit on ``(N, 2, n_bins)`` training features."""
        f = np.asarray(features, dtype=np.float64)
        mean = f.mean(axis=0)
        std = f.std(axis=0)
        floor = 1e-8 * max(float(std.max()), 1e-30)
        return cls(mean, np.maximum(std, floor))

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Standardise ``(N, 2, n_bins)`` features -> float32 of the same shape."""
        f = np.asarray(features, dtype=np.float32)
        if f.shape[1:] != self.mean.shape:
            raise InputError("features", f.shape, f"expected (N, {self.mean.shape[0]}, {self.mean.shape[1]})")
        return (f - self.mean) / self.std

    def save(self, path: str | Path) -> None:
        """Write ``mean`` and ``std`` atomically to an ``.npz`` file."""
        with atomic_output(path, "normalization") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, mean=self.mean, std=self.std)

    @classmethod
    def load(cls, path: str | Path) -> Normalizer:
        """Read a file written by :meth:`save` (no pickles)."""
        with np.load(path, allow_pickle=False) as z:
            return cls(z["mean"], z["std"])
