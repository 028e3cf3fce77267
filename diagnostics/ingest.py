"""Reading vibration recordings and bringing them to the model's rate and window.

Accepted inputs
---------------
* ``.npz`` signal banks written by the simulator (``docs/formats.md``): ``signals (N, C, T)`` with
  C = 1 or 2 channels, ``fs``, ``labels`` and per-signal metadata, read and validated with
  :func:`simulator.load_signals`; a plain ``.npz`` with at least ``signals (N, C, T)`` and a scalar
  ``fs`` (optionally ``labels``, ``defect_id``) is read directly with ``np.load(allow_pickle=False)``.
* User recordings, which need a sampling rate (``--fs``, or ``--fs-var`` naming a field of a
  ``.mat`` file):

  - ``.csv``: one recording, one row per time sample; columns ``a_x`` and/or ``a_y`` (by name,
    case-insensitive; ``t``/``time`` columns ignored) or one or two numeric columns (header optional);
  - ``.npy``: ``(T,)``, ``(T, C)``, ``(C, T)`` or ``(N, C, T)`` with C = 1 or 2;
  - ``.mat`` (MATLAB v5/v7): the variable named by ``var`` or the only numeric array; ``var`` may be a
    struct path such as ``bearing.gs`` (fields separated by dots), and so may ``fs_var``.
* A manifest (:func:`read_manifest`): a CSV listing many recordings with their own rate, speed,
  unit and label.

Units
-----
Recordings are converted to m/s² on reading: ``unit="m/s2"`` (the default) keeps the numbers,
``unit="g"`` multiplies them by g_n = 9.80665 m/s² (:data:`UNITS`). The unit of the source is kept
(:attr:`Recordings.unit`) and written to the bank.

Rate and speed
--------------
A recording at ``fs_hz`` is resampled to the model rate with a polyphase anti-alias filter
(:func:`scipy.signal.resample_poly`, rational ratio ``up/down`` with denominator <= 1000). For the
fft features, if the shaft ran at ``rpm`` instead of the model's nominal speed, the time axis is
rescaled first (simple order normalisation): the recording is treated as sampled at
``fs_hz * rpm_nominal / rpm``, which moves every shaft-synchronous frequency (f_r, BPFO, BPFI, BSF,
FTF) onto its nominal bin. Resonances move too; this is an approximation for speeds near the
nominal one. The envelope-order features need no rescaling: they read the spectrum at the
recording's own shaft orders.

Windows
-------
After resampling, each recording is cut into windows of the model's ``n_samples`` starting every
``hop`` seconds (default: one window length, consecutive non-overlapping windows; a remainder
shorter than one window is dropped); every window is diagnosed on its own and keeps its recording's
label, defect id and metadata, with its start time in the recording. A recording shorter than one
window, or a rate whose Nyquist frequency lies below the model's cut-off, is an :class:`InputError`.
"""

from __future__ import annotations

import math
import os
import zipfile
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.io import loadmat
from scipy.signal import resample_poly

from cbm_common import InputError
from cbm_common.errors import nearest
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.features import FeatureSpec

__all__ = ["MANIFEST_COLUMNS", "UNITS", "ManifestEntry", "Recordings", "Windows", "encode_labels",
           "model_windows", "read_manifest", "read_recordings", "resample", "shaft_speed_rpm", "to_model_windows",
           "unit_factor"]

#: A recording may be this much (relative) below the model rate before it counts as a lower rate.
RATE_TOLERANCE = 1e-3
USER_SUFFIXES = (".csv", ".npy", ".mat")
#: Accepted units of a recording and their factor to m/s² (g_n = 9.80665 m/s², exact by definition).
UNITS = {"m/s2": 1.0, "m/s^2": 1.0, "g": 9.80665}
#: Default channel names by channel count.
CHANNEL_NAMES = {1: ("a_x",), 2: ("a_x", "a_y")}


