"""Physics-first diagnosis: envelope analysis at the bearing's fault orders, calibrated likelihoods.

No network and no training on faults of the machine itself: the fault frequencies come from the
bearing's geometry and the recording's shaft speed, the healthy statistics from healthy recordings
of the machine (``cbm calibrate`` stores them) and the fault side from the simulator.

Method, per window of one channel (two-channel windows: each channel, the larger indicator)
------------------------------------------------------------------------------------------
1. **Band.** Every band of the fast kurtogram's 1/3-binary tree (Antoni 2007) that starts at or
   above ``band_min_hz`` and is wide enough for the highest line read (``2.2 x`` its frequency) is
   read, and each family keeps the band where its lines stand out most (:func:`candidate_bands`; a
   weak fault under strong noise hardly raises the kurtosis, so the kurtogram's single band, still
   available, often misses it); or one fixed ``band_hz``.
2. **Squared-envelope spectrum (SES).** The band's complex envelope ``c(t)`` (the band's bins of the
   window's FFT, Tukey-tapered, moved to baseband), ``e = |c|^2``, and
   ``SES(f) = 2 |FFT(e - mean e)| / (n mean e)``: the relative modulation depth at ``f``, so the
   gain of the transfer path and the band's level cancel. The frequency axis is divided by the shaft
   frequency ``f_r`` (shaft orders).
3. **Lines of each fault family** (orders from :func:`simulator.kinematics.characteristic_frequencies`):

   ========  ==========================================================================
   ``O``     ``k BPFO``, ``k = 1 .. n_harmonics``
   ``I``     ``k BPFI`` and its shaft sidebands ``k BPFI +- 1``
   ``B``     ``k 2 BSF`` and its cage sidebands ``k 2 BSF +- FTF``
   ========  ==========================================================================

   Each line's level is the largest SES value within ``+-(slip_tolerance x line + 1.5 bins)`` of
   its expected frequency (rolling elements slip; the shaft line and its sidebands' spacing do not),
   divided by the local background, the running median of the SES over ``+-background_orders``. The
   shaft speed is known to ``speed_tolerance`` only, so every family is read at the common speed
   factor ``s`` in ``1 +- speed_tolerance`` (a grid fine enough to move the highest line by less than
   a bin) that maximises its indicator; all of a family's lines move together with ``s``.
4. **Indicator** of a family: ``z = mean over its lines of log(level / background)`` (natural log).
   The bank and the report also keep the largest carrier ratio (``peak_<F>``), the textbook number.

Likelihoods and posterior
-------------------------
* **Null (healthy) side.** On healthy windows of the machine each indicator has a location ``mu_F``
  and scale ``sigma_F`` (median and 1.4826 MAD, the scale floored at :data:`MIN_NULL_SCALE`); a
  window's standardised indicator is ``t_F = (z_F - mu_F) / sigma_F``.
* **Fault side.** Simulated faults on the calibrated machine and simulated healthy windows of the
  same machine, each standardised by the simulated machine's own null: a multinomial logistic
  regression of the label on the vector ``t = (t_O, t_I, t_B)`` (class-balanced, weak ridge) gives
  the log likelihood ratio of each fault against H, ``log p(t | F) / p(t | H) = a_F + w_F . t``.
  All indicators enter every fault's ratio because the families overlap: an inner-race fault's
  sidebands ``BPFI +- k f_r`` fall near BPFO harmonics and raise ``t_O`` too; the regression learns
  how much. Working in null units makes the fault side portable: re-calibrating the null on another
  machine's healthy windows (:meth:`EnvelopeModel.recalibrated`) keeps the weights.
* **Posterior** over the model's labels with uniform priors:
  ``P(F | t) propto exp(a_F + w_F . t)``, ``P(H | t) propto 1``.

``ood_score`` is a nearest-neighbour distance (:class:`diagnostics.ood.KNNTerm`) of the window's
raw band-level spectrum (:func:`diagnostics.ood.band_levels`) from the reference windows (the
healthy recordings and the simulated faults), 1 = the 99th percentile of held-out reference
windows: it says whether the machine is the one the null was measured on.

Why no library for the logistic step: it is a dozen parameters fitted by
:func:`scipy.optimize.minimize` with an analytic gradient in a few lines; scikit-learn would be a
heavy new dependency for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.optimize import minimize
from scipy.signal.windows import tukey

from cbm_common import InputError
from cbm_common.config import Section
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.features import fast_kurtogram
from diagnostics.ood import KNNTerm, band_levels

__all__ = ["FAMILIES", "MIN_NULL_SCALE", "EnvelopeModel", "EnvelopeSettings", "Indicators", "fault_orders",
           "candidate_bands", "fit_envelope", "indicators", "load_envelope"]

#: Fault families read by the method, by diagnostic label.
FAMILIES = ("O", "I", "B")
#: Floor of the null scale sigma_F (natural-log units): keeps t finite on very clean null data.
MIN_NULL_SCALE = 0.01
#: Deepest kurtogram level of the band scan (2**4 = 16 bands of fs/32 at the finest).
SCAN_LEVELS = 4
#: Band selections (``EnvelopeSettings.band_selection``).
BAND_SELECTIONS = ("scan", "kurtogram")
#: Ridge weight of the logistic fault side (per unit of a and b, relative to the balanced sample size).
RIDGE = 1e-4


@dataclass(frozen=True)
class EnvelopeSettings:
    """Settings of the envelope method (module docstring).

    Attributes
    ----------
    band_hz:
        ``None``: the band is selected (``band_selection``); ``(low, high)``: a fixed band (Hz).
    band_selection:
        ``"scan"`` (default): per family, the band of the kurtogram tree where its lines stand out
        most; ``"kurtogram"``: the band of largest spectral kurtosis (:func:`candidate_bands`).
    band_min_hz:
        Kurtogram bands start at or above this frequency (Hz); below lie shaft harmonics and the
        structure's low, periodic responses.
    n_harmonics:
        Harmonics of each fault frequency read.
    speed_tolerance:
        Relative uncertainty of the given shaft speed (0.02: known to +-2 %).
    slip_tolerance:
        Relative slip of the rolling elements (cage, ball pass and spin frequencies).
    background_orders:
        Half-width (shaft orders) of the running median that is each line's background.
    """

    band_hz: tuple[float, float] | None = None
    band_selection: str = "scan"
    band_min_hz: float = 2000.0
    n_harmonics: int = 3
    speed_tolerance: float = 0.02
    slip_tolerance: float = 0.01
    background_orders: float = 1.0

    def __post_init__(self) -> None:
        if self.band_hz is not None:
            lo, hi = (float(v) for v in self.band_hz)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise InputError("band_hz", self.band_hz, "must be (low, high) with 0 <= low < high (Hz)")
            object.__setattr__(self, "band_hz", (lo, hi))
        if self.band_selection not in BAND_SELECTIONS:
            raise InputError("band_selection", self.band_selection, f"must be one of {', '.join(BAND_SELECTIONS)}")
        if not (isinstance(self.n_harmonics, (int, np.integer)) and 1 <= self.n_harmonics <= 10):
            raise InputError("n_harmonics", self.n_harmonics, "must be an integer in 1..10")
        for name, top in (("speed_tolerance", 0.2), ("slip_tolerance", 0.1), ("band_min_hz", math.inf),
                          ("background_orders", 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= top):
                raise InputError(name, v, f"must be a number in [0, {top:g}]")
        if self.background_orders < 0.3:
            raise InputError("background_orders", self.background_orders, "must be at least 0.3 shaft orders")

    def to_dict(self) -> dict:
        d = {"band_selection": self.band_selection, "band_min_hz": self.band_min_hz,
             "n_harmonics": int(self.n_harmonics),
             "speed_tolerance": self.speed_tolerance, "slip_tolerance": self.slip_tolerance,
             "background_orders": self.background_orders}
        if self.band_hz is not None:
            d["band_hz"] = list(self.band_hz)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> EnvelopeSettings:
        band = d.get("band_hz")
        return cls(None if band is None else tuple(band), str(d.get("band_selection", "scan")),
                   float(d.get("band_min_hz", 2000.0)),
                   int(d.get("n_harmonics", 3)), float(d.get("speed_tolerance", 0.02)),
                   float(d.get("slip_tolerance", 0.01)), float(d.get("background_orders", 1.0)))


#: The ``[diagnosis]`` section of a machine configuration (written by ``cbm calibrate``): the method,
#: the rate and window it was fitted at, its labels, the :class:`EnvelopeSettings` fields, the null and
#: fault statistics per fault label and the OOD reference file; values are checked by
#: :meth:`EnvelopeModel.from_dict`.
DIAGNOSIS = Section("diagnosis", ("method", "fs_hz", "n_samples", "classes",
                                  *(f.name for f in fields(EnvelopeSettings)), "null", "fault", "ood"))


def fault_orders(geometry) -> dict[str, float]:
    """Shaft orders of FTF, BPFO, BPFI and BSF of a :class:`simulator.geometry.BearingGeometry`."""
    from simulator.kinematics import characteristic_frequencies

    f = characteristic_frequencies(geometry, 60.0)  # 1 Hz shaft: frequencies are orders
    return {"FTF": f.ftf, "BPFO": f.bpfo, "BPFI": f.bpfi, "BSF": f.bsf}


def family_lines(orders: dict[str, float], n_harmonics: int) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per family: ``(line orders, slipping part, carrier mask)``. A line at ``k o_c + m`` moves by
    ``slip x (k o_c)`` for the inner race (the shaft sidebands ``m = +-1`` do not slip) and by
    ``slip x line`` for the ball (cage and spin both slip)."""
    k = np.arange(1, n_harmonics + 1, dtype=float)
    bpfo, bpfi, bsf2, ftf = orders["BPFO"], orders["BPFI"], 2.0 * orders["BSF"], orders["FTF"]
    carrier3 = np.tile([True, False, False], n_harmonics)
    out = {"O": (k * bpfo, k * bpfo, np.ones(n_harmonics, bool))}
    car = np.repeat(k * bpfi, 3)
    out["I"] = (car + np.tile([0.0, -1.0, 1.0], n_harmonics), car, carrier3)
    o = np.repeat(k * bsf2, 3) + np.tile([0.0, -ftf, ftf], n_harmonics)
    out["B"] = (o, o, carrier3)
    return out


