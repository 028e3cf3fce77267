"""The maintenance-log format: one row per asset and step, read into EM histories (``docs/fitting.md``).

A log is a CSV (or Parquet) table; every value is text in a CSV, an empty cell means "nothing".

=============== ======== ===============================================================================
column          required meaning
=============== ======== ===============================================================================
``asset``       yes      id of the asset (a position in the plant: pump P-101); any non-empty text
``cycle``       no       number of the component in that position (1, 2, ...); without the column,
                         rows are read in file order per asset and a new cycle starts after every
                         replacement row
``step``        yes      step since the installation of the current component: 1, 2, ... (no gaps,
                         no duplicates within a cycle)
``label``       no       the observation of the step: one of the config's labels (empty: not recorded)
``p_<label>``   no       instead of ``label``: a posterior over the labels (one column per label, each
                         in [0, 1], a row summing to 1; all empty: not recorded)
``inspection``  no       empty (no inspection), ``clean`` or ``defect`` (the inspection reported one)
``replacement`` no       empty, ``preventive`` (the cycle ends, the state unknown) or ``corrective``
                         (a failure: the cycle ends)
``cause``       no       free text, or a state name: on a corrective row the failed state (the failure
                         mode), on a preventive row the state found at the replacement (a teardown)
=============== ======== ===============================================================================

Rules (the timing of a step, ``docs/general-model.md``): a corrective row has no observation and no
inspection; a reported defect is replaced in the same step (``inspection = defect`` needs
``replacement = preventive``); a replacement is the last step of its cycle; a cycle without a
replacement is an asset still running when the log ends (right-censored), which only the asset's last
cycle can be. A state name in ``cause`` is evidence (the exact state of that step); any other text is
kept as a note. Every violation is an :class:`~cbm_common.InputError` naming the row as in the file
(the header is row 1, so the first data row is row 2; Parquet rows are counted the same way) and the
column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError, atomic_output, spawn
from cbm_common.bank_format import PROB_PREFIX, prob_column
from cbm_common.errors import nearest
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import SUM_TOL
from cbm_pomdp.observe.estimation import CLEAN, DEFECT, FAILED_ANY, NO_INSPECTION, Histories
from cbm_pomdp.observe.observation import ObservationModel

__all__ = ["LOG_COLUMNS", "MaintenanceLog", "parse_logs", "read_logs", "simulate_logs", "write_logs"]

#: The columns of the format (besides the ``p_<label>`` posteriors).
LOG_COLUMNS = ("asset", "cycle", "step", "label", "inspection", "replacement", "cause")
INSPECTIONS = ("", "clean", "defect")
REPLACEMENTS = ("", "preventive", "corrective")
#: The largest step or cycle number (more than any history; an integer of 64 bits holds it exactly).
MAX_INDEX = 2**31 - 1
#: How a cycle ends: a failure, a preventive replacement (censored), or still running (right-censored).
ENDS = ("corrective", "preventive", "running")


@dataclass(frozen=True, eq=False)
class MaintenanceLog:
    """A validated log as EM histories, one cycle per row.

    Attributes
    ----------
    histories:
        The cycles' evidence (:class:`~cbm_pomdp.observe.estimation.Histories`, canonical state indices).
    asset:
        ``(N,)`` index of each cycle's asset into :attr:`assets`.
    assets:
        The asset ids, in order of first appearance.
    cycle:
        ``(N,)`` the cycle number of each cycle.
    end:
        ``(N,)`` how each cycle ends: an index into :data:`ENDS`.
    rows:
        ``(N, T)`` the file row (header = row 1) of each step, ``-1`` past the cycle's end.
    source:
        The file name (or ``"logs"``).
    """

    histories: Histories
    asset: np.ndarray
    assets: tuple[str, ...]
    cycle: np.ndarray
    end: np.ndarray
    rows: np.ndarray
    source: str = "logs"

    @property
    def n_assets(self) -> int:
        return len(self.assets)

    @property
    def n_cycles(self) -> int:
        return self.histories.n_cycles

    @property
    def n_steps(self) -> int:
        return self.histories.n_steps

    def censoring(self) -> dict[str, int]:
        """Cycles by how they end: ``corrective`` (failures), ``preventive`` (censored at a
        replacement; ``defect`` of them after a reported defect), ``running`` (right-censored)."""
        out = {k: int(np.sum(self.end == i)) for i, k in enumerate(ENDS)}
        h = self.histories
        last = h.length - 1
        out["defect"] = int(np.sum(h.inspection[np.arange(h.n_cycles), last] == DEFECT))
        return out


def _where(source: str, row: int, column: str) -> str:
    return f"{source} row {row} (header = row 1), column {column!r}"


def _text(frame: pd.DataFrame, col: str) -> np.ndarray:
    """A column as stripped text, missing values as ``""``."""
    if col not in frame:
        return np.full(len(frame), "", dtype=object)
    vals = frame[col].to_numpy(dtype=object)
    out = np.empty(len(vals), dtype=object)
    for i, v in enumerate(vals):
        if v is None or (isinstance(v, float) and np.isnan(v)) or v is pd.NA:
            out[i] = ""
        elif isinstance(v, (float, np.floating)) and float(v).is_integer():
            out[i] = str(int(v))
        else:
            out[i] = str(v).strip()
    return out


def _integers(text: np.ndarray, source: str, col: str) -> np.ndarray:
    out = np.empty(len(text), dtype=np.int64)
    for i, v in enumerate(text):
        try:
            x = float(v)
        except ValueError:
            x = np.nan
        if not (np.isfinite(x) and x.is_integer() and 1 <= x <= MAX_INDEX):
            raise InputError(_where(source, i + 2, col), v, f"must be an integer in [1, {MAX_INDEX:,}]")
        out[i] = int(x)
    return out


def _observations(frame: pd.DataFrame, observation: ObservationModel, labels: tuple[str, ...],
                  source: str) -> np.ndarray:
    """``(R,)`` the symbol of each row (``-1``: not recorded), from ``label`` or the posteriors."""
    pcols = [c for c in frame.columns if str(c).startswith(PROB_PREFIX)]
    n = len(frame)
    if "label" in frame and pcols:
        raise InputError(_where(source, 1, pcols[0]), pcols[0], "give either a label column or posterior "
                         "columns, not both")
    post = np.full((n, len(labels)), np.nan)
    if pcols:
        want = [prob_column(v) for v in labels]
        for c in pcols:
            if c not in want:
                raise InputError(_where(source, 1, c), c, f"not a label's posterior (columns: {', '.join(want)})")
        miss = [c for c in want if c not in pcols]
        if miss:
            raise InputError(_where(source, 1, miss[0]), None, "missing posterior column (every label needs one)")
        for k, c in enumerate(want):
            text = _text(frame, c)
            for i, v in enumerate(text):
                if v == "":
                    continue
                try:
                    x = float(v)
                except ValueError:
                    x = np.nan
                if not (np.isfinite(x) and -SUM_TOL <= x <= 1 + SUM_TOL):
                    raise InputError(_where(source, i + 2, c), v, "must be a probability in [0, 1]")
                post[i, k] = x
        given = ~np.isnan(post)
        part = given.any(axis=1) & ~given.all(axis=1)
        if part.any():
            i = int(np.flatnonzero(part)[0])
            k = int(np.flatnonzero(~given[i])[0])
            raise InputError(_where(source, i + 2, want[k]), "", "a posterior needs every label's column "
                             "(or none, when the observation was not recorded)")
        full = given.all(axis=1)
        sums = post[full].sum(axis=1)
        bad = np.abs(sums - 1.0) > SUM_TOL
        if bad.any():
            i = int(np.flatnonzero(full)[np.flatnonzero(bad)[0]])
            raise InputError(_where(source, i + 2, want[0]), post[i].tolist(),
                             f"the posterior must sum to 1 (sums to {post[i].sum():.8g})")
    elif "label" in frame:
        text = _text(frame, "label")
        for i, v in enumerate(text):
            if v == "":
                continue
            if v not in labels:
                raise InputError(_where(source, i + 2, "label"), v, f"unknown label (labels: {', '.join(labels)})")
            post[i] = 0.0
            post[i, labels.index(v)] = 1.0
    obs = np.full(n, -1, dtype=np.int64)
    full = ~np.isnan(post).any(axis=1)
    if full.any():
        p = post[full] / post[full].sum(axis=1, keepdims=True)
        obs[full] = observation.encode(p) if observation.kind != "matrix" or observation.n_obs == 1 else \
            np.argmax(p, axis=1)
    return obs


def parse_logs(frame: pd.DataFrame, problem: CBMProblem, observation: ObservationModel,
               source: str = "logs", labels: Sequence[str] | None = None) -> MaintenanceLog:
    """Validate a log table (module docstring) and turn it into histories over ``problem``'s states.

    ``observation`` gives the labels and the symbols (its encoder turns a posterior, or a label read
    as a one-hot posterior, into a symbol; a confusion matrix's symbol is the label). ``labels``: the
    case's labels (default ``observation.label_names``; a config without monitoring has ``("none",)``)."""
    labs = tuple(observation.label_names if labels is None else labels)
    if not isinstance(frame, pd.DataFrame) or len(frame) == 0:
        raise InputError(source, "empty", "a log needs a header and at least one row")
    cols = [str(c).strip() for c in frame.columns]
    frame = frame.set_axis(cols, axis=1).reset_index(drop=True)
    for c in cols:
        if c not in LOG_COLUMNS and not c.startswith(PROB_PREFIX):
            near = nearest(c, [*LOG_COLUMNS, *(prob_column(v) for v in labs)])
            hint = f"the nearest known column is {near!r}; " if near else ""
            raise InputError(_where(source, 1, c), c, f"unknown column ({hint}columns: {', '.join(LOG_COLUMNS)}, "
                             f"{PROB_PREFIX}<label>)")
    dup = next((c for k, c in enumerate(cols) if c in cols[:k]), None)
    if dup is not None:
        raise InputError(_where(source, 1, dup), dup, "column given twice (which one would count is ambiguous)")
    for c in ("asset", "step"):
        if c not in cols:
            raise InputError(_where(source, 1, c), None, "missing required column")
    n = len(frame)
    asset = _text(frame, "asset")
    empty = np.flatnonzero(asset == "")
    if empty.size:
        raise InputError(_where(source, int(empty[0]) + 2, "asset"), "", "needs an asset id")
    step = _integers(_text(frame, "step"), source, "step")
    insp_t, repl_t, cause = (_text(frame, c) for c in ("inspection", "replacement", "cause"))
    for col, text, allowed in (("inspection", insp_t, INSPECTIONS), ("replacement", repl_t, REPLACEMENTS)):
        bad = np.flatnonzero(~np.isin(text, allowed))
        if bad.size:
            i = int(bad[0])
            raise InputError(_where(source, i + 2, col), text[i], f"must be empty or one of {', '.join(allowed[1:])}")
    obs = _observations(frame, observation, labs, source)
    m = problem.n_alive
    states = problem.states
    corrective, preventive = repl_t == "corrective", repl_t == "preventive"
    revealed = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        r, c = i + 2, cause[i]
        named = states.index(c) if c in states else -1
        if corrective[i]:
            if obs[i] >= 0:
                col = "label" if "label" in frame else prob_column(labs[0])
                raise InputError(_where(source, r, col), "observation", "a corrective row (a failure) has no "
                                 "observation: the failure is seen instead")
            if insp_t[i]:
                raise InputError(_where(source, r, "inspection"), insp_t[i], "a corrective row (a failure) has "
                                 "no inspection")
            if 0 <= named < m:
                raise InputError(_where(source, r, "cause"), c, f"a failure's cause is a failed state "
                                 f"({', '.join(problem.failed)}), not a working one")
            revealed[i] = named if named >= m else FAILED_ANY
        else:
            if named >= m:
                raise InputError(_where(source, r, "cause"), c, "a failed state is a corrective replacement")
            if named >= 0 and not preventive[i]:
                raise InputError(_where(source, r, "cause"), c, "a state name in cause is the state found at a "
                                 "replacement: this row has none")
            if insp_t[i] == "defect" and not preventive[i]:
                raise InputError(_where(source, r, "replacement"), repl_t[i], "a reported defect is replaced in "
                                 "the same step: needs preventive")
            revealed[i] = named
    inspection = np.select([insp_t == "clean", insp_t == "defect"], [CLEAN, DEFECT], NO_INSPECTION)
    replaced = corrective | preventive
    # cycles: given, or counted in file order (a new one after each replacement of the asset)
    if "cycle" in cols:
        cycle = _integers(_text(frame, "cycle"), source, "cycle")
    else:
        cycle = np.empty(n, dtype=np.int64)
        count: dict[str, int] = {}
        for i in range(n):
            cycle[i] = count.get(asset[i], 0) + 1
            if replaced[i]:
                count[asset[i]] = cycle[i]
    key = pd.DataFrame({"asset": asset, "cycle": cycle, "step": step, "row": np.arange(n)})
    order = key.sort_values(["asset", "cycle", "step", "row"], kind="stable").index.to_numpy()
    assets_seen = list(dict.fromkeys(asset.tolist()))
    groups = key.loc[order].groupby(["asset", "cycle"], sort=False).indices
    cyc_rows: list[np.ndarray] = []
    last_cycle = key.groupby("asset")["cycle"].max().to_dict()
    for (a, c), pos in groups.items():
        rows = order[pos]
        s = step[rows]
        if s[0] != 1:
            raise InputError(_where(source, int(rows[0]) + 2, "step"), int(s[0]), f"asset {a!r}, cycle {c} starts "
                             "at this step: steps count from 1 at the installation of the component")
        dup = np.flatnonzero(np.diff(s) == 0)
        if dup.size:
            raise InputError(_where(source, int(rows[dup[0] + 1]) + 2, "step"), int(s[dup[0] + 1]),
                             f"duplicate step of asset {a!r}, cycle {c}")
        gap = np.flatnonzero(np.diff(s) > 1)
        if gap.size:
            k = int(gap[0])
            raise InputError(_where(source, int(rows[k + 1]) + 2, "step"), int(s[k + 1]),
                             f"step gap in asset {a!r}, cycle {c}: step {int(s[k])} is followed by {int(s[k + 1])}")
        rep = np.flatnonzero(replaced[rows])
        if rep.size and rep[0] != len(rows) - 1:
            k = int(rows[rep[0] + 1])
            raise InputError(_where(source, k + 2, "step"), int(step[k]), f"a row after the replacement in row "
                             f"{int(rows[rep[0]]) + 2} in the same cycle (asset {a!r}, cycle {c})")
        if not rep.size and c != last_cycle[a]:
            raise InputError(_where(source, int(rows[-1]) + 2, "replacement"), "", f"asset {a!r}, cycle {c} ends "
                             "without a replacement but a later cycle follows (only the last cycle may be running)")
        cyc_rows.append(rows)
    cyc_rows.sort(key=lambda r: (assets_seen.index(asset[r[0]]), cycle[r[0]]))
    N, T = len(cyc_rows), max(len(r) for r in cyc_rows)
    O = np.full((N, T), -1, dtype=np.int64)
    R = np.full((N, T), -1, dtype=np.int64)
    Ins = np.full((N, T), NO_INSPECTION, dtype=np.int64)
    rows_out = np.full((N, T), -1, dtype=np.int64)
    end = np.empty(N, dtype=np.int64)
    for k, rows in enumerate(cyc_rows):
        L = len(rows)
        O[k, :L], R[k, :L], Ins[k, :L], rows_out[k, :L] = obs[rows], revealed[rows], inspection[rows], rows + 2
        last = rows[-1]
        end[k] = 0 if corrective[last] else 1 if preventive[last] else 2
    hist = Histories(O, R, np.array([len(r) for r in cyc_rows]), Ins)
    asset_idx = np.array([assets_seen.index(asset[r[0]]) for r in cyc_rows], dtype=np.int64)
    return MaintenanceLog(hist, asset_idx, tuple(assets_seen), np.array([cycle[r[0]] for r in cyc_rows]), end,
                          rows_out, source)


def read_logs(path: str | Path, problem: CBMProblem, observation: ObservationModel,
              labels: Sequence[str] | None = None) -> MaintenanceLog:
    """Read and validate a log file (``.csv``, or ``.parquet``/``.pq``); see :func:`parse_logs`."""
    p = Path(path)
    if not p.is_file():
        raise InputError("logs", str(p), "file not found")
    suffix = p.suffix.lower()
    if suffix == ".csv":
        try:
            # utf-8-sig: a spreadsheet's byte-order mark is not part of the first column's name
            frame = pd.read_csv(p, dtype=str, keep_default_na=False, skip_blank_lines=True, encoding="utf-8-sig")
            # pandas renames a repeated header name (label, label.1): the raw header keeps it for parse_logs
            raw = pd.read_csv(p, dtype=str, keep_default_na=False, header=None, nrows=1, encoding="utf-8-sig")
            if raw.shape[1] == frame.shape[1]:
                frame.columns = [str(c) for c in raw.iloc[0]]
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise InputError("logs", str(p), f"not a readable CSV ({' '.join(str(exc).split())})") from None
    elif suffix in (".parquet", ".pq"):
        try:
            frame = pd.read_parquet(p)
        except Exception as exc:  # pyarrow raises many types for a bad file
            raise InputError("logs", str(p), f"not a readable Parquet file ({exc})") from None
    else:
        raise InputError("logs", str(p), "unknown extension (use .csv or .parquet)")
    return parse_logs(frame, problem, observation, source=p.name, labels=labels)


def write_logs(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write a log table atomically as CSV or Parquet (by extension)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq"):
        raise InputError("logs", str(p), "unknown extension (use .csv or .parquet)")
    with atomic_output(p, "logs") as tmp:
        if suffix == ".csv":
            frame.to_csv(tmp, index=False)
        else:
            frame.to_parquet(tmp, index=False)
    return p


def simulate_logs(
    problem: CBMProblem,
    observation: ObservationModel,
    n_assets: int,
    horizon: int,
    *,
    inspect_every: int | None = None,
    replace_labels: Sequence[str] = (),
    replace_age: int | None = None,
    record_mode: bool = True,
    teardown: bool = False,
    posteriors: np.ndarray | None = None,
    posterior_states: np.ndarray | None = None,
    labels: Sequence[str] | None = None,
    seed: Any = 0,
) -> pd.DataFrame:
    """Simulate the log of a fleet (the format of this module), for tests, docs and what-ifs.

    Every asset starts with a new component and is watched for ``horizon`` steps; its last cycle
    is cut there (still running). Each step follows the model's timing: the state moves by
    ``problem.transition``; a failure is a corrective row (its cause the failed state when
    ``record_mode``); otherwise a symbol is drawn from ``observation.Z`` and logged as its label
    (or, with ``posteriors``, a posterior row drawn among the rows of ``posterior_states`` equal to
    the state, logged as ``p_<label>`` columns), then the rule acts: a label in ``replace_labels``
    or the age reaching ``replace_age`` replaces preventively; else every ``inspect_every`` steps
    an inspection reports a defect with probability ``problem.detection[s]`` (replaced in the same
    step) or is clean. With ``teardown`` a preventive row's cause is the true state.

    Parameters
    ----------
    observation:
        A label model (``"argmax"`` or a one-symbol ``"matrix"``): symbol ``k`` is label ``k``
        (``labels``, default its ``label_names``).
    n_assets, horizon:
        Number of assets (>= 1) and steps watched per asset (>= 1).
    seed:
        Asset ``a`` draws from the ``a``-th child of ``spawn(seed, n_assets)``.
    """
    if int(n_assets) < 1 or int(horizon) < 1:
        raise InputError("n_assets", (n_assets, horizon), "need n_assets >= 1 and horizon >= 1")
    m, Z, P = problem.n_alive, observation.Z, problem.transition
    labels = tuple(labels or (observation.label_names if observation.n_obs == len(observation.label_names)
                              else ("none",)))
    if Z.shape[0] != m:
        raise InputError("observation", Z.shape, f"needs one row per non-failed state ({m})")
    repl = {labels.index(v) for v in replace_labels}
    cum_p, cum_z = np.cumsum(P, axis=1), np.cumsum(Z, axis=1)
    rows: list[dict[str, Any]] = []
    for a, ss in enumerate(spawn(seed, int(n_assets))):
        rng = np.random.default_rng(ss)
        name, cyc, age, s = f"A{a + 1:04d}", 1, 0, 0
        for _ in range(int(horizon)):
            age += 1
            s = min(int(np.searchsorted(cum_p[s], rng.random(), side="right")), problem.n_states - 1)
            row: dict[str, Any] = {"asset": name, "cycle": cyc, "step": age, "inspection": "", "replacement": "",
                                   "cause": ""}
            if s >= m:
                row.update(replacement="corrective", cause=problem.states[s] if record_mode else "")
                if posteriors is None:
                    row["label"] = ""
            else:
                o = min(int(np.searchsorted(cum_z[s], rng.random(), side="right")), Z.shape[1] - 1)
                if posteriors is None:
                    row["label"] = labels[o]
                else:
                    pick = np.flatnonzero(np.asarray(posterior_states) == s)
                    p = posteriors[pick[rng.integers(len(pick))]]
                    row.update({prob_column(v): float(x) for v, x in zip(observation.label_names, p, strict=True)})
                    o = int(np.argmax(p))  # the rule reads the most likely label
                if o in repl or (replace_age is not None and age >= replace_age):
                    row["replacement"] = "preventive"
                elif inspect_every is not None and age % inspect_every == 0:
                    found = rng.random() < problem.detection[s]
                    row["inspection"] = "defect" if found else "clean"
                    if found:
                        row["replacement"] = "preventive"
                if row["replacement"] == "preventive" and teardown:
                    row["cause"] = problem.states[s]
            rows.append(row)
            if row["replacement"]:
                cyc, age, s = cyc + 1, 0, 0
    cols = ["asset", "cycle", "step"] + (["label"] if posteriors is None else
                                         [prob_column(v) for v in observation.label_names])
    return pd.DataFrame(rows).reindex(columns=cols + ["inspection", "replacement", "cause"])
