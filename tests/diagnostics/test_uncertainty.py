"""MC dropout: eval mode elsewhere, batched = replicated input = looped reference; entropy identities."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from diagnostics.model import Table2CNN
from diagnostics.uncertainty import entropy, mc_dropout, mc_dropout_samples, posterior_from_samples


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(3)
    return Table2CNN(dropout=0.5).eval()


@pytest.fixture(scope="module")
def x():
    return np.random.default_rng(0).normal(size=(6, 2, 128)).astype(np.float32)


def test_entropy_closed_forms():
    assert entropy(np.full(4, 0.25)) == pytest.approx(np.log(4))
    assert entropy(np.array([1.0, 0, 0, 0])) == 0.0
    assert entropy(np.array([0.5, 0.5, 0, 0])) == pytest.approx(np.log(2))


def test_mutual_information_closed_form():
    # two passes, each certain but disagreeing: mean uniform over 2, H = log 2, E[H] = 0, MI = log 2
    s = np.array([[[1.0, 0, 0, 0]], [[0, 1.0, 0, 0]]])
    post = posterior_from_samples(s, "x")
    np.testing.assert_allclose(post.probs, [[0.5, 0.5, 0, 0]])
    assert post.entropy[0] == pytest.approx(np.log(2))
    assert post.expected_entropy[0] == pytest.approx(0.0)
    assert post.mutual_info[0] == pytest.approx(np.log(2))
    # identical passes: no epistemic uncertainty
    same = posterior_from_samples(np.repeat(np.array([[[0.1, 0.2, 0.3, 0.4]]]), 5, axis=0), "x")
    assert same.mutual_info[0] == pytest.approx(0.0, abs=1e-12)
    assert same.entropy[0] == pytest.approx(same.expected_entropy[0])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 30), st.integers(1, 5), st.floats(0.05, 5.0), st.integers(0, 10_000))
def test_entropy_decomposition_property(k, n, alpha, seed):
    s = np.random.default_rng(seed).dirichlet(np.full(4, alpha), size=(k, n))
    post = posterior_from_samples(s, "x")
    direct = entropy(s.mean(axis=0)) - entropy(s).mean(axis=0)
    np.testing.assert_allclose(post.mutual_info, np.maximum(direct, 0), atol=1e-12)
    assert np.all(post.mutual_info >= 0)
    assert np.all(post.mutual_info <= post.entropy + 1e-12)
    assert np.all(post.entropy <= np.log(4) + 1e-12)
    np.testing.assert_allclose(post.probs.sum(axis=1), 1.0)


def test_only_dropout_is_active_during_passes_and_modes_are_restored(net, x):
    seen = {}

    def hook(mod, inp, out):
        seen[type(mod).__name__ + str(id(mod))] = (type(mod), mod.training)

    handles = [m.register_forward_hook(hook) for m in net.modules() if m is not net]
    try:
        net.train()  # whatever the caller's mode, MC passes use eval except dropout
        mc_dropout_samples(net, x, k=4)
    finally:
        for h in handles:
            h.remove()
    assert seen, "hooks did not fire"
    for kind, training in seen.values():
        assert training == issubclass(kind, nn.Dropout), kind
    assert net.training and all(m.training for m in net.modules())  # restored
    net.eval()


def test_batched_embedding_equals_replicated_input_exactly(net, x):
    a = mc_dropout_samples(net, x, k=16, seed=7, replicate="embedding")
    b = mc_dropout_samples(net, x, k=16, seed=7, replicate="input")
    np.testing.assert_allclose(a, b, atol=1e-6)
    assert not np.allclose(a[0], a[1])  # passes differ


def test_batched_agrees_with_a_python_loop_over_passes(net, x):
    """Naive reference: K separate forward passes with dropout on; means agree within MC error."""
    k = 600
    x = x[:3, :, :64]
    batched = mc_dropout_samples(net, x, k=k, seed=1)
    net.eval()
    net.dropout.train()
    torch.manual_seed(123)
    with torch.no_grad():
        loop = np.stack([torch.softmax(net(torch.as_tensor(x)), 1).numpy() for _ in range(k)])
    net.eval()
    se = np.sqrt(batched.var(axis=0) / k + loop.var(axis=0) / k) + 1e-9
    assert np.all(np.abs(batched.mean(0) - loop.mean(0)) < 5 * se)
    np.testing.assert_allclose(batched.std(0), loop.std(0), rtol=0.2, atol=2e-3)


def test_no_dropout_gives_the_deterministic_prediction_and_seed_reproducibility(x):
    torch.manual_seed(0)
    net0 = Table2CNN(dropout=0.0).eval()
    s = mc_dropout_samples(net0, x, k=5)
    with torch.no_grad():
        det = torch.softmax(net0(torch.as_tensor(x)), 1).numpy()
    np.testing.assert_allclose(s, np.broadcast_to(det, s.shape), atol=1e-6)
    assert mc_dropout(net0, x, k=5).mutual_info.max() < 1e-6


def test_seeded_and_global_rng_untouched(net, x):
    state = torch.get_rng_state()
    a = mc_dropout(net, x, k=20, seed=5).probs
    b = mc_dropout(net, x, k=20, seed=5).probs
    c = mc_dropout(net, x, k=20, seed=6).probs
    assert torch.equal(state, torch.get_rng_state())
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_summarised_chunk_by_chunk_is_the_summary_of_all_samples(net, x):
    """mc_dropout summarises each chunk as it comes (memory of one chunk): the same numbers as
    posterior_from_samples on the (K, N, C) samples, for chunks of 1, 4 and all windows (up to the last bit of
    a float64 sum taken in another order; one chunk, the default up to 4096 windows, is the same call)."""
    for batch in (1, 4, 4096):
        ref = posterior_from_samples(mc_dropout_samples(net, x, k=30, seed=5, batch_size=batch), "mc_dropout")
        got = mc_dropout(net, x, k=30, seed=5, batch_size=batch)
        for f in ("probs", "entropy", "expected_entropy", "mutual_info"):
            np.testing.assert_allclose(getattr(got, f), getattr(ref, f), rtol=4 * np.finfo(float).eps,
                                       atol=4 * np.finfo(float).eps)  # MI = H - E[H]: rounding of H ~ 1
        assert got.n_samples == 30


def test_passes_that_would_not_fit_are_refused_before_any_pass(net, x):
    from cbm_common import InputError

    # 1e8 passes over 6 windows: the (K, N, 4) float32 result alone is 9.6 GB
    with pytest.raises(InputError, match=r"^k: .*100000000 MC-dropout passes over 6 windows would need about"):
        mc_dropout_samples(net, x, k=100_000_000)
    # summarised per chunk, the chunk's K * 6 rows still need ~ 1e8 * 6 * (3 * 32 + 8) * 4 bytes
    with pytest.raises(InputError, match="would need about"):
        mc_dropout(net, x, k=100_000_000)
    with pytest.raises(InputError, match="k: .*integer >= 1"):
        mc_dropout(net, x, k=float("inf"))
    assert mc_dropout(net, x, k=3, max_memory=2**30).probs.shape == (6, 4)