def _ses(c: np.ndarray, n_f: int) -> np.ndarray:
    """Squared-envelope spectra ``(..., n_f)`` (relative modulation) of complex envelopes ``(..., nb)``."""
    e = np.abs(c) ** 2
    m = e.mean(axis=-1, keepdims=True)
    s = np.abs(np.fft.rfft(e - m, axis=-1)) * (2.0 / e.shape[-1]) / np.maximum(m, 1e-300)
    out = np.zeros(s.shape[:-1] + (n_f,))
    k = min(n_f, s.shape[-1])
    out[..., :k] = s[..., :k]
    return out


def candidate_bands(x: np.ndarray, fs_hz: float, settings: EnvelopeSettings, top_hz: float
                    ) -> tuple[list[tuple[float, float]], np.ndarray, float]:
    """The bands read and their squared-envelope spectra: ``(bands [(lo, hi) Hz], ses (N, B, F), df_hz)``.

    ``band_hz``: that band alone. ``band_selection = "scan"`` (default): every band of the 1/3-binary
    tree of the fast kurtogram (levels up to :data:`SCAN_LEVELS`) that starts at or above
    ``band_min_hz`` and is at least ``2.2 x top_hz`` wide; the indicators then take, per family, the
    band where its lines stand out most (the idea of the IESFOgram, Mauricio et al. 2020: select the
    band by the fault lines in its envelope spectrum rather than by kurtosis, which a weak fault
    under strong noise does not raise). ``"kurtogram"``: the one band of largest spectral kurtosis.
    """
    from diagnostics.features import _band_envelopes, _band_layout

    x = np.asarray(x, dtype=np.float64)
    n, t = x.shape
    df = fs_hz / t
    nyq = fs_hz / 2
    need = 2.2 * top_hz
    n_f = int(math.ceil(1.15 * top_hz / df)) + 2
    if settings.band_hz is not None:
        lo, hi = settings.band_hz
        hi = min(hi, nyq)
        if hi - lo < need:
            raise InputError("band_hz", settings.band_hz,
                             f"is narrower (below the Nyquist frequency {nyq:g} Hz) than {need:g} Hz, 2.2 x the "
                             f"highest fault line {top_hz:g} Hz")
        spec = np.fft.rfft(x - x.mean(axis=1, keepdims=True), axis=1)
        lo_b, hi_b = max(int(math.ceil(lo / df)), 1), int(math.floor(hi / df))
        c = np.fft.ifft(spec[:, lo_b:hi_b] * tukey(hi_b - lo_b, 0.25), axis=-1)
        return [(lo_b * df, hi_b * df)], _ses(c, n_f)[:, None], df
    if settings.band_min_hz + need > nyq:
        raise InputError("band_min_hz", settings.band_min_hz,
                         f"leaves no band of {need:g} Hz (2.2 x the highest fault line, {top_hz:g} Hz) below "
                         f"the Nyquist frequency {nyq:g} Hz; lower band_min_hz or the speed, or record faster")
    if settings.band_selection == "kurtogram":
        kg, env = fast_kurtogram(x, fs_hz, min_band_hz=need, f_start_hz=settings.band_min_hz)
        nb = np.rint((kg.f_hi_hz - kg.f_lo_hz) / df).astype(np.int64)
        ses = np.stack([_ses(env[i, : nb[i]], n_f) for i in range(n)])[:, None]
        # one band per window: report it through the first entry (bands differ between windows)
        return [(float(a), float(b)) for a, b in zip(kg.f_lo_hz, kg.f_hi_hz, strict=True)], ses, df
    spec = np.fft.rfft(x - x.mean(axis=1, keepdims=True), axis=1)[:, 1:]
    layout = _band_layout(spec.shape[1], max(8, int(math.ceil(need / df))), SCAN_LEVELS)
    bands, parts = [], []
    for _, count in layout:
        c = _band_envelopes(spec, count)
        nb = c.shape[-1]
        for j in range(count):
            lo = (1 + j * nb) * df
            if lo >= settings.band_min_hz - 1e-9:
                bands.append((lo, (1 + (j + 1) * nb) * df))
                parts.append(_ses(c[:, j], n_f))
    return bands, np.stack(parts, axis=1), df