@dataclass(frozen=True, eq=False)
class Recordings:
    """One- or two-axis vibration recordings with optional ground truth.

    Attributes
    ----------
    signals:
        ``(N, C, T)`` float32 accelerations in m/s², C = 1 (one axis) or 2 (``a_x, a_y``).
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
    unit:
        Unit of the source data before conversion to m/s² (``m/s2`` or ``g``).
    """

    signals: np.ndarray
    fs_hz: float
    labels: np.ndarray | None = None
    defect_ids: np.ndarray | None = None
    meta: pd.DataFrame | None = None
    source: str = ""
    unit: str = "m/s2"

    def __post_init__(self) -> None:
        x = np.asarray(self.signals)
        if x.ndim != 3 or x.shape[1] not in (1, 2) or x.shape[0] < 1:
            raise InputError("signals", x.shape, "must have shape (N, C, T) with N >= 1 and C = 1 or 2 channels")
        if np.iscomplexobj(x):
            raise InputError("signals", str(x.dtype), "signals must be real numbers, not complex")
        if not np.issubdtype(x.dtype, np.number) or not np.all(np.isfinite(x)):
            raise InputError("signals", self.source or "data", "signals must be finite numbers")
        _check_rate(self.fs_hz, "fs")
        with np.errstate(over="ignore"):  # checked just below, by name
            x32 = x.astype(np.float32, copy=False)
        if not np.all(np.isfinite(x32)):
            raise InputError("signals", self.source or "data", f"samples beyond the float32 range (|x| up to "
                             f"{float(np.max(np.abs(x))):.3g}, above {float(np.finfo(np.float32).max):.3g}); check "
                             "the unit")
        object.__setattr__(self, "signals", x32)
        n = x.shape[0]
        if self.labels is not None and np.asarray(self.labels).shape != (n,):
            raise InputError("labels", np.asarray(self.labels).shape, f"need one label per signal ({n})")
        if self.defect_ids is not None and np.asarray(self.defect_ids).shape != (n,):
            raise InputError("defect_id", np.asarray(self.defect_ids).shape, f"need one id per signal ({n})")

    @property
    def n(self) -> int:
        """Number of recordings N."""
        return int(self.signals.shape[0])

    @property
    def n_channels(self) -> int:
        """Channels per recording C (1 or 2)."""
        return int(self.signals.shape[1])

    @property
    def channel_names(self) -> tuple[str, ...]:
        """``("a_x", "a_y")`` or ``("a_x",)``."""
        return CHANNEL_NAMES[self.n_channels]

    def subset(self, idx: np.ndarray) -> Recordings:
        """The recordings ``idx`` (with their labels, ids and metadata)."""
        idx = np.asarray(idx, dtype=np.int64)
        meta = None if self.meta is None else self.meta.iloc[idx].reset_index(drop=True)
        return replace(self, signals=self.signals[idx], labels=None if self.labels is None else self.labels[idx],
                       defect_ids=None if self.defect_ids is None else self.defect_ids[idx], meta=meta)


def shaft_speed_rpm(rec: Recordings) -> np.ndarray | None:
    """``(N,)`` shaft speed of each recording from its metadata (``speed_rpm``, ``rpm`` or ``speed``), or None."""
    if rec.meta is None:
        return None
    for c in ("speed_rpm", "rpm", "speed"):
        if c in rec.meta.columns:
            v = pd.to_numeric(rec.meta[c], errors="coerce").to_numpy(dtype=float)
            if np.all(np.isfinite(v) & (v > 0)):
                return v
            raise InputError(c, float(v[~(np.isfinite(v) & (v > 0))][0]), "shaft speed must be positive (rpm)")
    return None


def unit_factor(unit: str | None, field: str = "unit") -> tuple[str, float]:
    """``(canonical unit, factor to m/s²)`` of ``unit`` (``None``: m/s2)."""
    u = "m/s2" if unit is None else str(unit).strip().lower()
    if u in ("mm/s", "m/s"):
        raise InputError(field, unit, "velocity is not supported: the model works on acceleration (m/s2 or g)")
    if u not in UNITS:
        raise InputError(field, unit, "unknown unit (allowed: m/s2, g)")
    return ("m/s2" if UNITS[u] == 1.0 else u), UNITS[u]


