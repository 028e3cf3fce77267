"""Running the policy on a fleet: the vectorised filter equals the policy's own update, bad rows are named."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import Action, State
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.fleet import decide_fleet, read_fleet


def _solved(name: str, example_policy) -> POMDPPolicy:
    return POMDPPolicy.load(example_policy(name)[0])


@pytest.fixture(scope="module")
def pump(example_policy):
    return _solved("pump", example_policy)


@pytest.fixture(scope="module")
def paper(example_policy):
    return _solved("paper", example_policy)


def _reference(pol: POMDPPolicy, rows: list[tuple[np.ndarray, bool]]) -> np.ndarray:
    """The policy's own loop, row by row: belief_after, then update with a clean inspection revealed."""
    info = pol.initial_info()
    b = info
    for post, clean in rows:
        b = pol.belief_after(info, post)
        a = Action.IN if clean else Action.NONE
        info = pol.update(info, a, post, State.H if clean else None)
        if clean:
            b = info
    return b


histories = st.lists(st.lists(st.tuples(st.integers(0, 2), st.booleans()), min_size=1, max_size=9),
                     min_size=1, max_size=6)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(histories)
def test_fleet_filter_equals_policy_update(pump, hist):
    labels = list(pump.obs.labels)
    recs = []
    for i, h in enumerate(hist):
        for t, (lab, clean) in enumerate(h, start=1):
            recs.append({"asset": f"A{i}", "step": t, "label": labels[lab], "inspection": "clean" if clean else ""})
    frame = pd.DataFrame(recs).sample(frac=1.0, random_state=0)  # any row order
    out = decide_fleet(pump, frame).set_index("asset")
    cols = [f"belief_{s}" for s in pump.problem.alive]
    for i, h in enumerate(hist):
        b = _reference(pump, [(np.eye(3)[lab], clean) for lab, clean in h])
        row = out.loc[f"A{i}"]
        np.testing.assert_allclose(row[cols].to_numpy(dtype=float), b, rtol=1e-12, atol=1e-15)
        assert row["steps"] == len(h)
        if not h[-1][1]:
            assert row["action"] == ["none", "replace", "inspect"][int(pump.act(b))]
            k = int(np.argmin(pump.A @ b))
            assert row["cost_to_renewal"] == pytest.approx(pump.cost[k] @ b, rel=1e-12)
            assert row["relative_value"] == pytest.approx(pump.value(b)[0], rel=1e-12, abs=1e-12)
        else:
            assert row["action"] == "none" and row["inspected_today"]


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(st.integers(0, 10_000), min_size=4, max_size=4), min_size=1, max_size=10))
def test_posterior_columns_are_encoded_by_the_policy(paper, rows):
    """Posterior columns (bins encoder of the paper's policy) give the same belief as POMDPPolicy.update."""
    P = np.array(rows, dtype=float) + 1.0
    P = P / P.sum(axis=1, keepdims=True)
    frame = pd.DataFrame({"asset": "X", "step": np.arange(1, len(P) + 1)})
    for j, lab in enumerate(paper.obs.label_names):
        frame[f"p_{lab}"] = P[:, j]
    out = decide_fleet(paper, frame)
    b = _reference(paper, [(p, False) for p in P])
    np.testing.assert_allclose(out[[f"belief_{s}" for s in paper.problem.alive]].to_numpy()[0], b, rtol=1e-12,
                               atol=1e-15)
    assert out["action"][0] == ["none", "replace", "inspect"][int(paper.act(b))]


def test_deviations_count_the_steps_off_policy(pump):
    frame = pd.DataFrame({"asset": ["a"] * 3, "step": [1, 2, 3], "label": ["alarm", "alarm", "ok"],
                          "inspection": ["", "clean", ""], "action": ["none", "inspect", "none"]})
    out = decide_fleet(pump, frame)
    info, dev = pump.initial_info(), 0
    for lab, taken, clean in ((2, Action.NONE, False), (2, Action.IN, True), (0, Action.NONE, False)):
        post = np.eye(3)[lab]
        dev += int(pump.action(info, post) != taken)
        info = pump.update(info, taken, post, State.H if clean else None)
    assert out["deviations"][0] == dev


BAD = [
    ({"label": ["ok", "nope"]}, "unknown label", "a", 2),
    ({"step": [1, 3]}, "step gap", "a", 3),
    ({"step": [1, 1]}, "duplicate step", "a", 1),
    ({"step": [2, 3]}, "must start at step 1", "a", 2),
    ({"step": [1, "x"]}, "integer", "a", "x"),
    ({"inspection": ["", "defect"]}, "replaced", "a", 2),
    ({"action": ["none", "replace"]}, "new history", "a", 2),
    ({"action": ["inspect", "none"]}, "does not match", "a", 1),
]


@pytest.mark.parametrize("change,message,asset,step", BAD)
def test_bad_rows_name_asset_and_step(pump, change, message, asset, step):
    base = {"asset": ["a", "a"], "step": [1, 2], "label": ["ok", "warning"]}
    base.update(change)
    with pytest.raises(InputError, match=message) as info:
        decide_fleet(pump, pd.DataFrame(base))
    assert f"asset {asset} step {step}" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("cell,message", [("abc", "number in"), (0.7, "sums to")])
