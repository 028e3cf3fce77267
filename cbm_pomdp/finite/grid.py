"""Freudenthal (Kuhn) triangulation of the probability simplex and vectorised barycentric coordinates.

The grid of resolution ``m`` over the simplex of ``n`` states holds the beliefs ``b = k / m`` with
integer ``k >= 0``, ``sum k = m``: ``C(m + n - 1, n - 1)`` points (5456 for ``n = 4``, ``m = 30``).

Lovejoy's algorithm (Lovejoy 1991, "Computationally feasible bounds for partially observed Markov
decision processes", Oper. Res. 39(1); Freudenthal 1942, Kuhn 1960)
---------------------------------------------------------------------------------------------
Map a belief to the cumulative coordinates ``x_i = m * sum_{j >= i} b_j`` (``i = 0..n-1``), so that
``m = x_0 >= x_1 >= ... >= x_{n-1} >= 0``; grid points are exactly the integer ``x``. With the base
``v = floor(x)`` and the fractional part ``d = x - v``, sort ``d`` in decreasing order (permutation
``p``). The simplex of the Freudenthal triangulation containing ``x`` has the ``n`` vertices
``v^0 = v``, ``v^k = v^{k-1} + e_{p_k}`` (``k = 1..n-1``) and the barycentric weights
``lambda_k = d_{p_k} - d_{p_{k+1}}`` (``d_{p_n} := 0``), ``lambda_0 = 1 - d_{p_1}``; they are >= 0,
sum to 1 and reproduce ``x`` (hence ``b``) exactly: ``sum_k lambda_k v^k = x``. (``x_0 = m`` is an
integer, so ``d_0 = 0`` sorts last and ``v^k`` stays a valid grid point.) A grid point maps onto
itself with weight 1.

Indexing: a grid point is ranked by the combinatorial number system applied to the strictly
decreasing ``y_i = x_i + (n - 1 - i)``, ``i = 1..n-1``: ``rank = sum_i C(y_i, n - i)``, a bijection
onto ``0..C(m+n-1, n-1) - 1`` computed with one table lookup per coordinate (vectorised).

Why our own code: no Python package offers the Freudenthal triangulation with batch barycentric
coordinates (scipy's Delaunay would triangulate the points but is ambiguous on this degenerate grid
and far slower).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import comb

import numpy as np

from cbm_common import InputError

__all__ = ["FreudenthalGrid", "barycentric_loop", "n_grid_points"]

#: Beliefs whose cumulative coordinate is within this of an integer are snapped onto it.
SNAP = 1e-13


def n_grid_points(n: int, m: int) -> int:
    """``C(m + n - 1, n - 1)``: the number of grid points at resolution ``m`` over ``n`` states."""
    return comb(int(m) + int(n) - 1, int(n) - 1)


@dataclass(frozen=True, eq=False)
class FreudenthalGrid:
    """The Freudenthal grid of resolution ``m`` over the simplex of ``n`` states.

    Attributes
    ----------
    n, m:
        Number of states and resolution.
    points:
        ``(N, n)`` grid beliefs, ordered by rank (:meth:`rank`).
    """

    n: int
    m: int

    def __post_init__(self) -> None:
        n, m = int(self.n), int(self.m)
        if n < 1:
            raise InputError("grid.n", self.n, "needs at least one state")
        if m < 1:
            raise InputError("resolution", self.m, "must be an integer >= 1")
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "m", m)
        # binomial table C(y, k) for y <= m + n - 2, k <= n - 1
        top = m + n
        table = np.zeros((top + 1, n + 1), dtype=np.int64)
        for y in range(top + 1):
            for k in range(n + 1):
                table[y, k] = comb(y, k)
        table.setflags(write=False)
        object.__setattr__(self, "_binom", table)
        object.__setattr__(self, "points", self._enumerate())

    @property
    def size(self) -> int:
        return n_grid_points(self.n, self.m)

    def _enumerate(self) -> np.ndarray:
        n, m = self.n, self.m
        if n == 1:
            return np.ones((1, 1))
        bars = np.array(list(itertools.combinations(range(m + n - 1), n - 1)), dtype=np.int64)
        edges = np.concatenate([np.full((len(bars), 1), -1), bars, np.full((len(bars), 1), m + n - 1)], axis=1)
        k = np.diff(edges, axis=1) - 1  # (N, n) compositions of m
        x = self._cumulative_int(k)
        order = np.argsort(self.rank(x))
        pts = k[order] / m
        pts.setflags(write=False)
        return pts

    @staticmethod
    def _cumulative_int(k: np.ndarray) -> np.ndarray:
        return np.cumsum(k[:, ::-1], axis=1)[:, ::-1]

    def rank(self, x: np.ndarray) -> np.ndarray:
        """``(...)`` ranks of integer cumulative coordinates ``x`` ``(..., n)`` (``x_0 = m``)."""
        x = np.asarray(x, dtype=np.int64)
        n = self.n
        if n == 1:
            return np.zeros(x.shape[:-1], dtype=np.int64)
        i = np.arange(1, n)
        y = x[..., 1:] + (n - 1 - i)
        return self._binom[y, n - i].sum(axis=-1)

    def index_of(self, B: np.ndarray) -> np.ndarray:
        """``(N,)`` grid index of beliefs that are grid points (raises otherwise)."""
        B = self._as_beliefs(B)
        x = self.m * np.cumsum(B[:, ::-1], axis=1)[:, ::-1]
        xr = np.rint(x)
        if np.max(np.abs(x - xr), initial=0.0) > 1e-8:
            raise InputError("belief", "off-grid", f"not a point of the resolution-{self.m} grid")
        return self.rank(xr)

    def barycentric(self, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vertices and weights of the Freudenthal simplex containing each belief.

        Parameters
        ----------
        B:
            ``(N, n)`` beliefs (rows on the simplex; tiny negative rounding is clipped).

        Returns
        -------
        idx:
            ``(N, n)`` int64 grid indices of the simplex's vertices.
        lam:
            ``(N, n)`` barycentric weights (>= 0, rows sum to 1) with
            ``lam @ points[idx] == B`` row by row (to rounding).
        """
        B = self._as_beliefs(B)
        N, n = B.shape
        x = self.m * np.cumsum(B[:, ::-1], axis=1)[:, ::-1]
        x[:, 0] = self.m
        xr = np.rint(x)
        x = np.where(np.abs(x - xr) < SNAP * self.m, xr, x)
        v = np.floor(x)
        d = x - v
        key = d.copy()
        key[:, 0] = -1.0  # x_0 = m is integral: keep coordinate 0 last so that no vertex leaves the simplex
        order = np.argsort(-key, axis=1, kind="stable")  # decreasing fractional parts
        ds = np.take_along_axis(d, order, axis=1)
        lam = np.empty((N, n))
        lam[:, 0] = 1.0 - ds[:, 0]
        lam[:, 1:] = ds[:, :-1] - ds[:, 1:]
        # vertices: v^k = v + sum_{j <= k} e_{order_j}
        steps = np.zeros((N, n, n), dtype=np.int64)
        if n > 1:
            onehot = np.zeros((N, n - 1, n), dtype=np.int64)
            onehot[np.arange(N)[:, None], np.arange(n - 1)[None, :], order[:, : n - 1]] = 1
            steps[:, 1:, :] = np.cumsum(onehot, axis=1)
        verts = v.astype(np.int64)[:, None, :] + steps
        lam = np.clip(lam, 0.0, 1.0)
        # A vertex can leave the simplex only when x_1 = m exactly, and it then has weight 0: point
        # every zero-weight vertex at v^0 (a valid grid point) so that indices are always in range.
        verts = np.where((lam > 0)[:, :, None], verts, verts[:, :1, :])
        return self.rank(verts), lam

    def _as_beliefs(self, B: np.ndarray) -> np.ndarray:
        B = np.atleast_2d(np.asarray(B, dtype=float))
        if B.ndim != 2 or B.shape[1] != self.n:
            raise InputError("belief", B.shape, f"beliefs must be (N, {self.n})")
        if not np.all(np.isfinite(B)) or B.min() < -1e-9 or np.max(np.abs(B.sum(axis=1) - 1.0)) > 1e-8:
            raise InputError("belief", "not a distribution", "rows must be >= 0 and sum to 1")
        B = np.clip(B, 0.0, None)
        return B / B.sum(axis=1, keepdims=True)

    def interpolate(self, values: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Piecewise-linear interpolant of grid ``values`` ``(N_grid, ...)`` at beliefs ``B`` ``(N, n)``."""
        idx, lam = self.barycentric(B)
        vals = np.asarray(values)[idx]  # (N, n, ...)
        return np.einsum("nk,nk...->n...", lam, vals)


def barycentric_loop(grid: FreudenthalGrid, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference implementation of :meth:`FreudenthalGrid.barycentric` with Python loops (slow).

    Kept as the baseline of ``benchmarks/bench_grid_lp.py``; same output layout ``(idx, lam)``.
    """
    B = grid._as_beliefs(B)
    N, n = B.shape
    m = grid.m
    idx = np.zeros((N, n), dtype=np.int64)
    lam = np.zeros((N, n))
    for r in range(N):
        x = [m * float(B[r, j:].sum()) for j in range(n)]
        x[0] = float(m)
        x = [float(round(v)) if abs(v - round(v)) < SNAP * m else v for v in x]
        v = [int(np.floor(xi)) for xi in x]
        d = [xi - vi for xi, vi in zip(x, v, strict=True)]
        order = sorted(range(1, n), key=lambda i, d=d: (-d[i], i))
        ds = [d[i] for i in order] + [0.0]
        w = [1.0 - ds[0]] + [ds[k] - ds[k + 1] for k in range(n - 1)]
        vert = list(v)
        base = int(grid.rank(np.array(vert)))
        for k in range(n):
            if k > 0:
                vert[order[k - 1]] += 1
            lam[r, k] = min(max(w[k], 0.0), 1.0)
            idx[r, k] = int(grid.rank(np.array(vert))) if lam[r, k] > 0 else base
    return idx, lam
