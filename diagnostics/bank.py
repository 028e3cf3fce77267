"""Writing posterior banks, the hand-off from diagnostics to the decision layer.

The layout is the one :mod:`cbm_pomdp.bank` reads (``docs/formats.md``); it is written here without
importing :mod:`cbm_pomdp` (a later stage). One row per diagnosed window:

===================  ========  ==========================================================
column               type      meaning
===================  ========  ==========================================================
state                str       true state H/O/I/B (only when known)
p_H, p_O, p_I, p_B   float64   posterior (eq. 11), each in [0, 1], rows sum to 1
defect_id            Int64     simulator defect id; empty (NA) for healthy / unknown rows
pred                 str       point estimate, eq. (12)
entropy              float64   predictive entropy H[p] (nats)
expected_entropy     float64   mean per-pass entropy (nats)
mutual_info          float64   H[p] - expected_entropy >= 0 (nats)
method               str       mc_dropout / temperature / ensemble / deterministic
n_passes             int       K (MC passes) or M (members); 1 for deterministic methods
recording            int       index of the source recording (several rows per long recording)
...                            per-signal metadata of the source (defect_type, width, position,
                               speed, ...), as stored in the simulator's signal bank
===================  ========  ==========================================================

The decision layer uses ``state``, ``p_*`` and ``defect_id`` and keeps the rest as extra columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cbm_common import InputError, atomic_output
from diagnostics.ingest import CLASS_NAMES
from diagnostics.uncertainty import Posterior

__all__ = ["BANK_SCHEMA_COLUMNS", "PROB_COLUMNS", "bank_frame", "write_bank"]

PROB_COLUMNS = ("p_H", "p_O", "p_I", "p_B")
BANK_SCHEMA_COLUMNS = ("state", *PROB_COLUMNS, "defect_id", "pred", "entropy", "expected_entropy",
                       "mutual_info", "method", "n_passes", "recording")


def bank_frame(
    post: Posterior,
    labels: np.ndarray | None = None,
    defect_ids: np.ndarray | None = None,
    recording: np.ndarray | None = None,
    meta: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """Assemble the bank table of ``post`` (``N`` rows; see the module docstring).

    Parameters
    ----------
    labels:
        ``(N,)`` true class indices 0..3, or ``None`` (no ``state`` column).
    defect_ids:
        ``(N,)`` ints, negative = no defect; or ``None`` (an all-empty ``defect_id`` column).
    recording:
        ``(N,)`` source-recording index (default ``0..N-1``).
    meta:
        ``N``-row metadata appended as further columns (names clashing with the schema are skipped).
    """
    p = np.asarray(post.probs, dtype=np.float64)
    p = np.clip(p, 0.0, 1.0)
    p = p / p.sum(axis=1, keepdims=True)
    n = p.shape[0]
    df = pd.DataFrame()
    if labels is not None:
        lab = np.asarray(labels, dtype=np.int64)
        df["state"] = pd.array([CLASS_NAMES[s] for s in lab], dtype="string")
    for j, c in enumerate(PROB_COLUMNS):
        df[c] = p[:, j]
    if defect_ids is None:
        df["defect_id"] = pd.array([pd.NA] * n, dtype="Int64")
    else:
        ids = np.asarray(defect_ids, dtype=np.int64)
        df["defect_id"] = pd.array(np.where(ids >= 0, ids, 0), dtype="Int64").copy()
        df.loc[ids < 0, "defect_id"] = pd.NA
    df["pred"] = pd.array([CLASS_NAMES[s] for s in np.argmax(p, axis=1)], dtype="string")
    df["entropy"] = np.asarray(post.entropy, dtype=np.float64)
    df["expected_entropy"] = np.asarray(post.expected_entropy, dtype=np.float64)
    df["mutual_info"] = np.asarray(post.mutual_info, dtype=np.float64)
    df["method"] = post.method
    df["n_passes"] = int(post.n_samples)
    df["recording"] = np.arange(n) if recording is None else np.asarray(recording, dtype=np.int64)
    if meta is not None:
        if len(meta) != n:
            raise InputError("meta", len(meta), f"needs one row per bank row ({n})")
        for c in meta.columns:
            if c not in df.columns:
                col = meta[c].to_numpy()
                df[c] = pd.array(col.astype(str), dtype="string") if col.dtype.kind in "OUS" else col
    return df


def write_bank(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write ``frame`` atomically as CSV (``.csv``) or Parquet (``.parquet``/``.pq``)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq"):
        raise InputError("--out", str(p), "unknown extension (use .csv or .parquet)")
    with atomic_output(p, "--out") as tmp:
        if suffix == ".csv":
            frame.to_csv(tmp, index=False)
        else:
            frame.to_parquet(tmp, index=False)
    return p
