"""The posterior-bank format, declared once: the hand-off from the diagnostics to the decision layer.

A posterior bank is a table with one row per diagnosed window. Its columns (``docs/formats.md``):

Required
--------
``state``
    true state label (string), one of :attr:`BankLayout.labels`; absent only in banks of unlabelled
    recordings, which the decision layer cannot use.
``p_<label>``
    one float column per diagnostic label, in the order of the labels (:func:`prob_column`): the
    posterior, each value in [0, 1], each row summing to 1.
``defect_id``
    nullable integer (or string) id of the physical defect that produced a fault row; empty for
    healthy or unknown rows.

The labels are any non-empty set of distinct names made of letters, digits and ``_``; the default
layout is the paper's four states ``H, O, I, B`` (:data:`DIAGNOSTIC_LABELS`), so a bank written before
the version was recorded reads exactly as before. The labels are recovered from the columns alone
(:func:`labels_from_columns`), in column order.

Optional columns are listed in :data:`OPTIONAL_COLUMNS` with their dtype and meaning; any other
column is kept by readers and ignored.

Version
-------
:data:`SCHEMA_VERSION` is stored as Parquet key-value metadata under :data:`VERSION_KEY` and, in
CSV files (which have no metadata), as a constant column ``schema_version``. A bank without either
is version 1 (four labels, as before versions were written).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from cbm_common.atomic import atomic_output
from cbm_common.errors import InputError
from cbm_common.labels import DIAGNOSTIC_LABELS

__all__ = [
    "OPTIONAL_COLUMNS",
    "PROB_PREFIX",
    "SCHEMA_VERSION",
    "UNKNOWN_LABEL",
    "VERSION_COLUMN",
    "VERSION_KEY",
    "BANK_SUFFIXES",
    "BankLayout",
    "check_labels",
    "labels_from_columns",
    "prob_column",
    "read_bank_table",
    "required_columns",
    "write_bank_table",
]

#: File types of a bank, chosen by extension.
BANK_SUFFIXES = (".csv", ".parquet", ".pq")

#: Version of the bank format written by this code (1: implicit, four labels; 2: any labels, versioned).
SCHEMA_VERSION = 2
#: Parquet key-value metadata key holding the version (bytes of the decimal number).
VERSION_KEY = b"cbm_bank_schema_version"
#: The CSV column holding the version (constant on every row).
VERSION_COLUMN = "schema_version"
#: Prefix of the posterior columns.
PROB_PREFIX = "p_"
#: ``pred`` of a row whose out-of-distribution score exceeds the ``--reject`` threshold.
UNKNOWN_LABEL = "unknown"

_LABEL_RE = re.compile(r"^[A-Za-z0-9_]+$")

#: Optional columns: name -> (pandas dtype, meaning). Writers use these names and dtypes.
OPTIONAL_COLUMNS: dict[str, tuple[str, str]] = {
    "pred": ("string", "point estimate argmax_s p_s (eq. 12), or 'unknown' when rejected as out of distribution"),
    "entropy": ("float64", "predictive entropy H[p] in nats"),
    "expected_entropy": ("float64", "mean per-pass entropy in nats (aleatoric part)"),
    "mutual_info": ("float64", "entropy - expected_entropy >= 0 in nats (epistemic part)"),
    "method": ("string", "mc_dropout, temperature, ensemble or deterministic"),
    "n_passes": ("int64", "MC passes K or ensemble members M; 1 for deterministic methods"),
    "recording": ("int64", "index of the source recording (several rows per long recording)"),
    "recording_name": ("string", "file (and variable) of the source recording"),
    "window_start_s": ("float64", "start of the window in the source recording, seconds"),
    "unit": ("string", "unit of the source recording before conversion to m/s^2 (m/s2 or g)"),
    "rpm": ("float64", "shaft speed of the source recording in rpm, when given"),
    "ood_score": ("float64", "out-of-distribution score: the larger of ood_features and ood_spectrum (1 = the "
                             "99th percentile of held-out in-domain windows)"),
    "ood_features": ("float64", "nearest-neighbour distance of the window's network features (penultimate layer "
                                "and input) from the training windows, calibrated as ood_score"),
    "ood_spectrum": ("float64", "nearest-neighbour distance of the window's raw band spectrum from the training "
                                "windows', calibrated as ood_score"),
    VERSION_COLUMN: ("int64", "bank format version (CSV only; Parquet keeps it in the file metadata)"),
}


def prob_column(label: str) -> str:
    """The posterior column of ``label`` (``"O"`` -> ``"p_O"``)."""
    return f"{PROB_PREFIX}{label}"


def check_labels(labels: Iterable[str], field: str = "labels") -> tuple[str, ...]:
    """Validate diagnostic labels (non-empty, distinct, letters/digits/_) and return them as a tuple."""
    if isinstance(labels, (str, bytes)) or not isinstance(labels, Iterable):
        raise InputError(field, labels, "must be a list of label names")
    out = tuple(labels)
    for v in out:
        if not isinstance(v, str):
            raise InputError(field, v, "a label is a name (a string of letters, digits and _)")
    if not out:
        raise InputError(field, [], "need at least one label")
    for v in out:
        if not _LABEL_RE.match(v) or v == UNKNOWN_LABEL:
            raise InputError(field, v, "a label is made of letters, digits and _ (and is not 'unknown')")
    if len(set(out)) != len(out):
        raise InputError(field, list(out), "labels must be distinct")
    return out


def labels_from_columns(columns: Iterable[str]) -> tuple[str, ...]:
    """The labels of a bank, in column order, from its ``p_<label>`` columns.

    Columns that merely start with ``p_`` but are not posteriors do not exist in the format, so
    every ``p_*`` column is a label. Raises :class:`InputError` if there is none.
    """
    labels = tuple(c[len(PROB_PREFIX):] for c in map(str, columns) if c.startswith(PROB_PREFIX))
    if not labels:
        raise InputError("bank", list(columns)[:8], f"no posterior columns ({PROB_PREFIX}<label>)")
    return check_labels(labels, "bank")


def required_columns(labels: Sequence[str] = DIAGNOSTIC_LABELS) -> tuple[str, ...]:
    """``("state", "p_<l1>", ..., "defect_id")`` for the given labels."""
    return ("state", *(prob_column(v) for v in check_labels(labels)), "defect_id")


@dataclass(frozen=True)
class BankLayout:
    """The column layout of one bank: its labels and the columns derived from them.

    Attributes
    ----------
    labels:
        Diagnostic labels in posterior-column order (default: H, O, I, B).
    """

    labels: tuple[str, ...] = DIAGNOSTIC_LABELS

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", check_labels(self.labels))

    @property
    def prob_columns(self) -> tuple[str, ...]:
        """``p_<label>`` for every label, in order."""
        return tuple(prob_column(v) for v in self.labels)

    @property
    def required(self) -> tuple[str, ...]:
        """The required columns in order: ``state``, the posteriors, ``defect_id``."""
        return required_columns(self.labels)

    @classmethod
    def from_columns(cls, columns: Iterable[str]) -> BankLayout:
        """The layout of an existing table (labels from its ``p_*`` columns)."""
        return cls(labels_from_columns(columns))


def write_bank_table(frame: pd.DataFrame, path: str | Path, field: str = "out") -> Path:
    """Write a bank table atomically as CSV or Parquet (by extension) with :data:`SCHEMA_VERSION`.

    The one writer of the format: the diagnostics and the decision layer both call it. ``field`` names
    the output in errors (``--out`` at the command line).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in BANK_SUFFIXES:
        raise InputError(field, str(p), "unknown extension (use .csv or .parquet)")
    BankLayout.from_columns(frame.columns)  # at least one p_<label> column with a valid label
    frame = frame.drop(columns=[VERSION_COLUMN], errors="ignore")
    with atomic_output(p, field) as tmp:
        if suffix == ".csv":
            frame.assign(**{VERSION_COLUMN: SCHEMA_VERSION}).to_csv(tmp, index=False)
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(frame, preserve_index=False)
            meta = dict(table.schema.metadata or {})
            meta[VERSION_KEY] = str(SCHEMA_VERSION).encode()
            pq.write_table(table.replace_schema_metadata(meta), tmp)
    return p


