"""The maintenance-log format: round trips of simulated logs, and every bad row named by row and column."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.case import example
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.estimation import CLEAN, DEFECT, FAILED_ANY, NO_INSPECTION
from cbm_pomdp.observe.logs import ENDS, parse_logs, read_logs, simulate_logs, write_logs
from cbm_pomdp.observe.observation import ObservationModel

PUMP = example("pump")
OBS = PUMP.source.observation_model()
LABELS = PUMP.source.labels


def _log(n_assets=6, horizon=40, seed=0, **kw):
    return simulate_logs(PUMP.problem, OBS, n_assets, horizon, inspect_every=kw.pop("inspect_every", 3), seed=seed,
                         **kw)


def _expected(frame: pd.DataFrame):
    """The histories of a log, built row by row from the format's definition (an independent reading)."""
    cycles = {}
    for _, r in frame.iterrows():
        cycles.setdefault((r["asset"], int(r["cycle"])), []).append(r)
    out = []
    for rows in cycles.values():
        rows = sorted(rows, key=lambda r: int(r["step"]))
        obs = [-1 if r["label"] == "" else LABELS.index(r["label"]) for r in rows]
        rev = []
        for r in rows:
            if r["replacement"] == "corrective":
                rev.append(PUMP.problem.states.index(r["cause"]) if r["cause"] else FAILED_ANY)
            else:
                rev.append(PUMP.problem.states.index(r["cause"]) if r["cause"] else -1)
        insp = [{"": NO_INSPECTION, "clean": CLEAN, "defect": DEFECT}[r["inspection"]] for r in rows]
        last = rows[-1]["replacement"]
        out.append((obs, rev, insp, ENDS.index(last) if last else ENDS.index("running")))
    return out


def _as_lists(log):
    h = log.histories
    return [(h.obs[k, :L].tolist(), h.revealed[k, :L].tolist(), h.inspection[k, :L].tolist(), int(log.end[k]))
            for k, L in enumerate(h.length)]


def test_simulated_log_reads_back_as_its_rows_say(tmp_path):
    frame = _log(replace_labels=("alarm",), teardown=True)
    path = write_logs(frame, tmp_path / "logs.csv")
    log = read_logs(path, PUMP.problem, OBS)
    assert _as_lists(log) == _expected(frame.fillna(""))
    assert log.n_steps == len(frame) and log.n_assets == 6
    c = log.censoring()
    assert c["corrective"] == int((frame["replacement"] == "corrective").sum())
    assert c["preventive"] == int((frame["replacement"] == "preventive").sum())
    assert c["defect"] == int((frame["inspection"] == "defect").sum())
    # each asset's last cycle is cut at the horizon, unless a replacement ends it exactly there
    assert c["running"] == 6 - int(frame.groupby("asset").tail(1)["replacement"].ne("").sum())
    # Parquet holds the same log
    pq = write_logs(frame, tmp_path / "logs.parquet")
    assert _as_lists(read_logs(pq, PUMP.problem, OBS)) == _as_lists(log)
    # without the cycle column, cycles are counted in file order: the same histories
    assert _as_lists(parse_logs(frame.drop(columns="cycle"), PUMP.problem, OBS)) == _as_lists(log)
    # the rows of a cycle may come in any order when the cycle column is there
    # (assets are listed in order of first appearance, so compare cycle by cycle)
    shuffled = parse_logs(frame.sample(frac=1.0, random_state=1), PUMP.problem, OBS)

    def by_key(lg):
        return {(lg.assets[a], int(c)): v for a, c, v in zip(lg.asset, lg.cycle, _as_lists(lg), strict=True)}

    assert by_key(shuffled) == by_key(log)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n_assets=st.integers(1, 4), horizon=st.integers(1, 40),
       every=st.one_of(st.none(), st.integers(1, 6)), age=st.one_of(st.none(), st.integers(1, 15)))
def test_any_simulated_log_is_valid_and_round_trips(seed, n_assets, horizon, every, age):
    frame = simulate_logs(PUMP.problem, OBS, n_assets, horizon, inspect_every=every, replace_age=age, seed=seed)
    log = parse_logs(frame, PUMP.problem, OBS)
    assert log.n_steps == len(frame) == n_assets * horizon
    assert _as_lists(log) == _expected(frame.fillna(""))
    assert sum(log.censoring()[k] for k in ENDS) == log.n_cycles