def encode_labels(labels) -> np.ndarray:
    """Map labels ``H/O/I/B`` (strings) or ``0..3`` (ints) to int class indices."""
    arr = np.asarray(labels)
    if arr.dtype.kind in "iu":
        out = arr.astype(np.int64)
        if out.size and (out.min() < 0 or out.max() > 3):
            raise InputError("labels", int(out.max()), "class index must be in 0..3 (H, O, I, B)")
        return out
    names = np.char.strip(np.char.upper(arr.astype(str)))
    lookup = {c: i for i, c in enumerate(DIAGNOSTIC_LABELS)}
    bad = ~np.isin(names, DIAGNOSTIC_LABELS)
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
def read_recordings(path: str | Path, fs_hz: float | None = None, var: str | None = None,
                    fs_var: str | None = None, unit: str | None = None) -> Recordings:
    """Read a simulator ``.npz`` or a user ``.csv``/``.npy``/``.mat`` recording (see module docstring).

    Parameters
    ----------
    fs_hz:
        Sampling rate (Hz); required for user files unless ``fs_var`` names it; for ``.npz`` it
        overrides the stored rate only if given.
    var, fs_var:
        ``.mat`` only: the variable (or struct path, ``bearing.gs``) holding the signal and the one
        holding the rate.
    unit:
        Unit of the data, ``m/s2`` (default) or ``g`` (converted to m/s²).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("data", str(p), "file not found")
    unit_name, factor = unit_factor(unit)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        rec = _read_npz(p)
        if fs_hz is not None:
            rec = replace(rec, fs_hz=_check_rate(fs_hz, "fs_hz"))
        if factor != 1.0:
            rec = replace(rec, signals=rec.signals * np.float32(factor), unit=unit_name)
        return rec
    if suffix not in USER_SUFFIXES:
        raise InputError("data", str(p), "unknown extension (use .npz, .csv, .npy or .mat)")
    if fs_var is not None and suffix != ".mat":
        raise InputError("fs_var", fs_var, "names a field of a .mat file")
    if var is not None and suffix != ".mat":
        raise InputError("var", var, "names a variable of a .mat file")
    if fs_hz is None and fs_var is None:
        raise InputError("fs_hz", None, f"the sampling rate is required for {suffix} recordings")
    if fs_hz is not None and fs_var is not None:
        raise InputError("fs_hz", fs_hz, "give either --fs or --fs-var, not both")
    fs = None if fs_hz is None else _check_rate(fs_hz, "fs_hz")
    try:
        if suffix == ".csv":
            x = _read_csv(p).T[None]  # rows are time samples, whatever T is
        elif suffix == ".npy":
            x = np.load(p, allow_pickle=False)
        else:
            x, fs_mat = _read_mat(p, var, fs_var)
            fs = fs if fs_mat is None else fs_mat
    except InputError:
        raise
    except (ValueError, OSError, NotImplementedError, TypeError) as exc:
        raise InputError("data", str(p), f"cannot read: {' '.join(str(exc).split())[:200]}") from None
    x = _as_nct(x, str(p))
    return Recordings(x * factor if factor != 1.0 else x, fs, source=str(p), unit=unit_name)


def _as_nct(x: np.ndarray, source: str) -> np.ndarray:
    """``(T,)``, ``(T, C)``, ``(C, T)`` or ``(N, C, T)`` with C = 1 or 2 -> ``(N, C, T)``."""
    x = np.asarray(x)
    if np.iscomplexobj(x) or not np.issubdtype(x.dtype, np.number):
        raise InputError("data", source, f"expected real numbers, found dtype {x.dtype}")
    if x.ndim == 1:
        return x[None, None]
    if x.ndim == 2 and x.shape[1] in (1, 2) and x.shape[0] > 2:
        return x.T[None]
    if x.ndim == 2 and x.shape[0] in (1, 2):
        return x[None]
    if x.ndim == 3 and x.shape[1] in (1, 2):
        return x
    raise InputError("data", x.shape, "recording must have shape (T,), (T, C), (C, T) or (N, C, T) with C = 1 "
                     "or 2 channels")


_TIME_COLUMNS = ("t", "time", "time_s")


def _read_csv(p: Path) -> np.ndarray:
    raw = pd.read_csv(p, header=None, dtype=str, skipinitialspace=True)
    first = pd.to_numeric(raw.iloc[0], errors="coerce") if len(raw) else pd.Series(dtype=float)
    if len(raw) and first.isna().any():  # a header row
        raw.columns = [str(c).strip().lower() for c in raw.iloc[0]]
        raw = raw.iloc[1:]
        named = [c for c in ("a_x", "a_y") if c in raw.columns]
        raw = raw[named] if named else raw[[c for c in raw.columns if c not in _TIME_COLUMNS]]
    if raw.shape[1] not in (1, 2):
        raise InputError("data", f"{raw.shape[1]} columns",
                         f"{p.name}: CSV needs columns a_x and/or a_y, or one or two numeric columns")
    vals = raw.apply(pd.to_numeric, errors="coerce")
    if vals.isna().to_numpy().any():
        i = int(np.flatnonzero(vals.isna().any(axis=1).to_numpy())[0])
        raise InputError("data", raw.iloc[i].tolist(), f"{p.name}: non-numeric value in data row {i}")
    return vals.to_numpy(dtype=np.float64)


def _mat_path(mat: dict, path: str, field: str, fname: str):
    """The value at the struct path ``a.b.c`` of a ``loadmat(..., simplify_cells=True)`` dict."""
    node = mat
    parts = str(path).split(".")
    if any(not part for part in parts):
        raise InputError(field, path, "a struct path is names separated by dots, e.g. bearing.gs")
    for i, part in enumerate(parts):
        where = ".".join(parts[:i]) or fname
        if not isinstance(node, dict):
            raise InputError(field, path, f"{where} is not a struct (it holds {type(node).__name__} "
                             f"{np.shape(node)}), so it has no field {part!r}")
        if part not in node:
            keys = sorted(str(k) for k in node if not str(k).startswith("__"))
            raise InputError(field, path, f"no field {part!r} in {where} (found {', '.join(keys) or 'nothing'})")
        node = node[part]
    return node


def _mat_fields(mat: dict, prefix: str = "") -> list[str]:
    """Struct paths of every numeric array with at least 32 values (the candidates for ``--var``)."""
    out = []
    for k, v in mat.items():
        if str(k).startswith("__"):
            continue
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(_mat_fields(v, f"{name}."))
        elif isinstance(v, np.ndarray) and np.issubdtype(v.dtype, np.number) and v.size >= 32 and v.ndim <= 3:
            out.append(name)
    return out


def _read_mat(p: Path, var: str | None, fs_var: str | None = None) -> tuple[np.ndarray, float | None]:

    try:
        mat = loadmat(p, simplify_cells=True)
    except NotImplementedError:
        raise InputError("data", str(p), "MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    fs = None
    if fs_var is not None:
        v = np.asarray(_mat_path(mat, fs_var, "fs_var", p.name))
        if v.size != 1 or np.iscomplexobj(v) or not np.issubdtype(v.dtype, np.number):
            raise InputError("fs_var", fs_var, f"must hold one real number (found shape {v.shape}, {v.dtype})")
        fs = _check_rate(float(v.reshape(-1)[0]), "fs_var")
    if var is not None:
        x = _mat_path(mat, var, "var", p.name)
        if isinstance(x, dict):
            raise InputError("var", var, f"is a struct (fields {', '.join(sorted(map(str, x)))}); name one of "
                             "its fields")
        return np.asarray(x), fs
    cands = _mat_fields(mat)
    if len(cands) != 1:
        raise InputError("var", None, f"{p.name} holds {len(cands)} candidate arrays {cands}; name one with --var "
                         "(a struct field as bearing.gs)")
    return np.asarray(_mat_path(mat, cands[0], "var", p.name)), fs


def _read_npz(p: Path) -> Recordings:

    from simulator.io import load_signals  # the stage-1 reader (imported late: it loads numba)

    if not zipfile.is_zipfile(p):  # else numpy guesses "pickled data", which misleads
        raise InputError("data", str(p), "not an .npz archive (not a zip file)")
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
        raise InputError("data", str(p), f"cannot read: {' '.join(str(exc).split())[:200]}") from None
    if not {"signals", "fs"} <= set(fields) or "schema_version" in fields or "header" in fields:
        # a simulator bank (it has a version or a header) that failed validation: its error is the answer
        if isinstance(sim_error, InputError):
            raise sim_error
        raise InputError("data", str(p), f"cannot read signal bank: {' '.join(str(sim_error).split())[:200]}")
    return _recordings_from_fields(fields, str(p))


_META_SKIP = {"signals", "fs", "fs_hz", "labels", "label", "defect_id", "defect_ids", "schema_version", "header"}


def _defect_ids(a: np.ndarray, source: str) -> np.ndarray:
    """``defect_id`` as int64: integers, or floats that are whole numbers (a cast would truncate 1.5 to
    1, which merges two defects' validation groups, and turn NaN into -2**63)."""
    if np.issubdtype(a.dtype, np.integer):
        if a.dtype.kind != "u" or not a.size or a.max() <= np.iinfo(np.int64).max:
            return a.astype(np.int64)
        first = int(a.max())
    elif np.issubdtype(a.dtype, np.floating):
        bad = ~np.isfinite(a) | (a != np.round(a)) | (np.abs(a) >= 2.0**63)
        if not bad.any():
            return a.astype(np.int64)
        first = float(a[np.argmax(bad)])
    else:
        first = a[0].item() if a.size else str(a.dtype)
    raise InputError("defect_id", first, f"{source}: defect ids must be whole numbers within int64 (-1: healthy)")


def _recordings_from_fields(f: dict, source: str) -> Recordings:
    if "signals" not in f:
        raise InputError("data", source, "signal bank has no 'signals' array")
    x = np.asarray(f["signals"])
    if np.iscomplexobj(x) or not np.issubdtype(x.dtype, np.number):
        raise InputError("signals", str(x.dtype), f"{source}: signals must be real numbers")
    fs = f.get("fs", f.get("fs_hz"))
    if fs is None:
        raise InputError("data", source, "signal bank has no sampling rate 'fs'")
    fs = np.asarray(fs)
    if fs.shape != () or np.iscomplexobj(fs) or not np.issubdtype(fs.dtype, np.number):
        raise InputError("fs", f"{fs.dtype}{fs.shape}", f"{source}: the sampling rate must be one real number")
    fs = float(fs)
    n = x.shape[0] if x.ndim else 0
    labels = f.get("labels", f.get("label"))
    labels = None if labels is None else encode_labels(np.asarray(labels).reshape(-1))
    ids = f.get("defect_id", f.get("defect_ids"))
    ids = None if ids is None else _defect_ids(np.asarray(ids).reshape(-1), source)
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
        raise InputError("fs_hz", fs_in, f"ratio to the model rate {fs_out:g} Hz is too extreme to resample")
    y = resample_poly(np.asarray(signals, dtype=np.float64), ratio.numerator, ratio.denominator, axis=-1)
    return y.astype(np.float32)


@dataclass(frozen=True, eq=False)
class Windows:
    """Model windows cut from recordings.

    Attributes
    ----------
    x:
        ``(M, C, spec.n_samples)`` float32 signals at the model rate.
    source:
        ``(M,)`` index of the recording each window came from.
    start_s:
        ``(M,)`` start of each window in its recording (s, on the recording's own time axis).
    rpm:
        ``(M,)`` shaft speed of each window (rpm), or ``None`` when unknown.
    """

    x: np.ndarray
    source: np.ndarray
    start_s: np.ndarray
    rpm: np.ndarray | None = None


def model_windows(
    rec: Recordings, spec: FeatureSpec, rpm: float | np.ndarray | None = None, rpm_nominal: float | None = None,
    hop_s: float | None = None, source_name: str | None = None,
) -> Windows:
    """Resample ``rec`` to the model rate and cut it into model windows every ``hop_s`` seconds.

    ``rpm`` is the shaft speed of the recordings, one value or one per recording (default: their
    ``speed_rpm``/``rpm`` metadata for the envelope-order features; unknown for the fft features,
    which then assume the nominal speed). ``hop_s`` defaults to the window length (no overlap).

    Rates are handled honestly: features that read the band up to the model's Nyquist frequency
    (``envelope-order``, and the envelope method) refuse a recording sampled below the model rate
    (:data:`RATE_TOLERANCE`), since upsampling cannot restore the band it never recorded; they
    resample only down. The fft features need only their cut-off below the recording's Nyquist
    frequency. ``source_name`` names the recording in that error.
    """
    if rpm is not None and np.ndim(rpm) == 1:
        speeds_in = np.asarray(rpm, dtype=np.float64)
        if speeds_in.shape != (rec.n,):
            raise InputError("rpm", speeds_in.shape, f"needs one speed per recording ({rec.n})")
        parts = [model_windows(rec.subset([i]), spec, float(speeds_in[i]), rpm_nominal, hop_s) for i in range(rec.n)]
        return Windows(np.concatenate([w.x for w in parts]),
                       np.concatenate([w.source + i for i, w in enumerate(parts)]),
                       np.concatenate([w.start_s for w in parts]), np.concatenate([w.rpm for w in parts]))
    if rec.n_channels != spec.n_channels:
        raise InputError("data", f"{rec.n_channels} channel(s)",
                         f"the model was trained on {spec.n_channels} channel(s) "
                         f"({', '.join(CHANNEL_NAMES[spec.n_channels])})")
    fs = rec.fs_hz
    if rpm is not None and not (math.isfinite(float(rpm)) and float(rpm) > 0):
        raise InputError("rpm", rpm, "shaft speed must be a positive finite number (rpm)")
    speeds = None if rpm is None else np.full(rec.n, float(rpm))
    norm = ""
    if spec.kind == "fft":
        if rpm is not None:
            if rpm_nominal is None:
                raise InputError("rpm", rpm, "the model stores no nominal speed to normalise to")
            fs = fs * float(rpm_nominal) / float(rpm)
            # the recording is read as if sampled at fs (order normalisation); say so in the errors
            norm = f" after normalising {float(rpm):g} rpm to {float(rpm_nominal):g} rpm"
        if fs / 2 <= spec.f_cutoff_hz:
            raise InputError(
                "fs_hz", rec.fs_hz,
                f"Nyquist frequency {fs / 2:g} Hz{norm} is below the model cut-off {spec.f_cutoff_hz:g} Hz",
            )
    else:
        if fs < spec.fs_hz * (1.0 - RATE_TOLERANCE):
            raise InputError("fs", rec.fs_hz, f"{source_name or rec.source or 'recording'} is sampled below the "
                             f"model's {spec.fs_hz:g} Hz, and upsampling cannot restore the band above "
                             f"{fs / 2:g} Hz: calibrate, simulate and train at the lowest rate of the recordings "
                             "(cbm calibrate --manifest and cbm simulate --config take it from the machine file)")
        if speeds is None:
            speeds = shaft_speed_rpm(rec)
    n = spec.n_samples
    if hop_s is not None and not (math.isfinite(float(hop_s)) and round(float(hop_s) * spec.fs_hz) >= 1):
        raise InputError("hop_s", hop_s, f"must be at least one sample ({1 / spec.fs_hz:g} s)")
    hop = n if hop_s is None else int(round(float(hop_s) * spec.fs_hz))
    x = resample(rec.signals, fs, spec.fs_hz) if not math.isclose(fs, spec.fs_hz, rel_tol=1e-12) else rec.signals
    t = x.shape[2]
    n_win = (t - n) // hop + 1 if t >= n else 0
    if n_win < 1:
        raise InputError(
            "data", f"{rec.signals.shape[2] / rec.fs_hz:.4g} s",
            f"recording{norm} ({rec.signals.shape[2] / fs:.4g} s) is shorter than the model window "
            f"{spec.duration_s:g} s ({n} samples at {spec.fs_hz:g} Hz)" if norm else
            f"recording is shorter than the model window {spec.duration_s:g} s ({n} samples at {spec.fs_hz:g} Hz)",
        )
    c = x.shape[1]
    if hop == n:
        w = x[:, :, : n_win * n].reshape(x.shape[0], c, n_win, n)
        w = np.ascontiguousarray(w.transpose(0, 2, 1, 3)).reshape(-1, c, n)
    else:
        starts = np.arange(n_win) * hop
        w = np.stack([x[:, :, s : s + n] for s in starts], axis=1).reshape(-1, c, n)
    # window k of a recording starts at sample k*hop of the model-rate signal: k*hop/fs_model on the
    # (possibly order-normalised) axis, which is k*hop/fs_model * (fs / fs_hz) on the recording's own clock
    start_s = np.tile(np.arange(n_win) * hop / spec.fs_hz * (fs / rec.fs_hz), x.shape[0])
    src = np.repeat(np.arange(x.shape[0]), n_win)
    return Windows(w, src, start_s, None if speeds is None else speeds[src])


def to_model_windows(
    rec: Recordings, spec: FeatureSpec, rpm: float | None = None, rpm_nominal: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``rec`` to the model rate and cut it into non-overlapping model windows.

    Returns
    -------
    windows:
        ``(M, C, spec.n_samples)`` float32 signals at ``spec.fs_hz``.
    source_index:
        ``(M,)`` index of the recording each window came from.
    """
    w = model_windows(rec, spec, rpm, rpm_nominal)
    return w.x, w.source


# ---------------------------------------------------------------------- manifests
#: Columns of a manifest CSV: ``path`` is required, the others optional (empty cells allowed).
MANIFEST_COLUMNS = ("path", "var", "fs", "fs_var", "rpm", "unit", "label")


@dataclass(frozen=True)
class ManifestEntry:
    """One row of a manifest: a recording file and how to read it.

    Attributes
    ----------
    path:
        The recording (relative paths are relative to the manifest's folder).
    var, fs_var:
        ``.mat`` variable (struct path) of the signal and of the rate.
    fs_hz:
        Sampling rate (Hz), unless ``fs_var`` names it or the file is an ``.npz``.
    rpm:
        Shaft speed (rpm), or ``None``.
    unit:
        ``m/s2`` (default) or ``g``.
    label:
        Known state H/O/I/B, or ``None``.
    row:
        Data row of the manifest (0 = the first line after the header), for error messages.
    """

    path: Path
    var: str | None = None
    fs_hz: float | None = None
    fs_var: str | None = None
    rpm: float | None = None
    unit: str = "m/s2"
    label: str | None = None
    row: int = 0

    @property
    def name(self) -> str:
        """``file`` or ``file:var``, as written to the bank's ``recording_name``."""
        return f"{self.path.name}:{self.var}" if self.var else self.path.name

    def read(self) -> Recordings:
        """Read the recording (errors name the manifest row)."""
        try:
            return read_recordings(self.path, fs_hz=self.fs_hz, var=self.var, fs_var=self.fs_var, unit=self.unit)
        except InputError as exc:
            raise InputError(f"manifest row {self.row}", str(self.path), str(exc)) from None


def _cell(v) -> str | None:
    s = "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v).strip()
    return s or None


def read_manifest(path: str | Path) -> list[ManifestEntry]:
    """Read a manifest CSV (columns :data:`MANIFEST_COLUMNS`, header required; paths relative to it)."""
    p = Path(path)
    if not p.is_file():
        raise InputError("manifest", str(p), "file not found")
    try:
        df = pd.read_csv(p, dtype=str, header=None, keep_default_na=False, skipinitialspace=True)
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise InputError("manifest", str(p), f"not a readable CSV ({' '.join(str(exc).split())[:120]})") from None
    names = [str(c).strip().lower() for c in df.iloc[0]] if len(df) else []
    df = df.iloc[1:].reset_index(drop=True)  # the header as written (pandas would rename a repeated one)
    for k, c in enumerate(names):
        if c not in MANIFEST_COLUMNS:
            near = nearest(c, MANIFEST_COLUMNS)
            raise InputError("manifest", c, "unknown column" + (f" (did you mean {near!r}?)" if near else "")
                             + f" (allowed: {', '.join(MANIFEST_COLUMNS)})")
        if c in names[:k]:
            raise InputError("manifest", c, "column given twice (which one counts would be a guess)")
    df.columns = names
    if "path" not in df.columns:
        raise InputError("manifest", str(p), "needs a 'path' column")
    if len(df) == 0:
        raise InputError("manifest", str(p), "lists no recordings")
    out = []
    seen: dict[tuple[str, str | None], int] = {}  # (resolved file, var) -> row: one recording listed once
    for i, r in enumerate(df.to_dict("records")):
        where = f"manifest row {i}"
        rel = _cell(r.get("path"))
        if rel is None:
            raise InputError(f"{where}.path", "", "is empty")
        if "\x00" in rel:  # no file system has such a name (os calls raise ValueError on it)
            raise InputError(f"{where}.path", rel, "holds a NUL character")
        f = Path(rel) if Path(rel).is_absolute() else p.parent / rel
        key = (os.path.realpath(f), _cell(r.get("var")))
        if key in seen:
            raise InputError(f"{where}.path", rel, f"lists the same recording as row {seen[key]} (each recording "
                             "once: twice would give it twice the weight in the bank)")
        seen[key] = i
        nums = {}
        for key in ("fs", "rpm"):
            v = _cell(r.get(key))
            if v is None:
                nums[key] = None
                continue
            try:
                nums[key] = float(v)
            except ValueError:
                raise InputError(f"{where}.{key}", v, "must be a number") from None
            if not (math.isfinite(nums[key]) and nums[key] > 0):
                raise InputError(f"{where}.{key}", v, "must be a positive finite number")
        unit = _cell(r.get("unit"))
        unit_name, _ = unit_factor(unit, f"{where}.unit")
        label = _cell(r.get("label"))
        if label is not None:
            label = label.upper()
            if label not in DIAGNOSTIC_LABELS:
                raise InputError(f"{where}.label", label, "unknown label (allowed: H, O, I, B)")
        out.append(ManifestEntry(f, _cell(r.get("var")), nums["fs"], _cell(r.get("fs_var")), nums["rpm"], unit_name,
                                 label, i))
    return out