def test_bad_posteriors(paper, cell, message):
    frame = pd.DataFrame({"asset": ["z", "z"], "step": [1, 2], "p_H": [0.7, cell], "p_O": [0.1, 0.1],
                          "p_I": [0.1, 0.1], "p_B": [0.1, 0.2]})
    with pytest.raises(InputError, match=message) as info:
        decide_fleet(paper, frame)
    assert "asset z step 2" in str(info.value)


def test_missing_columns(pump, paper):
    with pytest.raises(InputError, match="missing column 'step'"):
        decide_fleet(pump, pd.DataFrame({"asset": ["a"], "label": ["ok"]}))
    with pytest.raises(InputError, match="p_I"):
        decide_fleet(paper, pd.DataFrame({"asset": ["a"], "step": [1], "p_H": [0.5], "p_O": [0.5]}))


def test_read_fleet_csv_roundtrip(pump, tmp_path):
    frame = pd.DataFrame({"asset": ["007", "007", "12"], "step": [1, 2, 1], "label": ["ok", "alarm", "warning"]})
    path = tmp_path / "fleet.csv"
    frame.to_csv(path, index=False)
    got = read_fleet(path)
    assert list(got["asset"]) == ["007", "007", "12"]  # ids stay text
    pd.testing.assert_frame_equal(decide_fleet(pump, got), decide_fleet(pump, frame))
    pq = tmp_path / "fleet.parquet"
    frame.to_parquet(pq, index=False)
    pd.testing.assert_frame_equal(decide_fleet(pump, read_fleet(pq)), decide_fleet(pump, frame))
    with pytest.raises(InputError, match="not found"):
        read_fleet(tmp_path / "none.csv")


@pytest.mark.parametrize("column,nearest", [("Inspection", "inspection"), ("inspection ", "inspection"),
                                            ("inspected", "inspection"), (" label", "label"), ("Steps", "step"),
                                            ("p_alarms", "p_alarm")])
def test_an_unknown_column_is_refused_naming_the_nearest_known_one(pump, tmp_path, column, nearest):
    # the clean inspection of step 2 in a misspelt column would be lost, and today's action would change:
    # with it read, today's row carries the inspection (action none); without it, the policy would act
    good = pd.DataFrame({"asset": ["a", "a"], "step": [1, 2], "label": ["warning", "alarm"],
                         "inspection": ["", "clean"]})
    assert decide_fleet(pump, good)["action"][0] == "none"
    assert decide_fleet(pump, good.drop(columns="inspection"))["action"][0] != "none"
    bad = good.rename(columns={"inspection": column} if "nspect" in column else {})
    if "nspect" not in column:
        key = {" label": "label", "Steps": "step", "p_alarms": None}[column]
        bad = good.rename(columns={key: column}) if key else good.assign(**{column: 0.0})
    path = tmp_path / "fleet.csv"
    bad.to_csv(path, index=False)
    with pytest.raises(InputError, match="unknown column") as info:
        decide_fleet(pump, read_fleet(path))
    assert f"nearest known column is {nearest!r}" in str(info.value) and repr(column) in str(info.value)


def test_a_column_given_twice_or_a_label_beside_posteriors_is_refused(paper, tmp_path):
    path = tmp_path / "twice.csv"
    path.write_text("asset,step,label,label\na,1,H,B\n")
    with pytest.raises(InputError, match="'label' is given twice"):
        read_fleet(path)
    with pytest.raises(InputError, match="given twice"):  # a frame built in code
        decide_fleet(paper, pd.DataFrame([["a", 1, "H", "B"]], columns=["asset", "step", "label", "label"]))
    both = pd.DataFrame({"asset": ["a"], "step": [1], "label": ["B"], "p_H": [1.0], "p_O": [0.0], "p_I": [0.0],
                         "p_B": [0.0]})
    with pytest.raises(InputError, match="either the label column or the posterior columns"):
        decide_fleet(paper, both)
    with pytest.raises(InputError, match="nearest known column is 'p_I'"):  # p_siren is no label of the policy
        decide_fleet(paper, both.drop(columns="label").assign(p_siren=0.0))


@pytest.mark.parametrize("content", [b"garbage", b"", b"PAR1" + b"\x00" * 64, b"asset,step\na,1\n"])
def test_a_parquet_fleet_that_is_not_parquet_is_one_input_error(tmp_path, content):
    path = tmp_path / "fleet.parquet"
    path.write_bytes(content)
    with pytest.raises(InputError, match="not a readable Parquet file") as info:
        read_fleet(path)
    assert "\n" not in str(info.value)


def test_an_empty_asset_id_is_refused(pump, tmp_path):
    path = tmp_path / "fleet.csv"
    path.write_text("asset,step,label\na,1,ok\n,1,ok\n")
    with pytest.raises(InputError, match="column asset: must not be empty"):
        decide_fleet(pump, read_fleet(path))
