"""Running the belief policy on a fleet: every asset's history since its last renewal -> today's decision.

Input (``docs/explain-and-decide.md``): one row per asset and step since the asset's last renewal,

==============  ======================================================================================
column          meaning
==============  ======================================================================================
``asset``       the asset's id (any text)
``step``        1, 2, ... consecutive: the steps since the renewal (step 1 = the first after it)
``label``       the step's observation, one of the policy's labels (not needed by a policy without
                condition monitoring, whose single observation says nothing); **or** one posterior column
                ``p_<label>`` per label (:func:`cbm_common.bank_format.prob_column`), summing to 1,
                encoded by the policy's observation model (``obs.encode``)
``inspection``  optional: empty (no inspection this step) or ``clean`` (inspected, no defect found).
                A found defect means the asset was replaced: its history since the renewal starts
                after that step, so ``defect`` is refused
``action``      optional: the action taken (``none``, ``inspect``); ``inspect`` needs a ``clean``
                inspection result, ``replace`` is refused (a replaced asset starts a new history)
==============  ======================================================================================

No other column is read, and none is ignored: an unknown column (``Inspection``, ``inspection `` with a
trailing space, ``p_siren``), a column given twice and a ``label`` column beside ``p_<label>`` columns are
refused, naming the column and the nearest known one, because a misspelt ``inspection`` column would
otherwise drop the clean inspections it holds and change today's action.

Each asset's decision belief is filtered step by step from ``e_new`` exactly as the policy does it
(:meth:`POMDPPolicy.update`: Bayes with ``Pa`` and ``Z`` on the step's symbol; after a clean inspection
``b(s) (1 - detect[s])`` normalised), vectorised over all assets at once per step. Today is each
asset's last row: the decision belief after today's label picks the plan ``k = argmin_k A_k . b``.

Output columns: ``asset``, ``steps`` (since the renewal), ``label`` (today's), ``action`` (today's
recommended action: none / replace / inspect; ``none`` when today's row already carries a clean
inspection, the belief then being the one after the clean report), ``belief_<state>`` per non-failed
state, ``cost_to_renewal`` = ``cost_k . b`` (the expected cost from today's decision until the next
renewal under the chosen plan, today's action included), ``steps_to_renewal`` = ``length_k . b``,
``relative_value`` = ``(cost_k - g length_k) . b`` (the policy's value: that cost less the rate ``g``
per step; below 0, the asset is cheaper than a new one's average going forward), ``inspected_today``
and, when the ``action`` column is given, ``deviations`` (the steps where the recorded action differs
from the policy's).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cbm_common import InputError
from cbm_common.bank_format import prob_column
from cbm_common.errors import nearest
from cbm_pomdp.model import ACTION_NAMES, Action
from cbm_pomdp.policies.belief_policy import POMDPPolicy

__all__ = ["ACTION_NAMES", "FLEET_COLUMNS", "FleetRows", "check_fleet_columns", "decide_fleet", "encode_fleet",
           "filter_fleet", "read_fleet"]

#: Tolerance on a posterior row's sum.
SUM_TOL = 1e-6
#: The columns of a fleet file besides the posterior columns ``p_<label>``.
FLEET_COLUMNS = ("asset", "step", "label", "inspection", "action")
#: The largest step number (steps since a renewal; more than any life, and exact as an integer).
MAX_STEP = 2**31 - 1
#: Text columns (read as text whatever they hold).
_TEXT_COLUMNS = ("asset", "label", "inspection", "action")


def read_fleet(path: str | Path) -> pd.DataFrame:
    """Read ``fleet.csv`` (pyarrow engine) or a Parquet file (``.parquet``, ``.pq``); the text columns are
    read as text. A file that cannot be read as its extension says, or whose header names a column
    twice, raises :class:`InputError` naming it."""
    p = Path(path)
    if not p.is_file():
        raise InputError("fleet", str(p), "file not found")
    if p.suffix.lower() in (".parquet", ".pq"):
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(p)
        except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... for a file that is not Parquet
            raise InputError("fleet", str(p), f"not a readable Parquet file ({_short(exc)})") from None
        _check_unique(table.column_names)
        df = table.to_pandas()
    else:
        import pyarrow.csv as pacsv

        try:
            header = pacsv.open_csv(p).schema.names  # the raw header: pandas would rename a duplicate
        except (ValueError, TypeError, OSError) as exc:  # pyarrow's parse errors (ArrowInvalid is a ValueError)
            raise InputError("fleet", str(p), f"not a readable CSV ({_short(exc)})") from None
        _check_unique(header)
        try:
            df = pd.read_csv(p, engine="pyarrow", dtype={c: str for c in _TEXT_COLUMNS if c in header})
        except (ValueError, TypeError) as exc:
            raise InputError("fleet", str(p), f"not a readable CSV ({_short(exc)})") from None
    if "asset" in df.columns:
        df["asset"] = df["asset"].astype(str).where(df["asset"].notna(), None)
    return df


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


def _check_unique(columns: Sequence[Any]) -> None:
    names = [str(c) for c in columns]
    dup = next((c for k, c in enumerate(names) if c in names[:k]), None)
    if dup is not None:
        raise InputError("fleet", dup, f"column {dup!r} is given twice (each column once: which one would count "
                         "is ambiguous)")


def check_fleet_columns(columns: Sequence[Any], policy: POMDPPolicy) -> None:
    """Refuse a fleet table's columns unless each is known to the format (module docstring) for ``policy``.

    An unknown column is named with the nearest known one (case, spaces and spelling:
    ``Inspection``, ``inspection ``, ``inspected`` -> ``inspection``); a duplicated column, and a
    ``label`` column beside posterior columns (which of the two would count?), are refused too."""
    names = [str(c) for c in columns]
    _check_unique(names)
    pcols = [prob_column(lab) for lab in policy.obs.label_names]
    known = list(FLEET_COLUMNS) + pcols
    for c in names:
        if c in known:
            continue
        near = nearest(c, known)
        hint = f"the nearest known column is {near!r}" if near else "no known column is near it"
        raise InputError("fleet", c, f"unknown column ({hint}; the columns are {', '.join(FLEET_COLUMNS)} and "
                         f"the posteriors {', '.join(pcols)})")
    given = [c for c in pcols if c in names]
    if given and policy.obs.kind == "matrix":
        raise InputError("fleet", given[0], "this policy observes hard labels (a confusion matrix): give the "
                         "label column, not posterior columns")
    if given and "label" in names:
        raise InputError("fleet", ["label", *given], "give either the label column or the posterior columns "
                         f"{', '.join(pcols)}, not both (which of the two would count is ambiguous)")


def _bad(df: pd.DataFrame, i: int, col: str, problem: str, value: Any = None) -> InputError:
    """The one-line error of row ``i`` (position in ``df``), naming its asset, step and column."""
    row = df.iloc[int(i)]
    val = row[col] if value is None and col in df.columns else value
    if isinstance(val, np.generic):
        val = val.item()
    return InputError(f"fleet asset {row['asset']!s} step {row.get('step', '?')!s}, column {col}", val, problem)


def _first(mask: np.ndarray, order: np.ndarray | None = None) -> int:
    """The original row of the first flagged row (``mask`` in sorted order when ``order`` is given)."""
    i = int(np.flatnonzero(mask)[0])
    return int(order[i]) if order is not None else i


def _text(col: pd.Series) -> pd.Series:
    return col.astype("string").str.strip().str.lower().fillna("")


@dataclass(frozen=True)
class FleetRows:
    """Validated fleet rows, sorted by asset (first appearance) then step.

    ``assets (n,)`` the asset ids; asset ``i`` owns the sorted rows ``start[i] : start[i] + lengths[i]``;
    ``sym``, ``clean`` and ``taken`` (-1: not recorded) are per sorted row."""

    assets: np.ndarray
    start: np.ndarray
    lengths: np.ndarray
    sym: np.ndarray
    clean: np.ndarray
    taken: np.ndarray | None


def encode_fleet(policy: POMDPPolicy, df: pd.DataFrame) -> FleetRows:
    """Validate the rows of ``df`` (module docstring) and encode them for :func:`filter_fleet`."""
    obs = policy.obs
    check_fleet_columns(df.columns, policy)
    for col in ("asset", "step"):
        if col not in df.columns:
            raise InputError("fleet", list(df.columns)[:12], f"missing column {col!r} (needs asset, step and label "
                             f"or p_<label> columns)")
    names = list(obs.label_names) if obs.kind in ("bins", "argmax") else list(obs.labels)
    pcols = [prob_column(lab) for lab in obs.label_names]
    has_probs = all(c in df.columns for c in pcols) and obs.kind != "matrix"
    blind = obs.n_obs == 1  # no condition monitoring: every step shows the one symbol, whatever its label
    if "label" not in df.columns and not has_probs and not blind:
        some = [c for c in pcols if c in df.columns]
        what = f"posterior columns {', '.join(c for c in pcols if c not in df.columns)} missing" if some else \
            f"give a label column or the posterior columns {', '.join(pcols)}"
        raise InputError("fleet", list(df.columns)[:12], f"no observation: {what}")
    if len(df) == 0:
        raise InputError("fleet", 0, "has no rows")
    df = df.reset_index(drop=True)
    asset = df["asset"]
    if asset.isna().any():
        raise _bad(df, _first(asset.isna().to_numpy()), "asset", "must not be empty")
    stepv = pd.to_numeric(df["step"], errors="coerce").to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):  # NaN (text) and inf compare false: flagged by the first test
        badstep = ~np.isfinite(stepv) | (stepv != np.round(stepv)) | (stepv < 1) | (stepv > MAX_STEP)
    if badstep.any():
        raise _bad(df, _first(badstep), "step", f"must be an integer in [1, {MAX_STEP:,}]")
    codes, uniq = pd.factorize(asset, sort=False)  # assets in order of first appearance
    same = codes[1:] == codes[:-1]
    if np.all((codes[1:] > codes[:-1]) | (same & (stepv[1:] > stepv[:-1]))):
        order = np.arange(len(codes))  # already grouped by asset, steps increasing (the usual file)
    else:
        order = np.lexsort((stepv, codes))
    a = codes[order]
    st = stepv[order].astype(np.int64)
    first = np.r_[True, a[1:] != a[:-1]]
    prev = np.r_[0, st[:-1]]
    wrong = st != np.where(first, 1, prev + 1)
    if wrong.any():
        i = int(np.flatnonzero(wrong)[0])
        what = "duplicate step" if not first[i] and st[i] == prev[i] else (
            "the history must start at step 1 (the first step after the renewal)" if first[i] else
            f"step gap: the previous step of this asset is {prev[i]}; steps must be consecutive")
        raise _bad(df, int(order[i]), "step", what)
    n = len(df)
    if blind:
        sym = np.zeros(n, dtype=np.int64)
    elif has_probs:
        P = np.empty((n, len(pcols)))
        for j, c in enumerate(pcols):
            v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)
            badv = ~np.isfinite(v) | (v < 0) | (v > 1)
            if badv.any():
                raise _bad(df, _first(badv), c, "must be a number in [0, 1]")
            P[:, j] = v
        tot = P.sum(axis=1)
        badsum = np.abs(tot - 1.0) > SUM_TOL
        if badsum.any():
            i = _first(badsum)
            raise _bad(df, i, pcols[0], f"the posterior row sums to {tot[i]:.8g}, must sum to 1", P[i].tolist())
        sym = obs.encode(P)
    else:
        lcodes, luniq = pd.factorize(df["label"], use_na_sentinel=True)
        known = np.array([names.index(str(u)) if str(u) in names else -1 for u in luniq] + [-1], dtype=np.int64)
        sym = known[lcodes]  # a missing label (code -1) maps to the trailing -1
        if (sym < 0).any():
            raise _bad(df, _first(sym < 0), "label", f"unknown label (labels: {', '.join(names)})")
        if obs.kind == "bins":  # a hard label is a certain posterior
            sym = obs.encode(np.eye(len(names))[sym])
    clean = np.zeros(n, dtype=bool)
    if "inspection" in df.columns:
        ins = _text(df["inspection"])
        ok = ins.isin(["", "clean"]).to_numpy()
        if not ok.all():
            i = _first(~ok)
            why = ("a found defect means the asset was replaced: start its history after that step"
                   if ins.iloc[i] == "defect" else "must be empty or 'clean'")
            raise _bad(df, i, "inspection", why)
        clean = (ins == "clean").to_numpy()
    taken = None
    if "action" in df.columns:
        act = _text(df["action"])
        okact = act.isin(["", "none", "inspect"]).to_numpy()
        if not okact.all():
            i = _first(~okact)
            why = ("a replaced asset starts a new history: give only the steps since its last renewal"
                   if "replace" in str(act.iloc[i]) else "must be empty, none or inspect")
            raise _bad(df, i, "action", why)
        is_in, is_none = (act == "inspect").to_numpy(), (act == "none").to_numpy()
        mism = (is_in & ~clean) | (is_none & clean)
        if mism.any():
            i = _first(mism)
            raise _bad(df, i, "inspection", f"does not match the action {act.iloc[i]!r} (an inspection needs the "
                       f"result 'clean', and a clean result the action inspect)")
        taken = np.where(is_in, int(Action.IN), np.where(is_none, int(Action.NONE), -1))[order]
    start = np.flatnonzero(first)
    lengths = np.diff(np.r_[start, n])
    return FleetRows(np.asarray(uniq.astype(str) if hasattr(uniq, "astype") else uniq, dtype=object)[a[start]],
                     start, lengths, np.asarray(sym, dtype=np.int64)[order], clean[order], taken)


def filter_fleet(policy: POMDPPolicy, asset_start: np.ndarray, lengths: np.ndarray, sym: np.ndarray,
                 clean: np.ndarray, taken: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised belief filter over assets: ``(B (n_assets, m), deviations (n_assets,))``.

    Rows are sorted by asset then step; asset ``i`` owns rows ``asset_start[i] : asset_start[i] + lengths[i]``.
    Step ``t`` updates the assets with at least ``t`` steps together. ``B`` is the belief after each
    asset's last row (after its clean inspection if it has one). ``taken`` (optional, ``(N,)`` int, -1
    unknown) counts the steps whose recorded action differs from the policy's."""
    d = policy.pomdp
    m = d.m
    P = np.ascontiguousarray(d.Pa[:, :m])
    ZT = np.ascontiguousarray(d.Z.T)
    keep = 1.0 - d.detection
    n = len(lengths)
    B = np.zeros((n, m))
    B[:, 0] = 1.0
    dev = np.zeros(n, dtype=np.int64)
    order = np.argsort(-lengths, kind="stable")  # active assets at step t: a prefix of this order
    sorted_len = lengths[order]
    for t in range(int(lengths.max()) if n else 0):
        k = int(np.searchsorted(-sorted_len, -(t + 1), side="right"))
        idx = order[:k]
        rows = asset_start[idx] + t
        q = B[idx] @ P
        un = q * ZT[sym[rows]]
        tot = un.sum(axis=1, keepdims=True)
        alive = q.sum(axis=1, keepdims=True)
        nb = np.where(tot > 0, un / np.where(tot > 0, tot, 1.0), q / np.maximum(alive, 1e-300))
        if taken is not None:
            a = policy.actions[policy.best_plan(nb)]
            tk = taken[rows]
            dev[idx] += ((tk >= 0) & (tk != a)).astype(np.int64)
        c = clean[rows]
        if c.any():
            bc = nb[c] * keep
            s = bc.sum(axis=1, keepdims=True)
            e0 = np.zeros(m)
            e0[0] = 1.0
            nb[c] = np.where(s > 0, bc / np.where(s > 0, s, 1.0), e0)
        B[idx] = nb
    return B, dev