@dataclass(frozen=True, eq=False)
class Indicators:
    """Indicators of N windows (module docstring, steps 3 and 4).

    Attributes
    ----------
    z:
        ``(N, 3)`` family indicators (mean log line-to-background ratio) for O, I, B.
    peak:
        ``(N, 3)`` largest carrier ratio (line / local median) of each family.
    speed_factor:
        ``(N, 3)`` the speed factor ``s`` each family was read at.
    ratios:
        Per family ``(N, L)`` line-to-background ratios at its lines (:func:`family_lines` order).
    band_hz:
        ``(N, 3, 2)`` band each family was read in.
    """

    z: np.ndarray
    peak: np.ndarray
    speed_factor: np.ndarray
    ratios: dict = field(default_factory=dict)
    band_hz: np.ndarray | None = None


def _window_rows(windows: np.ndarray) -> tuple[np.ndarray, int]:
    x = np.asarray(windows)
    if x.ndim == 2:
        x = x[:, None]
    if x.ndim != 3 or x.shape[1] not in (1, 2):
        raise InputError("windows", x.shape, "must be (N, C, T) with C = 1 or 2 channels")
    if not np.all(np.isfinite(x)):
        raise InputError("windows", "NaN/inf", "signals must be finite")
    return x, x.shape[1]


