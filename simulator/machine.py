"""The machine around the bearing: a structural transfer path and a healthy background (opt-in).

The 2-DOF bearing model gives the acceleration of the shaft, a(t) = (L - F_contact - c v) / M, whose
fluctuation is the contact force's (the load L is constant). A real accelerometer sits on the
housing, and what reaches it is that force filtered by the structure's own resonances, usually
2-20 kHz, far above the contact resonance near 1 kHz: the McFadden-Smith (1984) picture of impacts
exciting a structural resonance, and the high-frequency modes Sawalhi and Randall (2008) add to
their gear-bearing model. Two pieces model it, both off by default, so the paper's signals are
unchanged:

:class:`TransferPath` (``[transfer]`` table)
    The measured acceleration is

        y(t) = d * u(t) + sum_r g_r * (h_r * u)(t),     u = a + e,

    with ``d`` the direct gain and, per resonance ``r``, the band-pass resonator
    ``H_r(s) = 2 zeta_r w_r s / (s^2 + 2 zeta_r w_r s + w_r^2)`` (w_r = 2 pi f_r): unit gain and zero
    phase at f_r, a -3 dB bandwidth of 2 zeta_r f_r, falling as 1/f on both sides. ``g_r`` is thus the
    amplification of the excitation at the resonance. It is discretised by the bilinear transform with
    pre-warping at f_r (:func:`scipy.signal.iirpeak`, exact centre frequency and bandwidth), and needs
    f_r below the output Nyquist frequency.

:class:`Background` (``[background]`` table)
    What a healthy machine adds besides the bearing: ``e``, broadband structure-borne vibration
    (white, standard deviation ``broadband_m_s2``) that goes through the same transfer path, so a
    healthy spectrum shows the resonances as humps over the floor; shaft harmonics from unbalance and
    misalignment, ``sum_k A_k sin(2 pi k f_r t + phi_k)`` with random phases; and, per signal, a
    random level: every background amplitude is multiplied by ``exp(level_spread * z)``,
    ``z ~ N(0, 1)``. The sensor noise of ``[operation] noise_std_m_s2`` is added after all this.

Random draws come from a generator seeded by ``(signal seed, 0xB6)``, separate from the stream of
the operating conditions and the sensor noise, so switching the background on leaves those alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import iirpeak, sosfilt, sosfilt_zi, sosfreqz, tf2sos

from cbm_common import InputError
from cbm_common.config import ConfigDocument, read_config
from simulator._tables import from_table, is_finite_number, section_of

__all__ = ["BACKGROUND", "TRANSFER", "Background", "Resonance", "TransferPath", "load_machine", "machine_sections"]

#: Second seed word of the background's generator (``default_rng([seed, BACKGROUND_STREAM])``).
BACKGROUND_STREAM = 0xB6


@dataclass(frozen=True)
class Resonance:
    """One structural resonance of the transfer path.

    Parameters
    ----------
    frequency_hz:
        Natural frequency f_r (Hz), below the output Nyquist frequency.
    damping:
        Damping ratio zeta_r in (0, 1); the -3 dB bandwidth is 2 zeta_r f_r.
    gain:
        Amplification g_r >= 0 of the excitation at f_r (dimensionless).
    """

    frequency_hz: float
    damping: float = 0.05
    gain: float = 10.0

    def __post_init__(self) -> None:
        for name in ("frequency_hz", "damping", "gain"):
            if not is_finite_number(getattr(self, name)):
                raise InputError(f"transfer.resonances.{name}", getattr(self, name), "must be a finite number")
        if self.frequency_hz <= 0:
            raise InputError("transfer.resonances.frequency_hz", self.frequency_hz, "must be > 0 Hz")
        if not 0 < self.damping < 1:
            raise InputError("transfer.resonances.damping", self.damping, "damping ratio must lie in (0, 1)")
        if self.gain < 0:
            raise InputError("transfer.resonances.gain", self.gain, "must be >= 0")

    def sos(self, fs_hz: float) -> np.ndarray:
        """Second-order section of the discretised resonator at the rate ``fs_hz``."""

        if not self.frequency_hz < 0.5 * fs_hz:
            raise InputError("transfer.resonances.frequency_hz", self.frequency_hz,
                             f"must lie below the Nyquist frequency {0.5 * fs_hz:g} Hz (raise --fs)")
        b, a = iirpeak(self.frequency_hz, 1.0 / (2.0 * self.damping), fs=fs_hz)
        return tf2sos(b, a)


@dataclass(frozen=True)
class TransferPath:
    """Direct gain plus structural resonances between the bearing and the sensor (module docstring).

    Parameters
    ----------
    resonances:
        The resonances (:class:`Resonance`); none = the bearing's own acceleration.
    direct_gain:
        Gain d >= 0 of the unfiltered path.
    """

    resonances: tuple[Resonance, ...] = ()
    direct_gain: float = 1.0

    def __post_init__(self) -> None:
        if not is_finite_number(self.direct_gain) or self.direct_gain < 0:
            raise InputError("transfer.direct_gain", self.direct_gain, "must be a finite number >= 0")
        res = tuple(r if isinstance(r, Resonance) else _resonance(r, k) for k, r in enumerate(self.resonances))
        object.__setattr__(self, "resonances", res)

    @property
    def is_identity(self) -> bool:
        """True when the path leaves the signal unchanged."""
        return not self.resonances and self.direct_gain == 1.0

    def response(self, freqs_hz: np.ndarray, fs_hz: float) -> np.ndarray:
        """Complex frequency response of the discretised path at ``freqs_hz``."""

        h = np.full(len(np.atleast_1d(freqs_hz)), self.direct_gain, dtype=complex)
        for r in self.resonances:
            h += r.gain * sosfreqz(r.sos(fs_hz), worN=np.atleast_1d(freqs_hz), fs=fs_hz)[1]
        return h

    def check(self, fs_hz: float) -> None:
        """Raise :class:`InputError` if a resonance does not fit the sampling rate."""
        for r in self.resonances:
            r.sos(fs_hz)

    def apply(self, x: np.ndarray, fs_hz: float) -> np.ndarray:
        """Filter ``(..., T)`` signals sampled at ``fs_hz`` (float64 result).

        Each resonator starts in the steady state of a constant input equal to the first sample (for
        a band-pass: at rest with zero output), so the recording does not begin with the filter's
        step response, an artificial impact.
        """

        x = np.asarray(x, dtype=np.float64)
        y = self.direct_gain * x
        for r in self.resonances:
            sos = r.sos(fs_hz)
            zi = sosfilt_zi(sos)[:, None, :] * x[..., :1].reshape(1, -1, 1)  # (sections, signals, 2)
            flat = x.reshape(-1, x.shape[-1])
            out, _ = sosfilt(sos, flat, axis=-1, zi=zi.reshape(sos.shape[0], flat.shape[0], 2))
            y = y + r.gain * out.reshape(x.shape)
        return y

    def to_dict(self) -> dict[str, Any]:
        """The ``[transfer]`` table; each resonance as ``[frequency_hz, damping, gain]``."""
        return {"direct_gain": self.direct_gain,
                "resonances": [[r.frequency_hz, r.damping, r.gain] for r in self.resonances]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransferPath:
        """Build from a ``[transfer]`` table.

        ``resonances`` is a list whose items are ``[frequency_hz, damping, gain]`` triples or tables
        with those keys (``[[transfer.resonances]]``).
        """
        data = TRANSFER.check(data)
        res = data.get("resonances", [])
        if not isinstance(res, list):
            raise InputError("transfer.resonances", res, "must be a list of [frequency_hz, damping, gain]")
        items = []
        for k, r in enumerate(res):
            if isinstance(r, list):
                if len(r) != 3:
                    raise InputError(f"transfer.resonances[{k}]", r, "each resonance is [frequency_hz, damping, gain]")
                r = dict(zip(("frequency_hz", "damping", "gain"), r, strict=True))
            items.append(r)
        return from_table(cls, {**data, "resonances": tuple(items)}, TRANSFER)


@dataclass(frozen=True)
class Background:
    """Healthy-machine vibration besides the bearing (module docstring).

    Parameters
    ----------
    broadband_m_s2:
        Standard deviation of the white structure-borne excitation e (m/s²), filtered by the
        transfer path.
    shaft_harmonics_m_s2:
        Amplitudes A_1, A_2, ... of the shaft harmonics at k f_r (m/s²).
    level_spread:
        Standard deviation of the natural log of the per-signal level factor (0 = fixed levels).
    """

    broadband_m_s2: float = 0.0
    shaft_harmonics_m_s2: tuple[float, ...] = field(default_factory=tuple)
    level_spread: float = 0.0

    def __post_init__(self) -> None:
        for name in ("broadband_m_s2", "level_spread"):
            v = getattr(self, name)
            if not is_finite_number(v) or v < 0:
                raise InputError(f"background.{name}", v, "must be a finite number >= 0")
        if self.level_spread > 2:
            raise InputError("background.level_spread", self.level_spread, "must be at most 2 (a factor e^2)")
        h = self.shaft_harmonics_m_s2
        if not isinstance(h, (list, tuple)) or not all(is_finite_number(v) and v >= 0 for v in h):
            raise InputError("background.shaft_harmonics_m_s2", h, "must be a list of amplitudes >= 0 (m/s^2)")
        object.__setattr__(self, "shaft_harmonics_m_s2", tuple(float(v) for v in h))

    @property
    def is_silent(self) -> bool:
        """True when the background adds nothing."""
        return self.broadband_m_s2 == 0 and not any(self.shaft_harmonics_m_s2)

    def to_dict(self) -> dict[str, Any]:
        """The ``[background]`` table."""
        return {"broadband_m_s2": self.broadband_m_s2, "shaft_harmonics_m_s2": list(self.shaft_harmonics_m_s2),
                "level_spread": self.level_spread}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Background:
        """Build from a ``[background]`` table; unknown keys are errors."""
        if isinstance(data, dict) and isinstance(data.get("shaft_harmonics_m_s2"), list):
            data = {**data, "shaft_harmonics_m_s2": tuple(data["shaft_harmonics_m_s2"])}
        return from_table(cls, data, BACKGROUND)


#: The ``[transfer]`` and ``[background]`` sections of a config file: the fields of :class:`TransferPath`
#: (each of its ``resonances`` a :class:`Resonance` table or triple) and of :class:`Background`.
RESONANCE = section_of(Resonance, "transfer.resonances")
TRANSFER = section_of(TransferPath, "transfer", {"resonances": RESONANCE})
BACKGROUND = section_of(Background, "background")


def _resonance(item: Any, k: int) -> Resonance:
    """Resonance ``k`` of ``[transfer] resonances`` from its table; its errors name it (``transfer.resonances[k]``)."""
    try:
        return from_table(Resonance, item, RESONANCE, f"transfer.resonances[{k}]")
    except InputError as exc:
        field = str(exc.field)
        if field.startswith("transfer.resonances.") or field == "transfer.resonances":
            raise InputError(f"transfer.resonances[{k}]{field.removeprefix('transfer.resonances')}", exc.value,
                             exc.problem) from None
        raise


def measured(acc: np.ndarray, fs_hz: float, shaft_hz: float, seed: int, transfer: TransferPath | None,
             background: Background | None) -> np.ndarray:
    """The sensor signal of one simulated ``(C, T)`` shaft acceleration (before the sensor noise)."""
    x = np.asarray(acc, dtype=np.float64)
    bg = background if background is not None and not background.is_silent else None
    rng = np.random.default_rng([int(seed), BACKGROUND_STREAM])
    level = math.exp(bg.level_spread * rng.standard_normal()) if bg is not None else 1.0
    if bg is not None and bg.broadband_m_s2 > 0:
        x = x + level * bg.broadband_m_s2 * rng.standard_normal(x.shape)
    if transfer is not None and not transfer.is_identity:
        x = transfer.apply(x, fs_hz)
    if bg is not None and any(bg.shaft_harmonics_m_s2):
        t = np.arange(x.shape[-1]) / fs_hz
        for k, amp in enumerate(bg.shaft_harmonics_m_s2, start=1):
            phase = rng.uniform(0, 2 * np.pi, size=(x.shape[0], 1))
            if amp > 0 and k * shaft_hz < 0.5 * fs_hz:
                x = x + level * amp * np.sin(2 * np.pi * k * shaft_hz * t + phase)
    return x


def machine_sections(data: Mapping[str, Any]) -> tuple[TransferPath | None, Background | None]:
    """The ``[transfer]`` and ``[background]`` tables of a parsed config (a
    :class:`~cbm_common.config.ConfigDocument` or a dict; ``None`` each when absent)."""
    t = TransferPath.from_dict(data["transfer"]) if "transfer" in data else None
    b = Background.from_dict(data["background"]) if "background" in data else None
    return t, b


def load_machine(path: str | Path | ConfigDocument | None) -> tuple[TransferPath | None, Background | None]:
    """Read ``[transfer]`` and ``[background]`` from a config file, or from a document already read
    (``None`` each when absent)."""
    if path is None:
        return None, None
    return machine_sections(read_config(path))
