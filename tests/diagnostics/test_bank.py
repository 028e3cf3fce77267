"""Bank writer: the columns the decision layer reads, valid probabilities, CSV/Parquet round trips."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cbm_common import InputError
from cbm_pomdp.observe.bank import PosteriorBank
from diagnostics.bank import bank_frame, write_bank
from diagnostics.uncertainty import posterior_from_samples


def _post(n=12, k=5, seed=0):
    s = np.random.default_rng(seed).dirichlet(np.ones(4), size=(k, n)).astype(np.float32)
    return posterior_from_samples(s, "mc_dropout")


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_bank_roundtrip_through_the_decision_layer_reader(tmp_path, suffix):
    post = _post()
    labels = np.repeat(np.arange(4), 3)
    ids = np.where(labels > 0, 10 + labels, -1)
    meta = pd.DataFrame({"position_deg": np.linspace(-90, 90, 12), "defect": ["x"] * 12})
    frame = bank_frame(post, labels, ids, meta=meta)
    assert list(frame.columns[:6]) == ["state", "p_H", "p_O", "p_I", "p_B", "defect_id"]
    for c in ("entropy", "expected_entropy", "mutual_info", "pred", "position_deg"):
        assert c in frame.columns
    p = write_bank(frame, tmp_path / f"bank{suffix}")
    bank = PosteriorBank.read(p)
    np.testing.assert_allclose(bank.probs, post.probs, atol=1e-6)
    np.testing.assert_array_equal(bank.states, labels)
    assert bank.has_defects and len(bank.defects_of(1)) == 1
    back = pd.read_csv(p) if suffix == ".csv" else pd.read_parquet(p)
    assert back["defect_id"].isna().tolist() == (labels == 0).tolist()
    np.testing.assert_allclose(back["mutual_info"], post.mutual_info, atol=1e-9)
    np.testing.assert_allclose(back[["p_H", "p_O", "p_I", "p_B"]].sum(axis=1), 1.0, atol=1e-12)


def test_bank_without_labels_has_no_state_column():
    frame = bank_frame(_post(n=3))
    assert "state" not in frame.columns and frame["defect_id"].isna().all()


def test_bad_extension_and_no_partial_file(tmp_path):
    frame = bank_frame(_post(n=3))
    with pytest.raises(InputError, match="extension"):
        write_bank(frame, tmp_path / "bank.txt")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- the declared format
def test_format_helpers_round_trip_any_labels():
    from cbm_common.bank_format import BankLayout, labels_from_columns, prob_column
    from cbm_common.labels import DIAGNOSTIC_LABELS

    assert BankLayout().required == ("state", "p_H", "p_O", "p_I", "p_B", "defect_id")
    for labels in (("H", "O", "I"), ("H", "B"), ("ok", "worn", "cracked_2")):
        cols = ["state", *(prob_column(v) for v in labels), "defect_id", "entropy"]
        assert labels_from_columns(cols) == labels
    assert labels_from_columns(BankLayout().required) == DIAGNOSTIC_LABELS
    for bad in (["state"], ["p_a", "p_a"], ["p_bad label"], ["p_unknown"]):
        with pytest.raises(InputError):
            labels_from_columns(bad)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_subset_bank_has_exactly_its_labels_and_a_version(tmp_path, suffix):
    from cbm_common.bank_format import SCHEMA_VERSION
    from diagnostics.bank import read_bank_version

    s = np.random.default_rng(0).dirichlet(np.ones(3), size=(4, 9))
    post = posterior_from_samples(s, "mc_dropout")
    frame = bank_frame(post, np.array(list("HOIHOIHOI")), classes=("H", "O", "I"), ood_score=np.linspace(0, 2, 9),
                       reject=1.5)
    assert [c for c in frame.columns if c.startswith("p_")] == ["p_H", "p_O", "p_I"]
    assert (frame["pred"] == "unknown").sum() == int(np.sum(np.linspace(0, 2, 9) > 1.5))
    p = write_bank(frame, tmp_path / f"b{suffix}")
    assert read_bank_version(p) == SCHEMA_VERSION
    back = pd.read_csv(p) if suffix == ".csv" else pd.read_parquet(p)
    np.testing.assert_allclose(back[["p_H", "p_O", "p_I"]], post.probs, atol=1e-12)
    with pytest.raises(InputError, match="not a label"):
        bank_frame(post, np.array(list("HOIHOIHOB")), classes=("H", "O", "I"))


def test_banks_without_a_version_read_as_version_1(tmp_path):
    from diagnostics.bank import read_bank_version

    frame = bank_frame(_post(n=4), np.arange(4))
    frame.to_csv(tmp_path / "old.csv", index=False)
    frame.to_parquet(tmp_path / "old.parquet", index=False)
    assert read_bank_version(tmp_path / "old.csv") == 1 and read_bank_version(tmp_path / "old.parquet") == 1
    assert PosteriorBank.read(tmp_path / "old.csv").probs.shape == (4, 4)