def _read_lines(ses: np.ndarray, fr: float, df: float, lines: dict, settings: EnvelopeSettings):
    """Best score, ratios and speed factor of each family in one SES row (steps 3 and 4)."""
    half = max(int(round(settings.background_orders * fr / df)), 3)
    bg = np.maximum(median_filter(ses, size=2 * half + 1, mode="nearest"), 1e-12)
    padded = np.append(ses, 0.0)  # reduceat needs every index below the length
    top = max(float(o.max()) for o, _, _ in lines.values()) * fr
    nstep = int(math.ceil(settings.speed_tolerance * top / df))
    grid = 1.0 + np.linspace(-settings.speed_tolerance, settings.speed_tolerance, 2 * nstep + 1)
    out = []
    for fam in FAMILIES:
        o, roll, _ = lines[fam]
        f0 = o[None] * grid[:, None] * fr / df  # (S, L) bins
        tol = settings.slip_tolerance * roll[None] * grid[:, None] * fr / df + 1.5
        lo = np.clip(np.floor(f0 - tol).astype(np.int64), 0, len(ses) - 1)
        hi = np.clip(np.ceil(f0 + tol).astype(np.int64) + 1, lo + 1, len(ses))
        lev = np.maximum.reduceat(padded, np.column_stack([lo.ravel(), hi.ravel()]).ravel())[::2].reshape(lo.shape)
        at = np.clip(np.rint(f0).astype(np.int64), 0, len(ses) - 1)
        ratio = lev / bg[at]
        score = np.mean(np.log(np.maximum(ratio, 1e-12)), axis=1)
        k = int(np.argmax(score))
        out.append((float(score[k]), ratio[k], float(grid[k])))
    return out