def _set(column, value):
    """A mutation that sets ``column`` of data row ``i`` to ``value(frame, i)``."""
    def mutate(d, i):
        d.loc[i, column] = value(d, i)
    return mutate


def _mutations(frame: pd.DataFrame):
    """``(name, row, mutate)``: a breaking change at data row ``row`` and the (file row, column) it must name."""
    f = frame.fillna("")
    last = f.groupby(["asset", "cycle"])["step"].transform("max") == f["step"]
    corrective = f["replacement"] == "corrective"
    out = []
    work = np.flatnonzero(~corrective)
    out.append(("label", work, _set("label", lambda d, i: "okk"), 0, "label"))
    out.append(("step text", np.arange(len(f)), _set("step", lambda d, i: "x"), 0, "step"))
    out.append(("inspection", np.arange(len(f)), _set("inspection", lambda d, i: "maybe"), 0,
                "inspection"))
    dup = np.flatnonzero(f["step"].to_numpy() > 1)
    out.append(("duplicate", dup, _set("step", lambda d, i: d.loc[i, "step"] - 1), 0, "step"))
    out.append(("gap", np.flatnonzero(last.to_numpy() & (f["step"].to_numpy() > 1)),
                _set("step", lambda d, i: d.loc[i, "step"] + 3), 0, "step"))
    out.append(("corrective with observation", np.flatnonzero(corrective),
                _set("label", lambda d, i: "ok"), 0, "label"))
    out.append(("defect kept", np.flatnonzero(~corrective & ~last.to_numpy()),
                _set("inspection", lambda d, i: "defect"), 0, "replacement"))
    out.append(("row after replacement", np.flatnonzero(~corrective & ~last.to_numpy()),
                _set("replacement", lambda d, i: "preventive"), 1, "step"))
    out.append(("working cause of a failure", np.flatnonzero(corrective),
                _set("cause", lambda d, i: "worn"), 0, "cause"))
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 1000), which=st.integers(0, 8), pick=st.floats(0, 1, exclude_max=True))
def test_a_broken_row_is_named_by_its_file_row_and_column(seed, which, pick):
    frame = simulate_logs(PUMP.problem, OBS, 3, 30, inspect_every=3, seed=seed).fillna("").astype({"step": object})
    name, rows, mutate, offset, column = _mutations(frame)[which]
    if len(rows) == 0:
        return
    i = int(rows[int(pick * len(rows))])
    bad = frame.copy()
    mutate(bad, i)
    with pytest.raises(InputError) as err:
        parse_logs(bad, PUMP.problem, OBS, source="logs.csv")
    # the file row of data row i is i + 2 (the header is row 1); a row after a replacement is the next row
    where = f"logs.csv row {i + 2 + offset} (header = row 1), column {column!r}"
    assert where in str(err.value), (name, str(err.value))
    assert "\n" not in str(err.value)


def test_posterior_columns_are_encoded_by_the_observation_model():
    paper = example("paper")
    obs = paper.source.observation_model()
    bank = paper.bank
    frame = simulate_logs(paper.problem, obs, 3, 25, inspect_every=4, posteriors=bank.probs,
                          posterior_states=bank.states, labels=bank.labels, seed=2)
    log = parse_logs(frame, paper.problem, obs, labels=bank.labels)
    cols = [f"p_{v}" for v in bank.labels]
    seen = frame[cols].notna().all(axis=1).to_numpy()
    h = log.histories
    got = np.concatenate([h.obs[k, :L] for k, L in enumerate(h.length)])
    np.testing.assert_array_equal(got[seen], obs.encode(frame.loc[seen, cols].to_numpy(float)))
    assert np.all(got[~seen] == -1)
    bad = frame.copy()
    i = int(np.flatnonzero(seen)[3])
    bad.loc[i, "p_H"] = bad.loc[i, "p_H"] + 0.2 if bad.loc[i, "p_H"] < 0.8 else bad.loc[i, "p_H"] - 0.2
    with pytest.raises(InputError, match=rf"logs row {i + 2} \(header = row 1\), column 'p_H': the posterior must sum"):
        parse_logs(bad, paper.problem, obs, labels=bank.labels)
    bad = frame.astype({"p_O": object})
    bad.loc[i, "p_O"] = "high"
    with pytest.raises(InputError, match=rf"row {i + 2} \(header = row 1\), column 'p_O': must be a probability"):
        parse_logs(bad, paper.problem, obs, labels=bank.labels)


