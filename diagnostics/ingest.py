"""Reading vibration recordings and bringing them to the model's rate and window.

Accepted inputs
---------------
* ``.npz`` signal banks written by the simulator (``docs/formats.md``): ``signals (N, 2, T)``,
  ``fs``, ``labels`` and per-signal metadata, read and validated with :func:`simulator.load_signals`;
  a plain ``.npz`` with at least ``signals (N, 2, T)`` and ``fs`` (optionally ``labels``,
  ``defect_id``) is read directly with ``np.load(allow_pickle=False)``.
* User recordings, which need ``fs_hz`` (``--fs``):

  - ``.csv``: one recording, one row per time sample; columns ``a_x, a_y`` (by name, case-insensitive,
    other columns such as ``t`` ignored) or exactly two numeric columns (header optional);
  - ``.npy``: ``(T, 2)``, ``(2, T)`` or ``(N, 2, T)``;
  - ``.mat`` (MATLAB v5/v7): the variable named by ``var`` or the only 2-D/3-D numeric variable,
    with the shapes of ``.npy``.

Rate and speed
--------------
A recording at ``fs_hz`` is resampled to the model rate with a polyphase anti-alias filter
(:func:`scipy.signal.resample_poly`, rational ratio ``up/down`` with denominator <= 1000). If the
shaft ran at ``rpm`` instead of the model's nominal speed, the time axis is rescaled first (simple
order normalisation): the recording is treated as sampled at ``fs_hz * rpm_nominal / rpm``, which
moves every shaft-synchronous frequency (f_r, BPFO, BPFI, BSF, FTF) onto its nominal bin. Resonances
move too; this is an approximation for speeds near the nominal one.

Windows
-------
After resampling, each recording is cut into consecutive non-overlapping windows of the model's
``n_samples`` (a remainder shorter than one window is dropped); every window is diagnosed on its own
and keeps its recording's label, defect id and metadata. A recording shorter than one window, or a
rate whose Nyquist frequency lies below the model's cut-off, is rejected with an :class:`InputError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.signal import resample_poly

from cbm_common import InputError
from diagnostics.features import FeatureSpec

__all__ = ["CLASS_NAMES", "Recordings", "encode_labels", "read_recordings", "resample", "to_model_windows"]

CLASS_NAMES = ("H", "O", "I", "B")
USER_SUFFIXES = (".csv", ".npy", ".mat")


@dataclass(frozen=True, eq=False)
class Recordings:
    """Two-axis vibration recordings with optional ground truth.

    Attributes
    ----------
    signals:
        ``(N, 2, T)`` float32 accelerations ``a_x, a_y``.
    fs_hz:
        Sampling rate (Hz).
    labels:
        ``(N,)`` int class indices 0..3 (H, O, I, B) or ``None`` when unknown.
    defect_ids:
        ``(N,)`` int defect ids (``-1`` healthy / unknown) or ``None``.
    meta:
        ``N``-row DataFrame of per-signal metadata (defect type, width, position, speed, ...).
    source:
        File the recordings came from.
    """

    signals: np.ndarray
    fs_hz: float
    labels: np.ndarray | None = None
    defect_ids: np.ndarray | None = None
    meta: pd.DataFrame | None = None
    source: str = ""

    def __post_init__(self) -> None:
        x = np.asarray(self.signals)
        if x.ndim != 3 or x.shape[1] != 2 or x.shape[0] < 1:
            raise InputError("signals", x.shape, "must have shape (N, 2, T) with N >= 1 (a_x, a_y)")
        if not np.issubdtype(x.dtype, np.number) or not np.all(np.isfinite(x)):
            raise InputError("signals", self.source or "data", "signals must be finite numbers")
        _check_rate(self.fs_hz, "fs")
        object.__setattr__(self, "signals", x.astype(np.float32, copy=False))
        n = x.shape[0]
        if self.labels is not None and np.asarray(self.labels).shape != (n,):
            raise InputError("labels", np.asarray(self.labels).shape, f"need one label per signal ({n})")
        if self.defect_ids is not None and np.asarray(self.defect_ids).shape != (n,):
            raise InputError("defect_id", np.asarray(self.defect_ids).shape, f"need one id per signal ({n})")

    @property
    def n(self) -> int:
        """Number of recordings N."""
        return int(self.signals.shape[0])


def encode_labels(labels) -> np.ndarray:
    """Map labels ``H/O/I/B`` (strings) or ``0..3`` (ints) to int class indices."""
    arr = np.asarray(labels)
    if arr.dtype.kind in "iu":
        out = arr.astype(np.int64)
        if out.size and (out.min() < 0 or out.max() > 3):
            raise InputError("labels", int(out.max()), "class index must be in 0..3 (H, O, I, B)")
        return out
    names = np.char.strip(np.char.upper(arr.astype(str)))
    lookup = {c: i for i, c in enumerate(CLASS_NAMES)}
    bad = ~np.isin(names, CLASS_NAMES)
    if bad.any():
        raise InputError("labels", str(names[bad][0]), "unknown label (allowed: H, O, I, B)")
    return np.array([lookup[s] for s in names], dtype=np.int64)


def _check_rate(fs, field: str) -> float:
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        raise InputError(field, fs, "sampling rate must be a number (Hz)") from None
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(field, fs, "sampling rate must be a positive finite number (Hz)")
    return fs


# ---------------------------------------------------------------------- readers
def read_recordings(path: str | Path, fs_hz: float | None = None, var: str | None = None) -> Recordings:
    """Read a simulator ``.npz`` or a user ``.csv``/``.npy``/``.mat`` recording (see module docstring).

    ``fs_hz`` is required for user files; for ``.npz`` it overrides the stored rate only if given.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("--data", str(p), "file not found")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        rec = _read_npz(p)
        return rec if fs_hz is None else replace(rec, fs_hz=_check_rate(fs_hz, "--fs"))
    if suffix not in USER_SUFFIXES:
        raise InputError("--data", str(p), "unknown extension (use .npz, .csv, .npy or .mat)")
    if fs_hz is None:
        raise InputError("--fs", None, f"the sampling rate is required for {suffix} recordings")
    fs = _check_rate(fs_hz, "--fs")
    try:
        if suffix == ".csv":
            x = _read_csv(p).T[None]  # rows are time samples, whatever T is
        elif suffix == ".npy":
            x = np.load(p, allow_pickle=False)
        else:
            x = _read_mat(p, var)
    except InputError:
        raise
    except (ValueError, OSError, NotImplementedError, TypeError) as exc:
        raise InputError("--data", str(p), f"cannot read: {' '.join(str(exc).split())[:200]}") from None
    return Recordings(_as_n2t(x, str(p)), fs, source=str(p))