def indicators(windows: np.ndarray, fs_hz: float, rpm: np.ndarray | float, geometry,
               settings: EnvelopeSettings | None = None, keep_spectra: bool = False,
               top_rpm: float | None = None):
    """Indicators of ``(N, C, T)`` windows at ``fs_hz`` with shaft speeds ``rpm`` (scalar or ``(N,)``).

    Two channels: per family, the channel with the larger indicator. With ``keep_spectra`` also
    returns ``(ses (N, 3, F), df_hz)``, the SES of the band each family was read in (first channel).
    The bands read are as wide as the highest fault line at the fastest speed needs: of these windows,
    or ``top_rpm`` (rpm) when larger, so that windows read in parts give what they give together.
    """
    settings = settings or EnvelopeSettings()
    x, c = _window_rows(windows)
    n, _, t = x.shape
    r = np.broadcast_to(np.asarray(rpm, dtype=np.float64), (n,))
    if not np.all(np.isfinite(r) & (r > 0)):
        raise InputError("rpm", float(np.min(r)), "shaft speed must be a positive finite number (rpm)")
    lines = family_lines(fault_orders(geometry), settings.n_harmonics)
    fr_rows = np.repeat(r / 60.0, c)
    top_order = max(float(o.max()) for o, _, _ in lines.values()) * (1 + settings.speed_tolerance
                                                                   + settings.slip_tolerance)
    top_hz = (top_order + settings.background_orders) * max(float(fr_rows.max()), (top_rpm or 0.0) / 60.0)
    if float(fr_rows.min()) < 4 * fs_hz / t:
        raise InputError("rpm", float(r.min()), f"the window ({t / fs_hz:g} s, {fs_hz / t:g} Hz bins) is too short "
                         "to resolve the shaft order; use longer windows")
    bands, ses, df = candidate_bands(x.reshape(n * c, t), fs_hz, settings, top_hz)
    per_window_band = settings.band_hz is None and settings.band_selection == "kurtogram"
    m = n * c
    z = np.full((m, 3), -np.inf)
    peak = np.zeros((m, 3))
    sf = np.ones((m, 3))
    band = np.zeros((m, 3, 2))
    best_b = np.zeros((m, 3), np.int64)
    rat = {f: np.zeros((m, len(lines[f][0]))) for f in FAMILIES}
    for i in range(m):
        for b in range(ses.shape[1]):
            for j, (score, ratio, s) in enumerate(_read_lines(ses[i, b], fr_rows[i], df, lines, settings)):
                if score > z[i, j]:
                    z[i, j], sf[i, j], best_b[i, j] = score, s, b
                    rat[FAMILIES[j]][i] = ratio
                    band[i, j] = bands[i] if per_window_band else bands[b]
        for j, fam in enumerate(FAMILIES):
            peak[i, j] = float(rat[fam][i][lines[fam][2]].max())
    z3, pk, sf3, bd = (a.reshape(n, c, *a.shape[1:]) for a in (z, peak, sf, band))
    pick = np.argmax(z3, axis=1)  # (n, 3): the channel of the larger indicator
    rows, cols = np.arange(n)[:, None], np.arange(3)[None]
    out = Indicators(z3[rows, pick, cols], pk[rows, pick, cols], sf3[rows, pick, cols],
                     {f: rat[f].reshape(n, c, -1)[np.arange(n), pick[:, j]] for j, f in enumerate(FAMILIES)},
                     bd[rows, pick, cols])
    if keep_spectra:
        chosen = ses.reshape(n, c, ses.shape[1], -1)[:, 0]
        fam_ses = np.stack([chosen[np.arange(n), best_b.reshape(n, c, 3)[:, 0, j]] for j in range(3)], axis=1)
        return out, (fam_ses, df)
    return out


