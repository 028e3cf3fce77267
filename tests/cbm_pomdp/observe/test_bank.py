"""Posterior banks: file round trips, every validation rule, and the synthetic default bank."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PROB_COLUMNS, PosteriorBank, synthetic_bank
from cbm_pomdp.observe.source import ObservationSource
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR


@pytest.fixture(scope="module")
def bank() -> PosteriorBank:
    return synthetic_bank(seed=0)


def _frame() -> pd.DataFrame:
    return pd.DataFrame({
        "state": ["H", "O", "I", "B", "O"],
        "p_H": [0.7, 0.5, 0.1, 0.1, 0.2],
        "p_O": [0.1, 0.3, 0.1, 0.1, 0.6],
        "p_I": [0.1, 0.1, 0.7, 0.2, 0.1],
        "p_B": [0.1, 0.1, 0.1, 0.6, 0.1],
        "defect_id": [None, "o-top", "i-1", "b-1", "o-bottom"],
    })


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_round_trip(tmp_path, bank, suffix):
    path = bank.write(tmp_path / f"bank{suffix}")
    back = PosteriorBank.read(path)
    np.testing.assert_array_equal(back.states, bank.states)
    np.testing.assert_allclose(back.probs, bank.probs, rtol=1e-12)
    assert back.synthetic and back.has_defects
    for s in (1, 2, 3):
        assert len(back.defects_of(s)) == len(bank.defects_of(s))


def test_string_defect_ids_and_extra_columns(tmp_path):
    df = _frame().assign(entropy=[0.1, 0.2, 0.3, 0.4, 0.5])
    b = PosteriorBank.from_frame(df, source="x")
    assert b.has_defects and len(b.defects_of(1)) == 2
    assert list(b.extra.columns) == ["entropy"]
    path = b.write(tmp_path / "b.csv")
    again = PosteriorBank.read(path)
    assert set(again.to_frame()["defect_id"].dropna()) == {"o-top", "i-1", "b-1", "o-bottom"}
    assert not again.synthetic


def test_incomplete_defect_ids_disable_persistence():
    df = _frame()
    df.loc[4, "defect_id"] = None
    b = PosteriorBank.from_frame(df)
    assert not b.has_defects
    with pytest.raises(InputError, match="defect_id"):
        b.require_defects()


@pytest.mark.parametrize(
    "edit,field",
    [
        (lambda d: d.rename(columns={"p_O": "p_X"}), "bank.p_O"),  # the paper's states read labels H, O, I, B
        (lambda d: d.drop(columns="state"), "bank.state"),
        (lambda d: d.assign(p_H=[0.7, np.nan, 0.1, 0.1, 0.2]), "bank.p_H[row 1]"),
        (lambda d: d.assign(p_H=[0.7, "x", 0.1, 0.1, 0.2]), "bank.p_H[row 1]"),
        (lambda d: d.assign(p_B=[0.1, 0.1, 0.1, 0.6, 0.3]), "bank.p[row 4]"),  # sums to 1.2
        (lambda d: d.assign(p_H=[-0.1, 0.5, 0.1, 0.1, 0.2], p_O=[0.9, 0.3, 0.1, 0.1, 0.6]), "bank.p[row 0]"),
        (lambda d: d.assign(state=["H", "O", "I", "X", "O"]), "bank.state"),
        (lambda d: d.assign(state=["H", "O", "I", "F", "O"]), "bank.state"),  # a failed state is not diagnosed
        (lambda d: d.assign(state=["H", "O", "", "B", "O"]), "bank.state[row 2]"),
        (lambda d: d.assign(state=["H", "O", "I", "I", "O"]), "bank.state"),  # no B rows
        (lambda d: d.assign(defect_id=[None, "d", "d", "b", "o"]), "bank.defect_id"),  # one defect, two states
    ],
)
def test_bad_frames(edit, field):
    """Each bad frame is refused, read alone or when bound to the paper's problem (unknown states,
    states without rows and missing labels are refused at the binding, against the config)."""
    with pytest.raises(InputError) as err:
        ObservationSource.from_config(CBMProblem.paper(), None, bank=PosteriorBank.from_frame(edit(_frame())))
    assert str(err.value).startswith(field + ":")
    assert "\n" not in str(err.value)


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        PosteriorBank.read(tmp_path / "none.csv")
    (tmp_path / "b.txt").write_text("state\n")
    with pytest.raises(InputError, match="extension"):
        PosteriorBank.read(tmp_path / "b.txt")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="bank"):
        PosteriorBank.read(tmp_path / "empty.csv")


def test_synthetic_bank_is_reproducible_and_labelled():
    a, b = synthetic_bank(seed=7), synthetic_bank(seed=7)
    np.testing.assert_array_equal(a.probs, b.probs)
    assert a.synthetic and a.source == "synthetic"
    assert not np.array_equal(a.probs, synthetic_bank(seed=8).probs)
    np.testing.assert_allclose(a.probs.sum(axis=1), 1.0)
    with pytest.raises(InputError, match="unsure"):
        synthetic_bank(unsure=[0.5, 0.5, 1.0, 0.1])


def test_pure_dirichlet_bank_has_the_confusion_as_mean():
    conf = np.array([[0.7, 0.1, 0.1, 0.1], [0.3, 0.5, 0.1, 0.1], [0.1, 0.1, 0.6, 0.2], [0.1, 0.1, 0.2, 0.6]])
    b = synthetic_bank(conf, n_defects=40, rows_per_defect=50, n_healthy=3000, defect_spread=0.0, unsure=None)
    for s in range(4):
        np.testing.assert_allclose(b.probs[b.states == s].mean(axis=0), conf[s], atol=0.01)


def test_default_synthetic_bank_resembles_the_paper(bank):
    """Fig. 6/7: H, I, B mostly right, O often read as H; Table 3: CBR0 loses against TBR."""
    c = bank.confusion()
    assert c[0, 0] > 0.5 and c[2, 2] > 0.6 and c[3, 3] > 0.6
    assert c[1, 0] > 0.3  # O read as H
    assert c[0, 2:].sum() < 0.05 and c[2:, 0].sum() < 0.05  # ambiguity pairs (H, O) and (I, B)
    # the O defects differ: some look healthy much more often than others (position vs load zone)
    o_read_h = [np.mean(bank.argmax()[(bank.states == 1) & (bank.defect_ids == d)] == 0) for d in bank.defects_of(1)]
    assert max(o_read_h) - min(o_read_h) > 0.25
    g = {p.name: evaluate_exact(CBMProblem.paper(), p, bank).cost_rate for p in (TBR(4), TBI(1), CBR0(), CBR1(0.4),
                                                                             CBR2(0.4))}
    assert g["CBR0"] > g["TBR(tau=4)"] > g["TBI(tau=1)"] > g["CBR1(eta1=0.4)"] > g["CBR2(eta2=0.4)"]


def test_columns_constant():
    assert PROB_COLUMNS == ("p_H", "p_O", "p_I", "p_B")


@settings(max_examples=80, deadline=None)
@given(
    raw=st.lists(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4), min_size=1, max_size=6),
    delta=st.sampled_from([0.0, 5e-7, -5e-7, 2e-6, -2e-6, 0.1, -0.3]),
)
def test_validator_accepts_exactly_the_valid_posteriors(raw, delta):
    p = np.array(raw) + 1e-3
    p = p / p.sum(axis=1, keepdims=True)
    p[0, 0] += delta
    base = _frame().iloc[:4].copy()  # one row per state keeps every state present
    extra = pd.DataFrame(p, columns=list(PROB_COLUMNS)).assign(state="H", defect_id=None)
    df = pd.concat([base, extra], ignore_index=True)
    valid = bool(np.all(p >= -1e-6) and np.all(p <= 1 + 1e-6) and np.all(np.abs(p.sum(axis=1) - 1) <= 1e-6))
    assert valid == (abs(delta) < 1e-6)
    try:
        b = PosteriorBank.from_frame(df)
    except InputError as err:
        assert not valid and str(err).startswith("bank.p[row 4]")
    else:
        assert valid
        np.testing.assert_allclose(b.probs.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_the_format_version_is_written_and_checked(tmp_path, suffix):
    """The decision layer writes and reads the one declared format (cbm_common.bank_format), version included."""
    from cbm_common.bank_format import SCHEMA_VERSION, read_bank_table

    bank = synthetic_bank(n_defects=3, rows_per_defect=5, seed=0)
    path = bank.write(tmp_path / f"b{suffix}")
    assert read_bank_table(path)[1] == SCHEMA_VERSION
    back = PosteriorBank.read(path)
    assert np.array_equal(back.states, bank.states) and np.allclose(back.probs, bank.probs)
    if suffix == ".csv":
        path.write_text(path.read_text().replace(f",{SCHEMA_VERSION}\n", ",99\n"))
        with pytest.raises(InputError, match=r"schema_version: unsupported bank format version"):
            PosteriorBank.read(path)


def test_a_bank_over_other_labels_reads_and_binds_through_a_label_map(tmp_path):
    """"ok / alarm" labels over a 3-state chain: read from the columns, mapped to states by the config;
    the paper's problem (labels H, O, I, B) refuses it by the missing column."""
    path = tmp_path / "ok_alarm.csv"
    path.write_text("state,p_ok,p_alarm\nnew,0.9,0.1\nworn,0.3,0.7\n")
    bank = PosteriorBank.read(path)
    assert bank.labels == ("ok", "alarm") and set(bank.state_names) == {"new", "worn"}
    with pytest.raises(InputError, match=r"bank.p_H: .*missing column for label H"):
        ObservationSource.from_config(CBMProblem.paper(), None, bank=bank)
    prob = CBMProblem([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 1.0]], states=("new", "worn", "failed"))
    bound = ObservationSource.from_config(prob, {"map": {"ok": "new", "alarm": "worn"}}, bank=bank).bank
    assert bound.state_names == ("new", "worn") and bound.fault_labels.tolist() == [False, True]
    with pytest.raises(InputError, match=r"observation.map.alarm: .*maps to no non-failed state"):
        ObservationSource.from_config(prob, {"map": {"ok": "new", "alarm": "failed"}}, bank=bank)
    with pytest.raises(InputError, match=r"observation.map.siren: .*label not in the bank"):
        ObservationSource.from_config(prob, {"map": {"siren": "worn"}}, bank=bank)
    with pytest.raises(InputError, match=r"observation.labels: .*unknown to the config"):
        ObservationSource.from_config(prob, {"labels": ["ok"], "map": {"ok": "new"}}, bank=bank)