def _as_n2t(x: np.ndarray, source: str) -> np.ndarray:
    x = np.asarray(x)
    if not np.issubdtype(x.dtype, np.number) or np.iscomplexobj(x):
        raise InputError("--data", source, f"expected real numbers, found dtype {x.dtype}")
    if x.ndim == 2 and x.shape[1] == 2 and x.shape[0] != 2:
        return x.T[None]
    if x.ndim == 2 and x.shape[0] == 2:
        return x[None]
    if x.ndim == 3 and x.shape[1] == 2:
        return x
    raise InputError("--data", x.shape, "recording must have shape (T, 2), (2, T) or (N, 2, T) (a_x, a_y)")


def _read_csv(p: Path) -> np.ndarray:
    raw = pd.read_csv(p, header=None, dtype=str, skipinitialspace=True)
    first = pd.to_numeric(raw.iloc[0], errors="coerce") if len(raw) else pd.Series(dtype=float)
    if len(raw) and first.isna().any():  # a header row
        raw.columns = [str(c).strip().lower() for c in raw.iloc[0]]
        raw = raw.iloc[1:]
        if {"a_x", "a_y"} <= set(raw.columns):
            raw = raw[["a_x", "a_y"]]
    if raw.shape[1] != 2:
        raise InputError("--data", f"{raw.shape[1]} columns", f"{p.name}: CSV needs columns a_x, a_y or two columns")
    vals = raw.apply(pd.to_numeric, errors="coerce")
    if vals.isna().to_numpy().any():
        i = int(np.flatnonzero(vals.isna().any(axis=1).to_numpy())[0])
        raise InputError("--data", raw.iloc[i].tolist(), f"{p.name}: non-numeric value in data row {i}")
    return vals.to_numpy(dtype=np.float64)


def _read_mat(p: Path, var: str | None) -> np.ndarray:
    from scipy.io import loadmat

    mat = loadmat(p)
    arrays = {k: v for k, v in mat.items() if not k.startswith("__") and isinstance(v, np.ndarray)}
    if var is not None:
        if var not in arrays:
            raise InputError("--var", var, f"no such variable in {p.name} (found {sorted(arrays)})")
        return arrays[var]
    cands = [k for k, v in arrays.items() if np.issubdtype(v.dtype, np.number) and v.ndim in (2, 3) and v.size >= 32]
    if len(cands) != 1:
        raise InputError("--var", None, f"{p.name} holds {len(cands)} candidate arrays {cands}; name one with --var")
    return arrays[cands[0]]