def _robust(z: np.ndarray) -> tuple[float, float]:
    z = np.asarray(z, dtype=np.float64)
    mu = float(np.median(z))
    sigma = float(1.4826 * np.median(np.abs(z - mu)))
    return mu, max(sigma, MIN_NULL_SCALE)


def _multinomial(t: np.ndarray, y: np.ndarray, n_classes: int) -> np.ndarray:
    """``(n_classes, 1 + D)`` weights (row 0, H, fixed at zero) of the class-balanced, weakly ridged
    multinomial logistic regression of labels ``y`` (0 = H) on standardised indicators ``t (N, D)``."""
    n, d = t.shape
    x = np.column_stack([np.ones(n), t])
    counts = np.bincount(y, minlength=n_classes).astype(float)
    if np.any(counts == 0):
        raise InputError("sim_fault_labels", counts.tolist(), "needs simulated windows of every label")
    w = (1.0 / counts)[y] / n_classes
    onehot = np.eye(n_classes)[y]

    def loss(flat):
        b = np.vstack([np.zeros(1 + d), flat.reshape(n_classes - 1, 1 + d)])
        u = x @ b.T
        u -= u.max(axis=1, keepdims=True)
        lp = u - np.log(np.exp(u).sum(axis=1, keepdims=True))
        p = np.exp(lp)
        val = -float(np.sum(w * np.sum(onehot * lp, axis=1))) + RIDGE * float(flat @ flat)
        g = ((w[:, None] * (p - onehot)).T @ x)[1:].ravel() + 2 * RIDGE * flat
        return val, g

    res = minimize(loss, np.zeros((n_classes - 1) * (1 + d)), jac=True, method="L-BFGS-B")
    return np.vstack([np.zeros(1 + d), res.x.reshape(n_classes - 1, 1 + d)])


