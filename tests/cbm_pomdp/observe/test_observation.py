"""Observation model: encoders, estimation from a bank, smoothing, persistence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.observe.bank import PosteriorBank, synthetic_bank
from cbm_pomdp.observe.observation import ETA_GRID, ObservationModel, encode_bins


@pytest.fixture(scope="module")
def bank() -> PosteriorBank:
    return synthetic_bank(seed=3)


def test_argmax_model_is_the_confusion_matrix(bank):
    obs = ObservationModel.from_bank(bank, kind="argmax", smoothing=0.0)
    np.testing.assert_allclose(obs.Z, bank.confusion(), atol=1e-12)


def test_smoothing_is_additive(bank):
    a = 0.5
    obs = ObservationModel.from_bank(bank, kind="argmax", smoothing=a)
    counts = bank.confusion(normalize=False)
    np.testing.assert_allclose(obs.Z, (counts + a) / (counts.sum(1, keepdims=True) + 4 * a))
    assert np.all(obs.Z > 0)


def test_bins_count_edges_strictly_below_max():
    edges = np.array([0.4, 0.6])
    p = np.array([[0.4, 0.3, 0.2, 0.1], [0.1, 0.6, 0.2, 0.1], [0.05, 0.05, 0.61, 0.29], [0.3, 0.3, 0.2, 0.2]])
    # max 0.4 -> bin 0 (0, 0.4]; 0.6 -> bin 1 (0.4, 0.6]; 0.61 -> bin 2; ties -> H
    np.testing.assert_array_equal(encode_bins(p, edges), [0, 3 + 1, 6 + 2, 0])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 1.0), min_size=4, max_size=4), st.sampled_from(ETA_GRID))
def test_cbr1_is_a_function_of_the_symbol(raw, eta):
    """CBR1(eta) for eta in the grid decides the same for every posterior with the same symbol."""
    p = np.array(raw) / np.sum(raw)
    n = 4 * (len(ETA_GRID) + 1)
    obs = ObservationModel(np.full((4, n), 1 / n), kind="bins", edges=np.array(ETA_GRID))
    o = int(obs.encode(p)[0])
    s_hat, j = divmod(o, obs.n_bins)
    k = ETA_GRID.index(eta)
    by_symbol = s_hat > 0 and j > k  # max p > eta  <=>  edges[0..k] all lie below max p
    cbr1 = bool(np.argmax(p) > 0 and p.max() > eta)  # the paper's CBR1 rule
    assert by_symbol == cbr1


def test_kmeans_is_seeded_and_maps_codes_to_themselves(bank):
    a = ObservationModel.from_bank(bank, kind="kmeans", n_codes=8, seed=1)
    b = ObservationModel.from_bank(bank, kind="kmeans", n_codes=8, seed=1)
    np.testing.assert_array_equal(a.codebook, b.codebook)
    np.testing.assert_array_equal(a.encode(a.codebook), np.arange(8))
    assert a.Z.shape == (4, 8)


def test_round_trip(bank):
    for kind in ("bins", "argmax", "kmeans"):
        obs = ObservationModel.from_bank(bank, kind=kind, n_codes=5)
        back = ObservationModel.from_dict(obs.to_dict())
        np.testing.assert_allclose(back.Z, obs.Z, rtol=1e-14)
        np.testing.assert_array_equal(back.encode(bank.probs), obs.encode(bank.probs))


def test_bad_input(bank):
    with pytest.raises(InputError, match="observation.kind"):
        ObservationModel.from_bank(bank, kind="nope")
    with pytest.raises(InputError, match="smoothing"):
        ObservationModel.from_bank(bank, smoothing=-1)
    with pytest.raises(InputError, match=r"Z\[1\]"):
        ObservationModel(np.array([[1.0, 0.0], [0.5, 0.6], [1.0, 0.0], [0.0, 1.0]]))
