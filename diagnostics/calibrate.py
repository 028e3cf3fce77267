"""Fit the simulator's machine model to healthy recordings (``cbm calibrate``).

Most sites record a healthy machine long before they see a fault. Those recordings fix what the
simulator cannot know: the noise floor, the shape of the spectrum and the structural resonances
through which fault impacts will reach the sensor. :func:`calibrate` fits the opt-in
``[transfer]`` and ``[background]`` tables of :mod:`simulator.machine` (and the rate and speed of
``[operation]``) so that a simulated healthy bearing has the recorded spectrum:

1. **Spectrum.** The Welch power spectral density S(f) of every channel of every recording (Hann
   segments of about 20 Hz resolution, 50 % overlap), averaged (m²/s⁴/Hz), and its running median
   over ``SMOOTH_HZ`` (which removes the shaft harmonics and other lines).
2. **Floor.** The model is S(f) = S_e |T(f)|² with |T| = d = 1 away from the resonances, so the
   floor S_e is a low quantile (``FLOOR_QUANTILE``) of the smoothed PSD above ``MIN_RESONANCE_HZ``;
   it gives the broadband level ``broadband_m_s2 = sqrt(S_e fs / 2)`` (white noise of standard
   deviation sigma has the one-sided density 2 sigma² / fs). The sensor noise of ``[operation]`` is set
   to 0: the two are not separable from healthy data, and all of the floor goes through the path.
3. **Resonances.** Peaks of the smoothed PSD above ``MIN_RESONANCE_HZ`` that rise at least
   ``MIN_PEAK_RATIO`` over the floor and over their own flanks (log-power prominence; at most
   ``MAX_RESONANCES``, strongest first). With the
   resonator of :mod:`simulator.machine`, S(f_r) = S_e (1 + g)², so ``gain = sqrt(S(f_r)/S_e) - 1``;
   the excess S - S_e falls to half its peak at f_r (1 +- zeta) (the resonator's -3 dB points), so
   the half-excess width B gives ``damping = B / (2 f_r)``.
4. **Shaft harmonics** (when the speed is known): the amplitude of the lines at k f_r, k = 1..5, of a
   Hann-windowed amplitude spectrum of each recording, above the local floor (median over recordings).
5. **Level spread.** The standard deviation of the log RMS across recordings (0 for one recording).

What healthy data cannot tell is how strongly the bearing's impacts excite each resonance compared
with the broadband excitation; the fit assumes the same gain for both (the structure filters
whatever drives it). The result is the simulator configuration of that machine (:func:`write_machine`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import find_peaks, welch

from cbm_common import InputError
from cbm_common.config import write_config
from cbm_common.labels import DIAGNOSTIC_LABELS, FAULT_LABELS
from diagnostics.ingest import Recordings, shaft_speed_rpm

__all__ = ["FLOOR_QUANTILE", "MAX_RESONANCES", "MIN_PEAK_RATIO", "MIN_RESONANCE_HZ", "SMOOTH_HZ", "Calibration",
           "calibrate", "calibrate_envelope", "check_rpm", "lowest_rate", "write_machine"]

#: Resonances are searched above this frequency (Hz): below it lies the bearing's own contact resonance.
MIN_RESONANCE_HZ = 1500.0
#: A resonance must rise this many times (power) over the floor.
MIN_PEAK_RATIO = 4.0
#: At most this many resonances are kept.
MAX_RESONANCES = 3
#: Width (Hz) of the running median that smooths the PSD.
SMOOTH_HZ = 200.0
#: Quantile of the smoothed PSD taken as the floor.
FLOOR_QUANTILE = 0.2


@dataclass(frozen=True)
class Calibration:
    """The fitted machine model and the spectrum it came from.

    Attributes
    ----------
    fs_hz:
        Sampling rate of the recordings (Hz).
    rpm:
        Median shaft speed (rpm), or ``None`` when the recordings do not say.
    floor_psd:
        Floor S_e of the PSD (m²/s⁴/Hz).
    resonances:
        ``(frequency_hz, damping, gain)`` per fitted resonance, strongest first.
    broadband_m_s2, shaft_harmonics_m_s2, level_spread:
        The ``[background]`` values.
    freqs_hz, psd:
        The averaged Welch PSD (m²/s⁴/Hz) at ``freqs_hz``.
    rms_m_s2:
        RMS of each recording (m/s²).
    """

    fs_hz: float
    rpm: float | None
    floor_psd: float
    resonances: tuple[tuple[float, float, float], ...]
    broadband_m_s2: float
    shaft_harmonics_m_s2: tuple[float, ...]
    level_spread: float
    freqs_hz: np.ndarray
    psd: np.ndarray
    rms_m_s2: np.ndarray

    def sections(self) -> dict:
        """The ``[operation]``, ``[transfer]`` and ``[background]`` tables of the machine."""
        op = {"fs_hz": float(self.fs_hz), "noise_std_m_s2": 0.0}
        if self.rpm is not None:
            op["speed_rpm"] = float(self.rpm)
        return {
            "operation": op,
            "transfer": {"direct_gain": 1.0, "resonances": [list(map(float, r)) for r in self.resonances]},
            "background": {"broadband_m_s2": float(self.broadband_m_s2),
                           "shaft_harmonics_m_s2": [float(v) for v in self.shaft_harmonics_m_s2],
                           "level_spread": float(self.level_spread)},
        }


def _running_median(y: np.ndarray, width: int) -> np.ndarray:

    return median_filter(y, size=max(1, width) | 1, mode="nearest")


def _resonances(f: np.ndarray, smooth: np.ndarray, floor: float) -> list[tuple[float, float, float]]:

    df = f[1] - f[0]
    ok = f >= MIN_RESONANCE_HZ
    # in log power, a resonance stands out of its own flanks by MIN_PEAK_RATIO (a bump on a flank does not)
    logp = np.log(np.where(ok, smooth, floor))
    idx, props = find_peaks(logp, height=math.log(MIN_PEAK_RATIO * floor), prominence=math.log(MIN_PEAK_RATIO),
                            distance=max(1, int(SMOOTH_HZ / df)))
    out = []
    for i in idx[np.argsort(-props["peak_heights"])][:MAX_RESONANCES]:
        excess = smooth - floor
        half = 0.5 * excess[i]
        lo = i
        while lo > 0 and excess[lo] > half:
            lo -= 1
        hi = i
        while hi < len(f) - 1 and excess[hi] > half:
            hi += 1
        width = max((hi - lo) * df, 2 * df)
        fr = float(f[i])
        out.append((fr, float(min(max(width / (2 * fr), 1e-3), 0.5)), float(math.sqrt(smooth[i] / floor) - 1.0)))
    return out


def _harmonics(recs: Sequence[Recordings], rpm: np.ndarray, n_harm: int = 5) -> tuple[float, ...]:
    amps = []
    for rec, r in zip(recs, rpm, strict=True):
        x = rec.signals.astype(np.float64)
        t = x.shape[-1]
        w = np.hanning(t)
        mag = np.abs(np.fft.rfft((x - x.mean(axis=-1, keepdims=True)) * w, axis=-1)) * (2.0 / w.sum())
        mag = mag.mean(axis=(0, 1))
        df = rec.fs_hz / t
        row = []
        for k in range(1, n_harm + 1):
            j = int(round(k * r / 60.0 / df))
            if j + 20 >= len(mag):
                row.append(0.0)
                continue
            peak = mag[max(j - 2, 1): j + 3].max()
            local = np.median(mag[max(j - 20, 1): j + 21])
            row.append(float(math.sqrt(max(peak**2 - (3 * local) ** 2, 0.0))))
        amps.append(row)
    return tuple(float(v) for v in np.median(np.asarray(amps), axis=0))


def lowest_rate(recordings: Sequence[Recordings]) -> list[Recordings]:
    """The recordings at the lowest of their rates: faster ones are resampled down (anti-aliased),
    none up, so the machine model describes the band every recording has."""
    from dataclasses import replace

    from diagnostics.ingest import resample

    recs = list(recordings)
    if not recs:
        raise InputError("healthy", [], "needs at least one healthy recording")
    fs = min(r.fs_hz for r in recs)
    return [r if math.isclose(r.fs_hz, fs, rel_tol=1e-9) else
            replace(r, signals=resample(r.signals, r.fs_hz, fs), fs_hz=fs) for r in recs]


def check_rpm(rpm: float, fs_hz: float, field: str = "rpm", geometry=None) -> float:
    """A shaft speed (rpm) that ``cbm simulate`` will accept in the machine file at rate ``fs_hz`` (Hz):
    finite, > 0 and below the simulator's aliasing limit (:func:`simulator.signal.check_speed`, with
    ``geometry`` or the default bearing). Raises :class:`InputError` naming ``field``; returns the speed."""
    from simulator.config import Operation
    from simulator.geometry import BearingGeometry
    from simulator.signal import check_speed

    if isinstance(rpm, bool) or not isinstance(rpm, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(rpm) and rpm > 0):
        raise InputError(field, rpm, "shaft speed must be a positive finite number (rpm)")
    check_speed(float(rpm), geometry or BearingGeometry(), Operation(fs_hz=float(fs_hz)), field)
    return float(rpm)


def calibrate(recordings: Sequence[Recordings], rpm: float | None = None, geometry=None) -> Calibration:
    """Fit the machine model to healthy recordings (see the module docstring).

    Parameters
    ----------
    recordings:
        Healthy recordings (m/s², 1 or 2 channels); those above the lowest rate are resampled down
        to it (:func:`lowest_rate`).
    rpm:
        Shaft speed (rpm) of every recording; default: their ``speed_rpm``/``rpm`` metadata if any.
        Checked by :func:`check_rpm` (the machine file must be one that ``cbm simulate`` reads).
    geometry:
        The bearing (:class:`simulator.BearingGeometry`) whose ball-pass rate bounds the speed
        (default: the simulator's bearing).
    """

    recs = lowest_rate(recordings)
    fs = recs[0].fs_hz
    if rpm is not None:
        check_rpm(rpm, fs, "rpm", geometry)
    for r in recs:
        if r.labels is not None and np.any(r.labels != 0):
            raise InputError("healthy", r.source, "holds recordings not labelled H (calibrate on healthy data)")
    nper = int(2 ** math.ceil(math.log2(fs / 20.0)))
    psds, rms, speeds = [], [], []
    for r in recs:
        x = r.signals.astype(np.float64)
        if x.shape[-1] < nper:
            raise InputError("healthy", r.source, f"recordings must be at least {nper / fs:.3g} s long")
        f, p = welch(x, fs=fs, nperseg=nper, axis=-1)
        psds.append(p.reshape(-1, p.shape[-1]))
        level = np.sqrt(np.mean((x - x.mean(axis=-1, keepdims=True)) ** 2, axis=(1, 2)))
        if not np.all(level > 0):  # a flat recording (a dead sensor): no level to spread, log(0) below
            raise InputError("healthy", r.source, f"recording {int(np.argmin(level > 0))} is flat (RMS 0): a dead "
                             "or disconnected sensor has no vibration to calibrate on")
        rms.extend(level.tolist())
        s = shaft_speed_rpm(r) if rpm is None else np.full(r.n, float(rpm))
        speeds.append(None if s is None else check_rpm(float(np.median(s)), fs, f"{r.source} speed", geometry))
    psd = np.concatenate(psds).mean(axis=0)
    df = f[1] - f[0]
    smooth = _running_median(psd, int(SMOOTH_HZ / df))
    high = f >= MIN_RESONANCE_HZ
    if not high.any():
        raise InputError("healthy", recs[0].source, f"rate {fs:g} Hz leaves no band above {MIN_RESONANCE_HZ:g} Hz")
    floor = float(np.quantile(smooth[high & (f < 0.45 * fs)] if (high & (f < 0.45 * fs)).any() else smooth[high],
                              FLOOR_QUANTILE))
    if not floor > 0:
        raise InputError("healthy", recs[0].source, "the recordings have no broadband floor (all zero?)")
    res = _resonances(f, smooth, floor)
    rpm_all = None if any(s is None for s in speeds) else np.asarray(speeds)
    harmonics = _harmonics(recs, rpm_all) if rpm_all is not None else ()
    rms_arr = np.asarray(rms)
    spread = float(min(np.std(np.log(rms_arr)), 1.0)) if len(rms_arr) > 1 else 0.0
    return Calibration(float(fs), None if rpm_all is None else float(np.median(rpm_all)), floor, tuple(res),
                       float(math.sqrt(floor * fs / 2.0)), harmonics, spread, f, psd, rms_arr)


def write_machine(cal: Calibration, path: str | Path, sources: Sequence[str] = (), diagnosis=None,
                  geometry=None) -> Path:
    """Write the machine as a simulator config TOML (``[operation]``, ``[transfer]``, ``[background]``).

    With an :class:`~diagnostics.envelope.EnvelopeModel` ``diagnosis`` also its ``[diagnosis]`` table
    and the bearing's ``[bearing]`` (``geometry``), and the OOD reference beside the TOML
    (``<stem>_envelope_ood.npz``, named in the table); both files appear together or not at all.
    """

    lines = ["cbm calibrate: simulator configuration fitted to healthy recordings",
             f"{len(cal.rms_m_s2)} recording(s) at {cal.fs_hz:g} Hz, median RMS {np.median(cal.rms_m_s2):.4g} m/s^2,"
             f" floor {cal.floor_psd:.4g} m^2/s^4/Hz"]
    if sources:
        lines.append("from: " + ", ".join(map(str, sources))[:400])
    tables = cal.sections()
    ood_path = None
    if diagnosis is not None:
        if geometry is not None:
            tables = {"bearing": geometry.to_dict(), **tables}
        table = diagnosis.to_dict()
        if diagnosis.ood is not None:
            ood_path = Path(path).with_name(Path(path).stem + "_envelope_ood.npz")
            table["ood"] = ood_path.name
        tables["diagnosis"] = table
    comments = {"transfer.resonances": "[frequency_hz, damping, gain] per resonance; see docs/simulator.md"}
    if diagnosis is not None:
        comments["diagnosis"] = ("the envelope method's null and fault statistics (cbm diagnose --method envelope; "
                                 "docs/diagnostics.md)")
    if ood_path is not None:
        diagnosis.save_ood(ood_path)
    try:
        return write_config(path, tables, "\n".join(lines), field="--out", comments=comments)
    except BaseException:
        if ood_path is not None:
            ood_path.unlink(missing_ok=True)
        raise


#: Defaults of the envelope method's fault side (simulated on the calibrated machine).
FAULT_SEVERITY = (1.1, 3.0)
FAULT_POSITIONS_DEG = (-135.0, -45.0)


def calibrate_envelope(recordings: Sequence[Recordings], cal: Calibration, geometry, *, operation=None,
                       window_s: float = 1.0, classes: Sequence[str] = DIAGNOSTIC_LABELS, n_faults: int = 30,
                       severity_range: tuple[float, float] = FAULT_SEVERITY, seed: int = 0, settings=None,
                       rpm: Sequence[float] | None = None, progress: bool = False, profile: str = "rectangular"):
    """Fit the envelope method (:mod:`diagnostics.envelope`) for the machine of ``cal``.

    The null comes from windows of ``window_s`` of the healthy ``recordings`` (at the lowest rate);
    the fault side from ``n_faults`` simulated faults per fault label on the calibrated machine
    (``cal``'s transfer path and background, this ``geometry``, the recordings' speed), at
    severities drawn in ``severity_range`` (:mod:`simulator.severity`), dents within
    ``FAULT_POSITIONS_DEG`` of the load (an outer-race dent outside the load zone makes no
    vibration to diagnose), against as many simulated healthy twins of the same machine.

    ``rpm``: the speed of each recording (default: their metadata, else ``cal.rpm``). ``profile``:
    the simulated dents' profile, rectangular by default (a spall's edges are sharp, so its impacts
    reach the structural resonances that a smooth cosine dent hardly excites).
    """
    from diagnostics.envelope import fit_envelope
    from diagnostics.features import FeatureSpec
    from diagnostics.ingest import model_windows
    from simulator.config import Operation
    from simulator.dataset import simulate
    from simulator.machine import Background, TransferPath

    if cal.rpm is None and rpm is None:
        raise InputError("rpm", None, "the envelope method needs the shaft speed of the healthy recordings")
    classes = tuple(classes)
    recs = lowest_rate(recordings)
    fs = recs[0].fs_hz
    n = int(round(window_s * fs))
    xs, speeds = [], []
    for i, r in enumerate(recs):
        spec = FeatureSpec(fs, n, min(2000.0, 0.4 * fs), kind="envelope-order", n_channels=r.n_channels,
                           band_min_hz=0.0)
        sp = rpm[i] if rpm is not None and rpm[i] is not None else None
        w = model_windows(r, spec, rpm=sp, source_name=r.source)
        xs.append(w.x[:, :1])  # the envelope method reads the first channel (a_x, along the load)
        speeds.append(w.rpm if w.rpm is not None else np.full(len(w.x), float(cal.rpm)))
    healthy = np.concatenate(xs)
    healthy_rpm = np.concatenate(speeds)
    sec = cal.sections()
    base = operation or Operation()
    op = base.replace(fs_hz=fs, duration_s=n / fs, noise_std_m_s2=0.0, speed_rpm=float(np.median(healthy_rpm)),
                      speed_std_rpm=0.005 * float(np.median(healthy_rpm)), profile=profile)
    transfer = TransferPath.from_dict(sec["transfer"])
    background = Background.from_dict(sec["background"])
    faults = [c for c in classes[1:]]
    mix = [0.0] + [1.0 if c in faults else 0.0 for c in FAULT_LABELS]
    bank = simulate("random", n=n_faults * len(faults), mix=mix, signals_per_defect=1, seed=seed, operation=op,
                    transfer=transfer, background=background, channels=1, position_range_deg=FAULT_POSITIONS_DEG,
                    severity_range=severity_range, progress=progress)
    twins = simulate(None, n=max(n_faults, 20), seed=seed + 1, operation=op, transfer=transfer, background=background,
                     channels=1, progress=progress)
    model = fit_envelope(healthy, healthy_rpm, fs, geometry, sim_healthy=twins.signals,
                         sim_healthy_rpm=twins.meta["speed_rpm"].to_numpy(), sim_faults=bank.signals,
                         sim_fault_labels=bank.meta["label"].to_numpy(str),
                         sim_fault_rpm=bank.meta["speed_rpm"].to_numpy(), classes=classes, settings=settings,
                         sim_fault_groups=bank.meta["defect_id"].to_numpy())
    return model