@dataclass(frozen=True, eq=False)
class EnvelopeModel:
    """A calibrated envelope diagnosis (module docstring).

    Attributes
    ----------
    geometry:
        The bearing (:class:`simulator.geometry.BearingGeometry`).
    fs_hz, n_samples:
        Rate (Hz) and window length (samples) the windows are analysed at.
    classes:
        Diagnostic labels, ``H`` first, then any of O, I, B.
    settings:
        :class:`EnvelopeSettings`.
    null:
        Per family label: ``(mu, sigma)`` of the healthy indicator.
    fault:
        Per fault label: ``[a, w_1 .. w_D]``, its log-odds against H, ``a + w . t``, on the
        standardised indicators ``t`` of the model's fault labels (in their order).
    ood:
        :class:`diagnostics.ood.KNNTerm` on band levels, or ``None``.
    """

    geometry: object
    fs_hz: float
    n_samples: int
    classes: tuple[str, ...]
    settings: EnvelopeSettings
    null: dict
    fault: dict
    ood: KNNTerm | None = None

    def __post_init__(self) -> None:
        if not self.classes or self.classes[0] != "H" or any(c not in FAMILIES for c in self.classes[1:]):
            raise InputError("classes", list(self.classes), "must be H followed by any of O, I, B")
        d = len(self.classes) - 1
        for c in self.classes[1:]:
            if c not in self.null or c not in self.fault:
                raise InputError("classes", c, "has no null or fault statistics")
            mu, sigma = self.null[c]
            if not (math.isfinite(mu) and math.isfinite(sigma) and sigma > 0):
                raise InputError(f"null.{c}", (mu, sigma), "needs a finite location and a scale > 0")
            wts = self.fault[c]
            if len(wts) != 1 + d or not all(math.isfinite(v) for v in wts):
                raise InputError(f"fault.{c}", list(wts), f"needs {1 + d} finite weights (intercept and one per "
                                 "fault label)")

    @property
    def duration_s(self) -> float:
        """Window length (s)."""
        return self.n_samples / self.fs_hz

    def spec(self, n_channels: int = 1):
        """The :class:`~diagnostics.features.FeatureSpec` that cuts windows for this model (rate and
        length; the envelope method reads any channel count, and never resamples up)."""
        from diagnostics.features import FeatureSpec

        return FeatureSpec(self.fs_hz, self.n_samples, min(2000.0, 0.4 * self.fs_hz), kind="envelope-order",
                           n_channels=n_channels, band_min_hz=0.0)

    def save_ood(self, path) -> None:
        """Write the OOD reference atomically to an ``.npz`` (no pickles)."""
        from cbm_common import atomic_output

        t = self.ood
        with atomic_output(path, "out") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, reference=t.reference, mean=t.mean, std=t.std, scale=np.float64(t.scale))

    @staticmethod
    def load_ood(path) -> KNNTerm:
        """Read a file written by :meth:`save_ood`."""
        if not Path(path).is_file():
            raise InputError("diagnosis.ood", Path(path).name, "file not found beside the config (cbm calibrate "
                             "writes it next to machine.toml: copy both)")
        try:
            with np.load(path, allow_pickle=False) as z:
                return KNNTerm(z["reference"], z["mean"], z["std"], False, float(z["scale"]))
        except InputError:
            raise
        except (OSError, ValueError, KeyError, EOFError, TypeError):
            raise InputError("diagnosis.ood", str(path),
                             "not an envelope OOD file (written by cbm calibrate)") from None

    def standardized(self, ind: Indicators) -> np.ndarray:
        """``(N, len(classes) - 1)`` null-standardised indicators t of the model's fault labels."""
        cols = [FAMILIES.index(c) for c in self.classes[1:]]
        mu = np.array([self.null[c][0] for c in self.classes[1:]])
        sigma = np.array([self.null[c][1] for c in self.classes[1:]])
        return (ind.z[:, cols] - mu) / sigma

    def posterior(self, ind: Indicators) -> np.ndarray:
        """``(N, len(classes))`` posterior (uniform priors)."""
        t = self.standardized(ind)
        w = np.array([self.fault[c] for c in self.classes[1:]])
        logit = np.concatenate([np.zeros((len(t), 1)), w[:, 0] + t @ w[:, 1:].T], axis=1)
        logit -= logit.max(axis=1, keepdims=True)
        p = np.exp(logit)
        return p / p.sum(axis=1, keepdims=True)

    def indicators(self, windows: np.ndarray, rpm, keep_spectra: bool = False, top_rpm: float | None = None):
        """:func:`indicators` of windows at the model rate."""
        return indicators(windows, self.fs_hz, rpm, self.geometry, self.settings, keep_spectra, top_rpm)

    def ood_score(self, windows: np.ndarray) -> np.ndarray | None:
        """``(N,)`` calibrated band-level distance, or ``None`` without OOD statistics."""
        if self.ood is None:
            return None
        return self.ood.score(band_levels(windows, self.fs_hz))

    def recalibrated(self, healthy_windows: np.ndarray, rpm, ood: bool = True) -> EnvelopeModel:
        """The same fault side with the null (and, with ``ood``, the OOD reference) measured on other
        healthy windows (another machine's)."""
        ind = self.indicators(healthy_windows, rpm)
        null = {c: _robust(ind.z[:, FAMILIES.index(c)]) for c in self.classes[1:]}
        term = self.ood
        if ood:
            levels = band_levels(healthy_windows, self.fs_hz)
            term = KNNTerm.fit(levels, -1 - np.arange(len(levels)), np.zeros((0,) + levels.shape[1:]), True, False)
        return replace(self, null=null, ood=term)

    # ------------------------------------------------------------------ storage (a TOML table + npz)
    def to_dict(self) -> dict:
        """The ``[diagnosis]`` table of a machine configuration (``cbm calibrate``)."""
        return {"method": "envelope", "fs_hz": float(self.fs_hz), "n_samples": int(self.n_samples),
                "classes": list(self.classes), **self.settings.to_dict(),
                "null": {c: list(map(float, self.null[c])) for c in self.classes[1:]},
                "fault": {c: list(map(float, self.fault[c])) for c in self.classes[1:]}}

    @classmethod
    def from_dict(cls, d: dict, geometry, ood: KNNTerm | None = None) -> EnvelopeModel:
        """Inverse of :meth:`to_dict` (``d`` is the ``[diagnosis]`` table)."""
        if not isinstance(d, dict) or d.get("method") != "envelope":
            raise InputError("diagnosis", d if not isinstance(d, dict) else d.get("method"),
                             "not an envelope-method table (run cbm calibrate)")
        try:
            return cls(geometry, float(d["fs_hz"]), int(d["n_samples"]), tuple(str(c) for c in d["classes"]),
                       EnvelopeSettings.from_dict(d), {c: tuple(map(float, v)) for c, v in d["null"].items()},
                       {c: tuple(map(float, v)) for c, v in d["fault"].items()}, ood)
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("diagnosis", str(exc)[:80], "incomplete or malformed envelope table") from None