def read_bank_table(path: str | Path, field: str = "bank") -> tuple[pd.DataFrame, int]:
    """Read a bank file: ``(table without the version column, format version)``.

    A missing file, an unknown extension, an unreadable file or a version this code does not know
    (``schema_version`` 99, or not an integer) raise :class:`InputError` naming ``field``. Files
    without a version are version 1.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(field, str(p), "file not found")
    suffix = p.suffix.lower()
    if suffix not in BANK_SUFFIXES:
        raise InputError(field, str(p), "unknown extension (use .csv or .parquet)")
    try:
        if suffix == ".csv":
            df = pd.read_csv(p, dtype={"state": "string", "defect_id": "string"}, keep_default_na=True)
            raw = df[VERSION_COLUMN].dropna().unique().tolist() if VERSION_COLUMN in df.columns else [1]
        else:
            import pyarrow.parquet as pq

            meta = pq.read_schema(p).metadata or {}
            df = pd.read_parquet(p)
            raw = [meta[VERSION_KEY].decode(errors="replace")] if VERSION_KEY in meta else [1]
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError) as exc:
        raise InputError(field, str(p), f"cannot read: {' '.join(str(exc).split())}") from None
    try:
        versions = {int(str(v).strip()) for v in raw}
    except ValueError:
        raise InputError(f"{field}.{VERSION_COLUMN}", raw[:3], "must be an integer") from None
    if len(versions) != 1 or not 1 <= next(iter(versions)) <= SCHEMA_VERSION:
        raise InputError(f"{field}.{VERSION_COLUMN}", sorted(versions)[:3],
                         f"unsupported bank format version (this code reads 1..{SCHEMA_VERSION})")
    return df.drop(columns=[VERSION_COLUMN], errors="ignore"), next(iter(versions))
