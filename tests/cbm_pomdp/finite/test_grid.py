"""The Freudenthal grid: counts, ranks, barycentric coordinates (against a loop reference and geometry)."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.finite.grid import FreudenthalGrid, n_grid_points


def loop_barycentric(b: np.ndarray, m: int) -> dict[tuple, float]:
    """Lovejoy's algorithm for one belief, written out with loops: {grid point (as k-tuple): weight}."""
    n = len(b)
    x = [m * sum(b[j:]) for j in range(n)]
    x[0] = m
    v = [int(np.floor(xi + 1e-12)) for xi in x]
    d = [xi - vi for xi, vi in zip(x, v, strict=True)]
    d[0] = 0.0
    order = sorted(range(1, n), key=lambda i: (-d[i], i))
    out: dict[tuple, float] = {}
    vert = list(v)
    ds = [d[i] for i in order] + [0.0]
    weights = [1.0 - ds[0]] + [ds[k] - ds[k + 1] for k in range(n - 1)]
    for k in range(n):
        if k > 0:
            vert[order[k - 1]] += 1
        if weights[k] > 1e-9:  # (rounding residues near faces)
            key = tuple(vert[j] - (vert[j + 1] if j + 1 < n else 0) for j in range(n))
            out[key] = out.get(key, 0.0) + weights[k]
    return out


def test_counts_and_ranks():
    for n, m in [(1, 3), (2, 5), (3, 4), (4, 30), (6, 3)]:
        g = FreudenthalGrid(n, m)
        assert g.size == comb(m + n - 1, n - 1) == n_grid_points(n, m) == len(g.points)
        assert np.allclose(g.points.sum(axis=1), 1.0)
        assert np.allclose(g.points * m, np.rint(g.points * m))
        assert len(np.unique(g.points, axis=0)) == g.size
        np.testing.assert_array_equal(g.index_of(g.points), np.arange(g.size))
    assert FreudenthalGrid(4, 30).size == 5456


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(1, 12), st.integers(0, 2**31 - 1), st.sampled_from([0.2, 1.0, 5.0]))
def test_barycentric_reproduces_beliefs_and_matches_loop_reference(n, m, seed, conc):
    rng = np.random.default_rng(seed)
    B = rng.dirichlet(np.full(n, conc), size=20)
    B[0] = np.eye(n)[rng.integers(n)]  # a vertex
    B[1] = np.rint(B[1] * m) / m  # maybe a grid point (if the rounding sums to 1)
    if abs(B[1].sum() - 1) > 1e-12:
        B[1] = B[2]
    g = FreudenthalGrid(n, m)
    idx, lam = g.barycentric(B)
    assert idx.min() >= 0 and idx.max() < g.size
    assert lam.min() >= 0 and np.allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", lam, g.points[idx]), B, atol=1e-12)
    for i in range(len(B)):
        ref = loop_barycentric(B[i], m)
        got: dict[tuple, float] = {}
        for j, w in zip(idx[i], lam[i], strict=True):
            if w > 1e-9:
                key = tuple(np.rint(g.points[j] * m).astype(int))
                got[key] = got.get(key, 0.0) + w
        assert got.keys() == ref.keys()
        for k in ref:
            assert got[k] == pytest.approx(ref[k], abs=1e-11)


def test_vertices_form_a_kuhn_simplex():
    """In cumulative coordinates x the vertices are a chain v^0 < v^1 < ... of 0/1 steps (Kuhn simplex)."""
    g = FreudenthalGrid(4, 7)
    B = np.random.default_rng(0).dirichlet(np.ones(4), size=500)
    idx, lam = g.barycentric(B)
    inner = (lam > 1e-9).all(axis=1)
    assert inner.sum() > 400
    for row in idx[inner]:
        K = np.rint(g.points[row] * 7).astype(int)
        X = np.cumsum(K[:, ::-1], axis=1)[:, ::-1]
        steps = np.diff(X, axis=0)
        assert np.all((steps == 0) | (steps == 1)) and np.all(steps.sum(axis=1) == 1)
        assert np.all(X[:, 0] == 7)


def test_interpolation_exact_for_linear_and_below_concave():
    g = FreudenthalGrid(4, 6)
    rng = np.random.default_rng(1)
    B = rng.dirichlet(np.ones(4), size=300)
    w = rng.normal(size=4)
    np.testing.assert_allclose(g.interpolate(g.points @ w, B), B @ w, atol=1e-12)
    concave = lambda X: -np.sum(X * np.log(np.clip(X, 1e-300, None)), axis=1)  # entropy  # noqa: E731
    assert np.all(g.interpolate(concave(g.points), B) <= concave(B) + 1e-12)


def test_grid_points_map_onto_themselves():
    g = FreudenthalGrid(4, 30)
    idx, lam = g.barycentric(g.points)
    top = lam.argmax(axis=1)
    assert np.all(lam.max(axis=1) == 1.0)
    np.testing.assert_array_equal(idx[np.arange(g.size), top], np.arange(g.size))


def test_bad_input():
    with pytest.raises(InputError, match="resolution"):
        FreudenthalGrid(4, 0)
    g = FreudenthalGrid(4, 3)
    with pytest.raises(InputError, match="belief"):
        g.barycentric(np.array([[0.5, 0.5, 0.5, 0.0]]))
    with pytest.raises(InputError, match="belief"):
        g.barycentric(np.ones((2, 3)) / 3)
    with pytest.raises(InputError, match="grid"):
        g.index_of(np.array([[0.5, 0.5, 0.0, 0.0]]))


def test_loop_baseline_agrees_with_vectorised():
    from cbm_pomdp.finite.grid import barycentric_loop

    g = FreudenthalGrid(4, 9)
    B = np.vstack([np.random.default_rng(2).dirichlet(np.ones(4), size=200), g.points[::7]])
    i1, l1 = g.barycentric(B)
    i2, l2 = barycentric_loop(g, B)
    np.testing.assert_allclose(l1, l2, atol=1e-14)
    np.testing.assert_array_equal(np.where(l1 > 0, i1, -1), np.where(l2 > 0, i2, -1))
