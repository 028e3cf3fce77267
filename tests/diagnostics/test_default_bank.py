"""The embedded default bank written by diagnostics (docs/diagnostics.md): small, valid, defect-persistent."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pandas as pd
import pytest

from cbm_pomdp.observe.bank import PosteriorBank, default_bank

REF = resources.files("cbm_pomdp") / "data" / "default_bank.parquet"


@pytest.fixture(scope="module")
def frame():
    if not REF.is_file():
        pytest.skip("no embedded default bank")
    with resources.as_file(REF) as p:
        return pd.read_parquet(p), p


def test_default_bank_is_small_and_complete(frame):
    df, path = frame
    assert path.stat().st_size < 2 * 1024 * 1024
    for c in ("state", "p_H", "p_O", "p_I", "p_B", "defect_id", "entropy", "mutual_info", "position_deg"):
        assert c in df.columns, c
    p = df[["p_H", "p_O", "p_I", "p_B"]].to_numpy()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
    assert np.all(df["mutual_info"] >= 0) and np.all(df["mutual_info"] <= df["entropy"] + 1e-12)
    assert df.loc[df["state"] == "H", "defect_id"].isna().all()
    assert df.loc[df["state"] != "H", "defect_id"].notna().all()
    assert df.loc[df["state"] != "H"].groupby("defect_id").size().min() >= 2  # several signals per defect


def test_decision_layer_reads_it_as_a_diagnostics_bank(frame):
    bank = default_bank()
    assert not bank.synthetic and bank.has_defects and "diagnostics" in bank.source
    assert bank.n == len(frame[0])
    assert all(len(bank.defects_of(s)) >= 10 for s in (1, 2, 3))
    assert isinstance(PosteriorBank.read(frame[1]), PosteriorBank)
    # the physics of section 4.1: outer-race defects far outside the load zone read as healthy
    df = frame[0]
    far = (df["state"] == "O") & (df["position_deg"] > 0)
    assert (df.loc[far, "pred"] == "H").mean() > 0.9
