"""Writing posterior banks, the hand-off from diagnostics to the decision layer.

The format (columns, dtypes, version) is declared once in :mod:`cbm_common.bank_format` and
documented in ``docs/formats.md``; this module assembles a bank from a posterior and writes it,
without importing :mod:`cbm_pomdp` (a later stage). One row per diagnosed window: ``state`` (when
known), one ``p_<label>`` column per model label, ``defect_id``, then the optional columns of
:data:`cbm_common.bank_format.OPTIONAL_COLUMNS` and any per-signal metadata of the source.

The version is written as Parquet key-value metadata or, in CSV, as a constant ``schema_version``
column (:func:`write_bank`); :func:`read_bank_version` reads it back (1 when absent).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from cbm_common import InputError
from cbm_common.bank_format import (
    BANK_SUFFIXES,
    OPTIONAL_COLUMNS,
    UNKNOWN_LABEL,
    BankLayout,
    read_bank_table,
    write_bank_table,
)
from cbm_common.labels import DIAGNOSTIC_LABELS
from diagnostics.uncertainty import Posterior

__all__ = ["BANK_SUFFIXES", "bank_frame", "read_bank_version", "write_bank"]



def _state_names(states: np.ndarray, labels: tuple[str, ...]) -> pd.arrays.StringArray:
    s = np.asarray(states)
    if s.dtype.kind in "iu":
        if s.size and (s.min() < 0 or s.max() >= len(labels)):
            raise InputError("labels", int(s.max()), f"class index must lie in 0..{len(labels) - 1}")
        names = [labels[i] for i in s]
    else:
        names = [str(v) for v in s]
        bad = sorted(set(names) - set(labels))
        if bad:
            raise InputError("labels", bad[0], f"not a label of the model ({', '.join(labels)})")
    return pd.array(names, dtype="string")


def bank_frame(
    post: Posterior,
    labels: np.ndarray | None = None,
    defect_ids: np.ndarray | None = None,
    recording: np.ndarray | None = None,
    meta: pd.DataFrame | None = None,
    classes: Sequence[str] = DIAGNOSTIC_LABELS,
    ood_score: np.ndarray | None = None,
    reject: float | None = None,
) -> pd.DataFrame:
    """Assemble the bank table of ``post`` (``N`` rows; see the module docstring).

    Parameters
    ----------
    post:
        Posterior over ``classes`` (``post.probs`` is ``(N, len(classes))``).
    labels:
        ``(N,)`` true states, as indices into ``classes`` or as label strings; ``None``: no
        ``state`` column.
    defect_ids:
        ``(N,)`` ints, negative = no defect; or ``None`` (an all-empty ``defect_id`` column).
    recording:
        ``(N,)`` source-recording index (default ``0..N-1``).
    meta:
        ``N``-row metadata appended as further columns (names clashing with the schema are skipped).
    classes:
        The model's labels, in posterior-column order (default H, O, I, B).
    ood_score:
        ``(N,)`` out-of-distribution scores (column ``ood_score``), or ``None``.
    reject:
        With ``ood_score``: rows scoring above it get ``pred = "unknown"``.
    """
    layout = BankLayout(tuple(classes))
    p = np.asarray(post.probs, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != len(layout.labels):
        raise InputError("posterior", p.shape, f"needs one column per label ({', '.join(layout.labels)})")
    p = np.clip(p, 0.0, 1.0)
    p = p / p.sum(axis=1, keepdims=True)
    n = p.shape[0]
    df = pd.DataFrame()
    if labels is not None:
        df["state"] = _state_names(labels, layout.labels)
    for j, c in enumerate(layout.prob_columns):
        df[c] = p[:, j]
    if defect_ids is None:
        df["defect_id"] = pd.array([pd.NA] * n, dtype="Int64")
    else:
        ids = np.asarray(defect_ids, dtype=np.int64)
        df["defect_id"] = pd.array(np.where(ids >= 0, ids, 0), dtype="Int64").copy()
        df.loc[ids < 0, "defect_id"] = pd.NA
    pred = np.array([layout.labels[s] for s in np.argmax(p, axis=1)], dtype=object)
    if ood_score is not None:
        score = np.asarray(ood_score, dtype=np.float64)
        if score.shape != (n,):
            raise InputError("ood_score", score.shape, f"needs one score per row ({n})")
        if reject is not None:
            pred[score > float(reject)] = UNKNOWN_LABEL
    df["pred"] = pd.array(pred.tolist(), dtype="string")
    df["entropy"] = np.asarray(post.entropy, dtype=np.float64)
    df["expected_entropy"] = np.asarray(post.expected_entropy, dtype=np.float64)
    df["mutual_info"] = np.asarray(post.mutual_info, dtype=np.float64)
    df["method"] = post.method
    df["n_passes"] = int(post.n_samples)
    df["recording"] = np.arange(n) if recording is None else np.asarray(recording, dtype=np.int64)
    if ood_score is not None:
        df["ood_score"] = score
    if meta is not None:
        if len(meta) != n:
            raise InputError("meta", len(meta), f"needs one row per bank row ({n})")
        for c in meta.columns:
            if c not in df.columns:
                col = meta[c].to_numpy()
                df[c] = pd.array(col.astype(str), dtype="string") if col.dtype.kind in "OUS" else col
    for c in df.columns:  # the declared dtypes of the optional columns
        if c in OPTIONAL_COLUMNS and c != "n_passes":
            df[c] = df[c].astype(OPTIONAL_COLUMNS[c][0])
    return df


def write_bank(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write ``frame`` atomically as CSV (``.csv``) or Parquet (``.parquet``/``.pq``), with its version
    (:func:`cbm_common.bank_format.write_bank_table`)."""
    return write_bank_table(frame, path, "out")


def read_bank_version(path: str | Path) -> int:
    """The format version of a bank file (1 for banks written before versions were recorded)."""
    return read_bank_table(path)[1]
