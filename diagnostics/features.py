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

Envelope spectrum in shaft orders (``kind="envelope-order"``, opt-in)
--------------------------------------------------------------------
A domain-robust alternative (:func:`envelope_order_spectra`): per window and channel, the band
with the largest spectral kurtosis is chosen by a fast kurtogram (:func:`fast_kurtogram`, Antoni
2007) among the bands that start at or above ``band_min_hz`` (default 2 kHz: below it lie the shaft
harmonics and the bearing's own contact resonance, whose periodic healthy vibration is kurtotic too;
analysts high-pass before envelope analysis for the same reason), the squared envelope of that band
is taken, and its spectrum is read at the shaft orders ``o_k = k * order_step``, ``k = 1 ..
n_bins`` (order = frequency / shaft frequency f_r, with the window's shaft speed). The spectrum is
divided by its median over the orders kept, so that the transfer-path gain, the band's level and
its width (which sets the level of the noise in a squared-envelope spectrum) cancel: a value is the
ratio of a line to the spectrum's noise floor. By default (``background="local"``) each order is
divided by the running median over +-1 shaft order around it, its own background, so a window's
input does not depend on its level or on the slope of its envelope spectrum; ``"median"`` divides by
the median over all orders (models written before the local background). The network then sees
the fault kinematics (BPFO, BPFI, 2 BSF orders and their sidebands) wherever the structure's
resonances put the impact energy.
Values are ``log(ratio + LOG_SES_FLOOR)``.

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
from scipy.ndimage import maximum_filter1d, median_filter
from scipy.signal.windows import tukey

from cbm_common import InputError, atomic_output

__all__ = ["DEFAULT_F_CUTOFF_HZ", "FEATURE_KINDS", "FeatureSpec", "Kurtogram", "Normalizer",
           "envelope_order_spectra", "fast_kurtogram", "features", "spectra", "with_coordinate"]

DEFAULT_F_CUTOFF_HZ = 2000.0
WINDOWS = ("hann", "rect")
SCALES = ("linear", "log")
FEATURE_KINDS = ("fft", "envelope-order")
#: Floor added before the logarithm (signal units, m/s^2): far below any noise floor.
LOG_FLOOR = 1e-9
#: Floor of the normalised squared-envelope spectrum before its logarithm (relative modulation).
LOG_SES_FLOOR = 1e-4
#: Default highest shaft order and order step of the envelope-order features.
DEFAULT_MAX_ORDER = 12.0
DEFAULT_ORDER_STEP = 0.05
#: Default lowest start of a kurtogram band for the envelope-order features (Hz).
DEFAULT_BAND_MIN_HZ = 2000.0
#: What the envelope-order spectrum is divided by, and the half-width (orders) of the local one.
BACKGROUNDS = ("local", "median")
BACKGROUND_ORDERS = 1.0
#: Deepest kurtogram level (2**6 = 64 bands).
KURTOGRAM_LEVELS = 6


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
    kind:
        ``"fft"`` (default, the paper) or ``"envelope-order"`` (module docstring).
    n_channels:
        Channels per window: 2 (a_x, a_y; the paper) or 1 (one accelerometer axis).
    max_order, order_step:
        ``envelope-order`` only: highest shaft order kept and the order spacing (orders).
    band_min_hz:
        ``envelope-order`` only: the kurtogram's bands start at or above this frequency (Hz).
    background:
        ``envelope-order`` only: what each order is divided by, ``"local"`` (default: the running
        median over +-``BACKGROUND_ORDERS`` shaft orders, the line's own background, as an analyst
        reads a peak) or ``"median"`` (the median over all orders kept; models written before the
        local background existed).
    """

    fs_hz: float
    n_samples: int
    f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ
    window: str = "hann"
    scale: str = "linear"
    kind: str = "fft"
    n_channels: int = 2
    max_order: float = DEFAULT_MAX_ORDER
    order_step: float = DEFAULT_ORDER_STEP
    band_min_hz: float = DEFAULT_BAND_MIN_HZ
    background: str = "local"

    def __post_init__(self) -> None:
        if self.background not in BACKGROUNDS:
            raise InputError("background", self.background, f"must be one of {', '.join(BACKGROUNDS)}")
        if self.kind not in FEATURE_KINDS:
            raise InputError("features", self.kind, f"must be one of {', '.join(FEATURE_KINDS)}")
        if self.n_channels not in (1, 2):
            raise InputError("channels", self.n_channels, "must be 1 or 2")
        if self.kind == "envelope-order":
            if not (isinstance(self.band_min_hz, (int, float)) and 0 <= self.band_min_hz < self.fs_hz / 4):
                raise InputError("band_min_hz", self.band_min_hz, f"must lie in [0, fs/4 = {self.fs_hz / 4:g}) Hz")
            for name in ("max_order", "order_step"):
                v = getattr(self, name)
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                    raise InputError(name, v, "must be a positive number of shaft orders")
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
        if self.n_bins < 64 and self.kind == "fft":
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
        """Bins per channel: ``k = 1 .. floor(f_cutoff / df)`` (fft) or ``floor(max_order / order_step)``."""
        if self.kind == "envelope-order":
            return int(math.floor(self.max_order / self.order_step + 1e-9))
        return int(math.floor(self.f_cutoff_hz / self.df_hz + 1e-9))

    @property
    def freqs_hz(self) -> np.ndarray:
        """``(n_bins,)`` bin frequencies (Hz) of the fft features."""
        return np.arange(1, self.n_bins + 1) * self.df_hz

    @property
    def n_inputs(self) -> int:
        """Input channels of the network: the signal channels, plus one order coordinate for
        envelope-order features (:func:`with_coordinate`)."""
        return self.n_channels + (1 if self.kind == "envelope-order" else 0)

    @property
    def orders(self) -> np.ndarray:
        """``(n_bins,)`` shaft orders of the envelope-order features."""
        return np.arange(1, self.n_bins + 1) * self.order_step

    def to_dict(self) -> dict:
        """The ``features`` entry of a model's ``config.json``."""
        d = {"fs_hz": self.fs_hz, "n_samples": self.n_samples, "f_cutoff_hz": self.f_cutoff_hz,
             "window": self.window, "scale": self.scale, "kind": self.kind, "n_channels": self.n_channels}
        if self.kind == "envelope-order":
            d.update(max_order=self.max_order, order_step=self.order_step, band_min_hz=self.band_min_hz,
                     background=self.background)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> FeatureSpec:
        """Inverse of :meth:`to_dict` (missing keys take the defaults of models written before them)."""
        if not isinstance(d, dict):
            raise InputError("features", type(d).__name__, "must be a JSON object")
        try:
            return cls(float(d["fs_hz"]), int(d["n_samples"]), float(d["f_cutoff_hz"]),
                       str(d.get("window", "hann")), str(d.get("scale", "linear")), str(d.get("kind", "fft")),
                       int(d.get("n_channels", 2)), float(d.get("max_order", DEFAULT_MAX_ORDER)),
                       float(d.get("order_step", DEFAULT_ORDER_STEP)),
                       float(d.get("band_min_hz", DEFAULT_BAND_MIN_HZ)),
                       str(d.get("background", "median")))  # a model without the key predates "local"
        except KeyError as exc:
            raise InputError("features", exc.args[0], "missing key in the model's feature spec") from None
        except (TypeError, ValueError):
            raise InputError("features", str(d)[:80], "values must be numbers") from None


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
    x = _check_windows(signals, spec).astype(np.float64, copy=False)
    x = x - x.mean(axis=2, keepdims=True)
    w = np.hanning(spec.n_samples) if spec.window == "hann" else np.ones(spec.n_samples)
    mag = np.abs(np.fft.rfft(x * w, axis=2))[:, :, 1 : spec.n_bins + 1] * (2.0 / w.sum())
    if spec.scale == "log":
        mag = np.log(mag + LOG_FLOOR)
    return mag.astype(np.float32)


def _check_windows(signals: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    x = np.asarray(signals)
    c = spec.n_channels
    if x.ndim != 3 or x.shape[1] != c:
        what = "a_x, a_y" if c == 2 else "one channel"
        raise InputError("signals", x.shape, f"must have shape (N, {c}, T): N recordings of {what} (the model's "
                         "channel layout)")
    if x.shape[2] != spec.n_samples:
        raise InputError("signals", x.shape, f"window must have T = {spec.n_samples} samples at {spec.fs_hz:g} Hz")
    if not np.all(np.isfinite(x)):
        raise InputError("signals", "NaN/inf", "signals must be finite")
    return x


@dataclass(frozen=True)
class Kurtogram:
    """The band a fast kurtogram chose for each signal.

    Attributes
    ----------
    level:
        ``(N,)`` kurtogram level (fractional for the 1/3 levels: 1.6 = 3 bands, 2.6 = 6, ...).
    f_lo_hz, f_hi_hz:
        ``(N,)`` edges of the chosen band (Hz).
    kurtosis:
        ``(N,)`` spectral kurtosis of the band's complex envelope, ``E|c|^4 / E[|c|^2]^2 - 2``
        (0 for Gaussian noise, -1 for a pure tone, large for repetitive impacts).
    """

    level: np.ndarray
    f_lo_hz: np.ndarray
    f_hi_hz: np.ndarray
    kurtosis: np.ndarray


def _band_layout(n_bins: int, min_bins: int, levels: int) -> list[tuple[float, int]]:
    """(level, number of bands) of the 1/3-binary tree (1, 2, 3, 4, 6, 8, 12, ...) that keep >= min_bins."""
    out = [(0.0, 1)]
    for lev in range(1, levels + 1):
        for frac, count in ((lev - 0.4, 3 * 2 ** (lev - 2)), (float(lev), 2 ** lev)):
            if count >= 2 and (lev > 1 or frac == lev) and n_bins // count >= min_bins:
                out.append((frac, count))
    return sorted(set(out), key=lambda t: t[1])


def _band_envelopes(spectrum: np.ndarray, count: int) -> np.ndarray:
    """Complex envelopes ``(N, count, nb)`` of ``count`` equal bands of one-sided spectra ``(N, F)``.

    Each band's bins are tapered by a Tukey window (edges of 1/8 of the band) and inverse
    transformed at their own rate (``nb`` bins -> ``nb`` samples at ``nb * df``), which moves the band
    to baseband without any other filtering.
    """
    n, f = spectrum.shape
    nb = f // count
    bands = spectrum[:, : nb * count].reshape(n, count, nb)

    return np.fft.ifft(bands * tukey(nb, 0.25), axis=-1)


def fast_kurtogram(signals: np.ndarray, fs_hz: float, min_band_hz: float, levels: int = KURTOGRAM_LEVELS,
                   f_start_hz: float = 0.0) -> tuple[Kurtogram, np.ndarray]:
    """Fast kurtogram (Antoni 2007) of ``(N, T)`` real signals; the band of largest spectral kurtosis.

    The bands are those of Antoni's 1/3-binary tree: level ``l`` splits ``[0, fs/2]`` into ``2**l``
    equal bands, and the intermediate level ``l - 0.4`` into ``3 * 2**(l - 2)``. Each band's complex
    envelope comes from the FFT of the whole signal restricted to the band (:func:`_band_envelopes`),
    an exact, O(T log T)-per-level equivalent of the tree's quasi-analytic filters. Bands narrower
    than ``min_band_hz`` (the envelope must resolve the fault orders) or starting below
    ``f_start_hz`` are not considered.

    Returns
    -------
    Kurtogram
        The chosen band of each signal.
    envelopes : (N, nb_max) complex128
        The complex envelope of each signal's chosen band, zero-padded to a common length; its
        sampling rate is ``f_hi - f_lo`` of that signal's band.
    """
    x = np.asarray(signals, dtype=np.float64)
    n, t = x.shape
    spec = np.fft.rfft(x - x.mean(axis=1, keepdims=True), axis=1)[:, 1:]
    df = fs_hz / t
    f = spec.shape[1]
    layout = _band_layout(f, max(8, int(math.ceil(min_band_hz / df))), levels)
    best_k = np.full(n, -np.inf)
    best = np.zeros((n, 3))  # level, f_lo, f_hi
    nb_max = f
    env_out = np.zeros((n, nb_max), dtype=np.complex128)
    for level, count in layout:
        c = _band_envelopes(spec, count)
        p = np.abs(c) ** 2
        k = (p**2).mean(axis=-1) / np.maximum(p.mean(axis=-1) ** 2, 1e-300) - 2.0
        nb = c.shape[-1]
        k[:, (1 + np.arange(count) * nb) * df < f_start_hz - 1e-9] = -np.inf
        if not np.isfinite(k).any():
            continue
        j = np.argmax(k, axis=1)
        kj = k[np.arange(n), j]
        better = kj > best_k
        if better.any():
            best_k[better] = kj[better]
            best[better] = np.column_stack([np.full(better.sum(), level), (1 + j[better] * nb) * df,
                                            (1 + (j[better] + 1) * nb) * df])
            env_out[better] = 0.0
            env_out[better, :nb] = c[better, j[better]]
    if not np.all(np.isfinite(best_k)):
        raise InputError("band_min_hz", f_start_hz, f"leaves no kurtogram band of at least {min_band_hz:g} Hz below "
                         f"{fs_hz / 2:g} Hz")
    kg = Kurtogram(best[:, 0], best[:, 1], best[:, 2], best_k)
    return kg, env_out


def envelope_order_spectra(signals: np.ndarray, spec: FeatureSpec, shaft_hz: np.ndarray | float) -> np.ndarray:
    """Squared-envelope spectra in shaft orders of windows at ``spec.fs_hz`` (module docstring).

    Parameters
    ----------
    signals:
        ``(N, C, T)`` windows, ``C = spec.n_channels``, ``T = spec.n_samples``.
    shaft_hz:
        Shaft frequency f_r of each window (Hz), scalar or ``(N,)``.

    Returns
    -------
    ``(N, C, spec.n_bins)`` float32 ``log(SES(o_k f_r) / median_k SES(o_k f_r) + LOG_SES_FLOOR)``.
    """
    x = _check_windows(signals, spec).astype(np.float64, copy=False)
    n, c, t = x.shape
    fr = np.broadcast_to(np.asarray(shaft_hz, dtype=np.float64), (n,))
    if not np.all(np.isfinite(fr) & (fr > 0)):
        raise InputError("rpm", float(np.min(fr)) * 60.0, "shaft speed must be a positive finite number (rpm)")
    df = spec.fs_hz / t
    top_hz = spec.max_order * float(fr.max())
    if 2.2 * top_hz > spec.fs_hz / 2:
        raise InputError("max_order", spec.max_order, f"order {spec.max_order:g} at {top_hz / spec.max_order * 60:g} "
                         f"rpm needs a sampling rate above {4.4 * top_hz:g} Hz")
    flat = x.reshape(n * c, t)
    kg, env = fast_kurtogram(flat, spec.fs_hz, min_band_hz=2.2 * top_hz, f_start_hz=spec.band_min_hz)
    nb = np.rint((kg.f_hi_hz - kg.f_lo_hz) / df).astype(np.int64)
    out = np.empty((n * c, spec.n_bins))
    orders = spec.orders
    fr_rows = np.repeat(fr, c)
    for i in range(n * c):
        e = np.abs(env[i, : nb[i]]) ** 2
        dc = e.mean()
        ses = np.abs(np.fft.rfft(e - dc)) * (2.0 / len(e)) / max(dc, 1e-300)
        freqs = np.arange(len(ses)) * df  # the envelope keeps the signal's resolution df
        # the largest value within one order step, so a line between two bins is not lost
        width = int(round(spec.order_step * fr_rows[i] / df))
        if width > 1:
            ses = maximum_filter1d(ses, size=width | 1, mode="nearest")
        row = np.interp(orders * fr_rows[i], freqs, ses)
        if spec.background == "local":
            half = max(int(round(BACKGROUND_ORDERS / spec.order_step)), 3)
            out[i] = row / np.maximum(median_filter(row, size=2 * half + 1, mode="nearest"), 1e-300)
        else:
            out[i] = row / max(float(np.median(row)), 1e-300)
    return np.log(out + LOG_SES_FLOOR).reshape(n, c, spec.n_bins).astype(np.float32)


def with_coordinate(x: np.ndarray, spec: FeatureSpec) -> np.ndarray:
    """Standardised features ``(N, C, n_bins)`` -> the network input ``(N, spec.n_inputs, n_bins)``.

    For envelope-order features one channel holding the order coordinate, scaled to [-1, 1], is
    appended (CoordConv, Liu et al. 2018): the network's global average pooling would otherwise
    forget *where* a line sits, and BPFO, BPFI and 2 BSF differ mainly by their order. Identity for
    fft features.
    """
    if spec.n_inputs == x.shape[1]:
        return x
    coord = np.broadcast_to(np.linspace(-1.0, 1.0, x.shape[2], dtype=np.float32), (x.shape[0], 1, x.shape[2]))
    return np.concatenate([x, coord], axis=1)


def features(signals: np.ndarray, spec: FeatureSpec, shaft_hz: np.ndarray | float | None = None) -> np.ndarray:
    """The model input of ``spec.kind``: :func:`spectra` (fft) or :func:`envelope_order_spectra`."""
    if spec.kind == "fft":
        return spectra(signals, spec)
    if shaft_hz is None:
        raise InputError("rpm", None, "envelope-order features need the shaft speed")
    return envelope_order_spectra(signals, spec, shaft_hz)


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
            raise InputError("normalization", (mean.shape, std.shape), "mean and std must both be (channels, n_bins)")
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
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(z["mean"], z["std"])
        except (OSError, ValueError, KeyError, EOFError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError("model", str(path), "not a normalization file (an .npz with mean and std)") from None
