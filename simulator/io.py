"""Signal bank files (``.npz``): the hand-off from the simulator to the diagnostics.

One uncompressed NumPy ``.npz`` archive, readable with ``np.load(path, allow_pickle=False)``
(no object arrays). Keys (N signals, T samples per axis):

=================  ==================  ======================================================
key                dtype, shape        meaning
=================  ==================  ======================================================
schema_version     int64, ()           format version (:data:`SCHEMA_VERSION`)
signals            float32, (N, C, T)  accelerations in m/s²: C = 2 (a_x, a_y; channel 0 = x) or
                                       C = 1 (a_x alone; the header then says ``"channels": ["a_x"]``)
fs                 float64, ()         sampling rate in Hz
labels             <U1, (N,)           state label: ``H``, ``O``, ``I`` or ``B``
defect             <U5, (N,)           ``none``, ``outer``, ``inner`` or ``ball``
width_mm           float64, (N,)       dent width in mm (0 for healthy)
position_deg       float64, (N,)       dent position in degrees, −90° = mean load direction
depth_m            float64, (N,)       effective dent depth in m (0 for healthy)
defect_id          int64, (N,)         defect identity, shared by a defect's signals, −1 healthy
speed_rpm          float64, (N,)       drawn shaft speed
load_x_n, load_y_n float64, (N,)       drawn external loads in N
seed               int64, (N,)         per-signal seed: ``simulate_signal(defect, seed=...)``
                                       with the header's bearing/operation reproduces the row
severity           float64, (N,)       optional (``severity_range`` datasets): fault RMS over the RMS
                                       of the same signal without the dent (1 for healthy)
header             <U…, ()             JSON: protocol, root seed, bearing and operation tables
=================  ==================  ======================================================
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError, atomic_output
from cbm_common.labels import DIAGNOSTIC_LABELS

__all__ = ["SCHEMA_VERSION", "SignalBank", "load_signals"]

SCHEMA_VERSION = 1

_STR_COLUMNS = {"labels": "<U1", "defect": "<U5"}
_INT_COLUMNS = ("defect_id", "seed")
_FLOAT_COLUMNS = ("width_mm", "position_deg", "depth_m", "speed_rpm", "load_x_n", "load_y_n")
#: Optional float columns: written when the metadata has them, read when the file has them.
_OPTIONAL_FLOAT_COLUMNS = ("severity",)
_KEYS = ("schema_version", "signals", "fs", "header", *_STR_COLUMNS, *_INT_COLUMNS, *_FLOAT_COLUMNS)


@dataclass(frozen=True)
class SignalBank:
    """Simulated (or loaded) signals with their per-signal metadata.

    Attributes
    ----------
    signals : (N, C, T) float32
        Accelerations a_x, a_y (C = 2) or a_x (C = 1), in m/s².
    fs_hz : float
        Sampling rate (Hz).
    meta : pandas.DataFrame
        N rows; columns ``label, defect, width_mm, position_deg, depth_m, defect_id, speed_rpm,
        load_x_n, load_y_n, seed``.
    header : dict
        ``protocol``, ``root_seed``, ``bearing`` and ``operation`` tables.
    """

    signals: np.ndarray
    fs_hz: float
    meta: pd.DataFrame
    header: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.signals.shape[0])

    @property
    def labels(self) -> np.ndarray:
        """State labels H/O/I/B, shape (N,)."""
        return self.meta["label"].to_numpy(dtype="<U1")

    def write(self, path: str | os.PathLike) -> Path:
        """Write the bank atomically to ``path`` (``.npz``); returns the path."""
        m = self.meta
        arrays = {
            "schema_version": np.int64(SCHEMA_VERSION),
            "signals": np.ascontiguousarray(self.signals, dtype=np.float32),
            "fs": np.float64(self.fs_hz),
            "header": np.str_(json.dumps(self.header, sort_keys=True)),
            "labels": m["label"].to_numpy(dtype="<U1"),
            "defect": m["defect"].to_numpy(dtype="<U5"),
        }
        for c in _INT_COLUMNS:
            arrays[c] = m[c].to_numpy(dtype=np.int64)
        for c in _FLOAT_COLUMNS:
            arrays[c] = m[c].to_numpy(dtype=np.float64)
        for c in _OPTIONAL_FLOAT_COLUMNS:
            if c in m.columns:
                arrays[c] = m[c].to_numpy(dtype=np.float64)
        with atomic_output(path, "out") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        return Path(path)


def load_signals(path: str | os.PathLike) -> SignalBank:
    """Read and validate a signal bank written by :meth:`SignalBank.write`.

    Raises :class:`InputError` for a missing file, a file that is not such an archive, a schema
    version this code does not know, missing keys or inconsistent shapes.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("signals", str(p), "file not found")
    if not zipfile.is_zipfile(p):  # else numpy guesses "pickled data", which misleads
        raise InputError("signals", str(p), "not an .npz archive (not a zip file)")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (ValueError, OSError) as exc:
        raise InputError("signals", str(p), f"not a readable .npz signal bank ({exc})") from None
    missing = [k for k in _KEYS if k not in data]
    if missing:
        raise InputError("signals", str(p), f"missing keys: {', '.join(missing)}")
    if data["schema_version"].shape != () or data["schema_version"].dtype.kind not in "iu":
        raise InputError("signals.schema_version", str(data["schema_version"])[:20], "must be an integer")
    version = int(data["schema_version"])
    if version != SCHEMA_VERSION:
        raise InputError("signals.schema_version", version, f"unsupported (this code reads {SCHEMA_VERSION})")
    sig = data["signals"]
    if sig.ndim != 3 or sig.shape[1] not in (1, 2) or sig.dtype != np.float32:
        raise InputError("signals.signals", f"{sig.dtype}{sig.shape}", "must be float32 of shape (N, C, T), C = 1 or 2")
    n = sig.shape[0]
    finite = np.isfinite(sig).all(axis=(1, 2))
    if not finite.all():  # a NaN or inf sample would pass every later step until training refuses it
        raise InputError("signals.signals", str(p), f"signal {int(np.argmin(finite))} holds a non-finite sample "
                         "(NaN or inf)")
    for k in (*_STR_COLUMNS, *_INT_COLUMNS, *_FLOAT_COLUMNS):
        if data[k].shape != (n,):
            raise InputError(f"signals.{k}", data[k].shape, f"must have shape ({n},)")
    bad = set(np.unique(data["labels"])) - set(DIAGNOSTIC_LABELS)
    if bad:
        raise InputError("signals.labels", sorted(bad), "labels must be H, O, I or B")
    fs_arr = data["fs"]
    if fs_arr.shape != () or fs_arr.dtype.kind not in "fiu":
        raise InputError("signals.fs", f"{fs_arr.dtype}{fs_arr.shape}", "must be one real number (Hz)")
    fs = float(fs_arr)
    if not (np.isfinite(fs) and fs > 0):
        raise InputError("signals.fs", fs, "must be a positive finite number (Hz)")
    meta = pd.DataFrame({"label": data["labels"].astype(str), "defect": data["defect"].astype(str)})
    for k in (*_FLOAT_COLUMNS, *_INT_COLUMNS):
        meta[k] = data[k]
    from simulator.signal import META_COLUMNS

    optional = [k for k in _OPTIONAL_FLOAT_COLUMNS if k in data]
    for k in optional:
        if data[k].shape != (n,) or data[k].dtype.kind != "f":
            raise InputError(f"signals.{k}", f"{data[k].dtype}{data[k].shape}", f"must be float of shape ({n},)")
        meta[k] = data[k]
    meta = meta[list(META_COLUMNS) + optional]
    try:
        header = json.loads(str(data["header"]))
    except json.JSONDecodeError:
        raise InputError("signals.header", str(data["header"])[:40], "not valid JSON") from None
    if not isinstance(header, dict):
        raise InputError("signals.header", str(data["header"])[:40], "must be a JSON object")
    return SignalBank(sig, fs, meta, header)