def _read_npz(p: Path) -> Recordings:
    import zipfile

    from simulator.io import load_signals  # the stage-1 reader (imported late: it loads numba)

    if not zipfile.is_zipfile(p):  # else numpy guesses "pickled data", which misleads
        raise InputError("--data", str(p), "not an .npz archive (not a zip file)")
    try:
        bank = load_signals(p)
    except (ValueError, OSError, KeyError) as exc:  # InputError is a ValueError
        sim_error = exc
    else:
        fields = {c: bank.meta[c].to_numpy() for c in bank.meta.columns}
        return _recordings_from_fields({**fields, "signals": bank.signals, "fs": bank.fs_hz}, str(p))
    try:  # a plain archive with at least ``signals`` and ``fs``
        with np.load(p, allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
    except (ValueError, OSError) as exc:
        raise InputError("--data", str(p), f"cannot read: {' '.join(str(exc).split())[:200]}") from None
    if not {"signals", "fs"} <= set(fields):
        if isinstance(sim_error, InputError):
            raise sim_error
        raise InputError("--data", str(p), f"cannot read signal bank: {' '.join(str(sim_error).split())[:200]}")
    return _recordings_from_fields(fields, str(p))


_META_SKIP = {"signals", "fs", "fs_hz", "labels", "label", "defect_id", "defect_ids", "schema_version", "header"}


def _recordings_from_fields(f: dict, source: str) -> Recordings:
    if "signals" not in f:
        raise InputError("--data", source, "signal bank has no 'signals' array")
    x = np.asarray(f["signals"])
    fs = f.get("fs", f.get("fs_hz"))
    if fs is None:
        raise InputError("--data", source, "signal bank has no sampling rate 'fs'")
    fs = float(np.asarray(fs).reshape(-1)[0])
    n = x.shape[0] if x.ndim else 0
    labels = f.get("labels", f.get("label"))
    labels = None if labels is None else encode_labels(np.asarray(labels).reshape(-1))
    ids = f.get("defect_id", f.get("defect_ids"))
    ids = None if ids is None else np.asarray(ids).reshape(-1).astype(np.int64)
    meta = {}
    for k, v in f.items():
        if k in _META_SKIP:
            continue
        a = np.asarray(v)
        if a.ndim == 1 and a.shape[0] == n:
            meta[k] = a
        elif a.ndim == 2 and a.shape[0] == n and a.shape[1] <= 4:  # e.g. loads (N, 2)
            for j in range(a.shape[1]):
                meta[f"{k}_{j}"] = a[:, j]
    return Recordings(x, fs, labels, ids, pd.DataFrame(meta) if meta else None, source)


# ---------------------------------------------------------------------- rate and windows
def resample(signals: np.ndarray, fs_in: float, fs_out: float) -> np.ndarray:
    """Resample ``(..., T)`` signals from ``fs_in`` to ``fs_out`` Hz (polyphase, anti-aliased)."""
    fs_in = _check_rate(fs_in, "fs")
    fs_out = _check_rate(fs_out, "fs")
    ratio = Fraction(fs_out / fs_in).limit_denominator(1000)
    if ratio == 1:
        return np.asarray(signals, dtype=np.float32)
    # a rate over 1000 times the model's rounds to 0 (or far off): refuse rather than resample wrongly
    if ratio.numerator > 10000 or abs(float(ratio) * fs_in / fs_out - 1.0) > 1e-3:
        raise InputError("--fs", fs_in, f"ratio to the model rate {fs_out:g} Hz is too extreme to resample")
    y = resample_poly(np.asarray(signals, dtype=np.float64), ratio.numerator, ratio.denominator, axis=-1)
    return y.astype(np.float32)


def to_model_windows(
    rec: Recordings, spec: FeatureSpec, rpm: float | None = None, rpm_nominal: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``rec`` to the model rate and cut it into model windows.

    Returns
    -------
    windows:
        ``(M, 2, spec.n_samples)`` float32 signals at ``spec.fs_hz``.
    source_index:
        ``(M,)`` index of the recording each window came from.
    """
    fs = rec.fs_hz
    if rpm is not None:
        if not (math.isfinite(float(rpm)) and float(rpm) > 0):
            raise InputError("--rpm", rpm, "shaft speed must be a positive finite number (rpm)")
        if rpm_nominal is None:
            raise InputError("--rpm", rpm, "the model stores no nominal speed to normalise to")
        fs = fs * float(rpm_nominal) / float(rpm)
    # with --rpm the recording is read as if sampled at fs (order normalisation); say so in the errors
    norm = f" after normalising {float(rpm):g} rpm to {float(rpm_nominal):g} rpm" if rpm is not None else ""
    if fs / 2 <= spec.f_cutoff_hz:
        raise InputError(
            "--fs", rec.fs_hz,
            f"Nyquist frequency {fs / 2:g} Hz{norm} is below the model cut-off {spec.f_cutoff_hz:g} Hz",
        )
    x = resample(rec.signals, fs, spec.fs_hz) if not math.isclose(fs, spec.fs_hz, rel_tol=1e-12) else rec.signals
    t = x.shape[2]
    n_win = t // spec.n_samples
    if n_win < 1:
        raise InputError(
            "--data", f"{rec.signals.shape[2] / rec.fs_hz:.4g} s",
            f"recording{norm} ({rec.signals.shape[2] / fs:.4g} s) is shorter than the model window "
            f"{spec.duration_s:g} s ({spec.n_samples} samples at {spec.fs_hz:g} Hz)" if norm else
            f"recording is shorter than the model window {spec.duration_s:g} s ({spec.n_samples} samples "
            f"at {spec.fs_hz:g} Hz)",
        )
    w = x[:, :, : n_win * spec.n_samples].reshape(x.shape[0], 2, n_win, spec.n_samples)
    w = np.ascontiguousarray(w.transpose(0, 2, 1, 3)).reshape(-1, 2, spec.n_samples)
    return w, np.repeat(np.arange(x.shape[0]), n_win)
