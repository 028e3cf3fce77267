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