#: Two competing failure modes: wear ends in "worn_out", a crack in "fractured".
TWO = CBMProblem(np.array([[0.9, 0.06, 0.04, 0, 0], [0, 0.85, 0, 0.15, 0], [0, 0, 0.8, 0, 0.2], [0, 0, 0, 1, 0],
                           [0, 0, 0, 0, 1]]), states=("new", "wear", "crack", "worn_out", "fractured"),
                 failed=("worn_out", "fractured"))
TWO_OBS = ObservationModel.confusion([[0.9, 0.1], [0.3, 0.7], [0.2, 0.8]], ("ok", "alarm"))


def test_failure_modes_come_from_the_cause_column():
    frame = simulate_logs(TWO, TWO_OBS, 6, 60, seed=4)
    log = parse_logs(frame, TWO, TWO_OBS)
    h = log.histories
    ends = h.revealed[np.arange(h.n_cycles), h.length - 1][log.end == 0]
    causes = frame.loc[frame["replacement"] == "corrective", "cause"]
    assert sorted(ends.tolist()) == sorted(TWO.states.index(c) for c in causes)
    assert set(causes) == {"worn_out", "fractured"}
    # without the mode, a failure is "some failed state"
    unknown = parse_logs(frame.assign(cause=""), TWO, TWO_OBS).histories
    assert np.all(unknown.revealed[np.arange(h.n_cycles), h.length - 1][log.end == 0] == FAILED_ANY)
    # free text is a note, not evidence
    noted = parse_logs(frame.assign(cause=np.where(frame["replacement"] == "corrective", "seal leak", "")),
                       TWO, TWO_OBS).histories
    np.testing.assert_array_equal(noted.revealed, unknown.revealed)


def test_file_level_errors(tmp_path):
    frame = _log(2, 10)
    with pytest.raises(InputError, match="unknown extension"):
        write_logs(frame, tmp_path / "logs.txt")
    with pytest.raises(InputError, match="file not found"):
        read_logs(tmp_path / "none.csv", PUMP.problem, OBS)
    with pytest.raises(InputError, match=r"row 1 \(header = row 1\), column 'step': missing required column"):
        parse_logs(frame.drop(columns="step"), PUMP.problem, OBS)
    with pytest.raises(InputError, match=r"column 'lable': unknown column"):
        parse_logs(frame.rename(columns={"label": "lable"}), PUMP.problem, OBS)
    with pytest.raises(InputError, match="at least one row"):
        parse_logs(frame.iloc[:0], PUMP.problem, OBS)
    # a spreadsheet's byte-order mark and padded headers read as the plain names
    text = frame.to_csv(index=False).replace("asset,cycle,step", "asset, cycle ,step", 1)
    (tmp_path / "excel.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert read_logs(tmp_path / "excel.csv", PUMP.problem, OBS).n_steps == len(frame)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="not a readable CSV"):
        read_logs(tmp_path / "empty.csv", PUMP.problem, OBS)
    two = pd.DataFrame({"asset": "A", "cycle": [1] * 10 + [2], "step": [*range(1, 11), 1], "label": "ok"})
    with pytest.raises(InputError, match=r"row 11 \(header = row 1\), column 'replacement': asset 'A', cycle 1 ends "
                       "without a replacement but a later cycle follows"):
        parse_logs(two, PUMP.problem, OBS)
    with pytest.raises(InputError, match=r"row 2 \(header = row 1\), column 'step': asset 'A', cycle 1 starts at this "
                       "step"):
        parse_logs(two.assign(step=two["step"] + 1), PUMP.problem, OBS)