def decide_fleet(policy: POMDPPolicy, fleet: pd.DataFrame) -> pd.DataFrame:
    """Today's decision for every asset of ``fleet`` (module docstring: input and output columns)."""
    rows = encode_fleet(policy, fleet)
    start, lengths, sym, clean = rows.start, rows.lengths, rows.sym, rows.clean
    B, dev = filter_fleet(policy, start, lengths, sym, clean, rows.taken)
    last = start + lengths - 1
    today_clean = clean[last]
    k = policy.best_plan(B)
    cont = policy.actions == Action.NONE
    if today_clean.any() and cont.any():  # inspected today: the step goes on, so only continuing plans apply
        k[today_clean] = policy.best_plan(B[today_clean], among=cont)
    action = np.where(today_clean, int(Action.NONE), policy.actions[k])
    labels = np.asarray(policy.obs.labels, dtype=object)
    out = pd.DataFrame({"asset": rows.assets, "steps": lengths, "label": labels[sym[last]],
                        "action": np.asarray(ACTION_NAMES, dtype=object)[action]})
    for j, s in enumerate(policy.problem.alive):
        out[f"belief_{s}"] = B[:, j]
    out["cost_to_renewal"] = np.einsum("ij,ij->i", B, policy.cost[k])
    out["steps_to_renewal"] = np.einsum("ij,ij->i", B, policy.length[k])
    out["relative_value"] = np.einsum("ij,ij->i", B, policy.A[k])
    out["inspected_today"] = today_clean
    if rows.taken is not None:
        out["deviations"] = dev
    return out