def fit_envelope(healthy: np.ndarray, healthy_rpm, fs_hz: float, geometry, *, sim_healthy: np.ndarray,
                 sim_healthy_rpm, sim_faults: np.ndarray, sim_fault_labels, sim_fault_rpm,
                 classes: tuple[str, ...] = DIAGNOSTIC_LABELS, settings: EnvelopeSettings | None = None,
                 sim_fault_groups: np.ndarray | None = None) -> EnvelopeModel:
    """Fit the envelope method (module docstring).

    Parameters
    ----------
    healthy, healthy_rpm:
        ``(N, C, T)`` healthy windows of the machine at ``fs_hz`` and their shaft speeds (rpm): the null.
    sim_healthy, sim_faults:
        Simulated windows of the calibrated machine at ``fs_hz``: healthy twins and faults (labels
        O, I, B in ``sim_fault_labels``), with their speeds.
    sim_fault_groups:
        Defect id of each simulated fault window (OOD calibration leaves a defect out).
    """
    settings = settings or EnvelopeSettings()
    classes = tuple(classes)
    healthy = np.asarray(healthy)
    ind_h = indicators(healthy, fs_hz, healthy_rpm, geometry, settings)
    ind_sh = indicators(sim_healthy, fs_hz, sim_healthy_rpm, geometry, settings)
    ind_sf = indicators(sim_faults, fs_hz, sim_fault_rpm, geometry, settings)
    labels = np.asarray(sim_fault_labels).astype(str)
    cols = [FAMILIES.index(c) for c in classes[1:]]
    null = {c: _robust(ind_h.z[:, j]) for c, j in zip(classes[1:], cols, strict=True)}
    sim_null = [_robust(ind_sh.z[:, j]) for j in cols]
    mu_s = np.array([m for m, _ in sim_null])
    sg_s = np.array([s for _, s in sim_null])
    keep = np.isin(labels, classes[1:])
    t = (np.concatenate([ind_sh.z[:, cols], ind_sf.z[keep][:, cols]]) - mu_s) / sg_s
    y = np.concatenate([np.zeros(len(ind_sh.z), np.int64), [classes.index(v) for v in labels[keep]]]).astype(np.int64)
    wts = _multinomial(t, y, len(classes))
    fault = {c: tuple(float(v) for v in wts[i + 1]) for i, c in enumerate(classes[1:])}
    lev_h = band_levels(healthy, fs_hz)
    lev_f = band_levels(sim_faults, fs_hz)
    groups = np.concatenate([-1 - np.arange(len(lev_h)),
                             np.asarray(sim_fault_groups if sim_fault_groups is not None else np.arange(len(lev_f)),
                                        dtype=np.int64) + 1])
    # a healthy window leaves itself out, a simulated fault its whole defect
    ood = KNNTerm.fit(np.concatenate([lev_h, lev_f]), groups, np.zeros((0,) + lev_h.shape[1:]), True, False)
    return EnvelopeModel(geometry, float(fs_hz), int(healthy.shape[-1]), classes, settings, null, fault, ood)


def load_envelope(path) -> EnvelopeModel:
    """The envelope model of a machine configuration written by ``cbm calibrate`` (a file name, or the
    :class:`~cbm_common.config.ConfigDocument` a command has read): its ``[diagnosis]`` table,
    ``[bearing]`` geometry and the OOD file the table names (relative to the TOML)."""
    from cbm_common.config import read_config
    from simulator.geometry import BEARING, BearingGeometry

    doc = read_config(path)
    if DIAGNOSIS.name not in doc:
        raise InputError("config", str(doc.path), "has no [diagnosis] table: run cbm calibrate with the bearing's "
                         "geometry (--config) to write one")
    table = doc.table(DIAGNOSIS)
    geometry = BearingGeometry.from_dict(doc.table(BEARING))
    ood = None
    if table.get("ood"):
        if not isinstance(table["ood"], str):
            raise InputError("diagnosis.ood", table["ood"], "must be a file name")
        ood = EnvelopeModel.load_ood((doc.base_dir or Path.cwd()) / table["ood"])
    return EnvelopeModel.from_dict(table, geometry, ood)
