"""Training: grouped split without leakage, determinism for a seed, model directory round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from diagnostics.modeldir import load_model, save_model
from diagnostics.predict import METHODS, predict_posterior
from diagnostics.train import TrainConfig, fit, grouped_split

from ._synth import synth_recordings

CFG = TrainConfig(f_cutoff_hz=500.0, max_epochs=12, patience=12, seed=4, n_members=2, lr=0.01)


@pytest.fixture(scope="module")
def data():
    return synth_recordings(n_healthy=16, n_defects=4, per_defect=3, duration=0.25, amp=1.5)


@pytest.fixture(scope="module")
def trained(data):
    return fit(data, CFG)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(1, 4)), min_size=2, max_size=25), st.integers(0, 99),
       st.floats(0.1, 0.6))
def test_grouped_split_never_splits_a_defect(groups, seed, frac):
    labels, ids = [], []
    for g, (c, size) in enumerate(groups):
        labels += [c] * size
        ids += [-1 if c == 0 else g] * size
    labels, ids = np.array(labels), np.array(ids)
    tr, va = grouped_split(labels, ids, frac, seed)
    assert sorted(np.concatenate([tr, va]).tolist()) == list(range(len(labels)))
    assert not set(ids[tr][ids[tr] >= 0]) & set(ids[va][ids[va] >= 0])
    for c in np.unique(labels):  # every class with >= 2 groups keeps one on each side
        n_groups = len(np.unique(np.where(ids >= 0, ids, -1 - np.arange(len(ids)))[labels == c]))
        if n_groups >= 2:
            assert np.any(labels[tr] == c) and np.any(labels[va] == c)


def test_split_rejects_a_defect_shared_by_two_classes():
    with pytest.raises(InputError, match="defect"):
        grouped_split(np.array([1, 2, 1, 1]), np.array([0, 0, 1, 2]), 0.5)


def test_training_learns_and_is_deterministic(data, trained):
    assert trained.metrics["n_val"] > 0 and trained.metrics["best_epoch"] >= 1
    again = fit(data, CFG)
    for (k, a), b in zip(trained.model.state_dict().items(), again.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert trained.temperature == again.temperature
    test = synth_recordings(n_healthy=16, n_defects=4, per_defect=3, duration=0.25, amp=1.5, seed=9)
    acc = np.mean(predict_posterior(trained, test).pred == test.labels)
    assert acc > 0.5  # chance is 0.25 (16 H of 52: always-H gives 0.31)


def test_model_directory_roundtrip_with_weights_only(tmp_path, data, trained):
    d = save_model(trained, tmp_path / "model")
    names = sorted(p.name for p in d.iterdir())
    assert names == ["config.json", "members", "metrics.json", "normalization.npz", "ood.npz", "weights.pt"]
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["schema_version"] == 1 and cfg["features"]["f_cutoff_hz"] == 500.0 and cfg["n_members"] == 2
    state = torch.load(d / "weights.pt", weights_only=True)
    assert set(state) == set(trained.model.state_dict())
    back = load_model(d, device="cpu")
    for m in METHODS:
        a = predict_posterior(trained, data, method=m, k=10)
        b = predict_posterior(back, data, method=m, k=10)
        np.testing.assert_allclose(a.probs, b.probs, atol=1e-6)
        assert a.method == m and np.all(a.mutual_info >= 0)
    assert predict_posterior(back, data, method="temperature").mutual_info.max() == 0.0
    assert predict_posterior(back, data, method="ensemble").n_samples == 2


def test_load_rejects_non_model_dirs(tmp_path):
    with pytest.raises(InputError, match="model directory"):
        load_model(tmp_path / "nope")
    with pytest.raises(InputError, match="config.json"):
        load_model(tmp_path)
    with pytest.raises(InputError, match="method"):
        predict_posterior(tmp_path, np.zeros((1, 2, 10)), method="bayes")
