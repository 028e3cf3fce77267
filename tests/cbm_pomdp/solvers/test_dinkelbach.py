"""Dinkelbach over a renewal SSP: exact on finite renewal MDPs, against brute force and (1 - gamma) V_gamma."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cbm_pomdp.results import Status
from cbm_pomdp.solvers.dinkelbach import dinkelbach, rate_bounds


class FiniteRenewal:
    """Finite renewal MDP: at state s action a costs c[s, a]; the step then continues to s' w.p.
    P[a, s, s'] and renews (back to state 0) with the remaining mass. Every step has length 1."""

    def __init__(self, c: np.ndarray, P: np.ndarray) -> None:
        self.c, self.P = c, P
        self.n = c.shape[0]

    def evaluate(self, pol: np.ndarray) -> tuple[float, float]:
        """(ECC, ECL) of a deterministic policy from state 0 (linear solves)."""
        Q = self.P[pol, np.arange(self.n)]
        M = np.eye(self.n) - Q
        cost = np.linalg.solve(M, self.c[np.arange(self.n), pol])
        length = np.linalg.solve(M, np.ones(self.n))
        return float(cost[0]), float(length[0])

    def h(self, g: float) -> tuple[np.ndarray, np.ndarray]:
        """Optimal SSP values h_g and a greedy policy (policy iteration from 'always the last action')."""
        pol = np.full(self.n, self.c.shape[1] - 1)
        for _ in range(100):
            Q = self.P[pol, np.arange(self.n)]
            v = np.linalg.solve(np.eye(self.n) - Q, self.c[np.arange(self.n), pol] - g)
            q = self.c - g + np.einsum("ast,t->sa", self.P, v)
            new = q.argmin(axis=1)
            new = np.where(q[np.arange(self.n), new] < q[np.arange(self.n), pol] - 1e-12, new, pol)
            if np.array_equal(new, pol):
                return v, pol
            pol = new
        raise AssertionError("policy iteration did not converge")

    # RenewalSSP protocol (exact inner problem)
    def improve(self, g_upper: float, g_lower: float) -> None:
        self._g_lower = g_lower

    def upper(self, g: float) -> tuple[float, float, float]:
        v, pol = self.h(g)
        ecc, ecl = self.evaluate(pol)
        return float(v[0]), ecc, ecl

    def lower(self, g: float) -> float:
        return float(self.h(g)[0][0])

    def rate_floor(self) -> float:
        return -np.inf

    def discounted(self, gamma: float) -> float:
        """V_gamma(0) of the discounted problem where a renewal returns to state 0 (value iteration)."""
        V = np.zeros(self.n)
        for _ in range(200_000):
            cont = np.einsum("ast,t->sa", self.P, V)
            ren = 1.0 - self.P.sum(axis=2).T
            new = (self.c + gamma * (cont + ren * V[0])).min(axis=1)
            if np.max(np.abs(new - V)) < 1e-12 * max(1.0, np.abs(V).max()):
                return float(new[0])
            V = new
        raise AssertionError("value iteration did not converge")


def age_replacement(n: int = 6, c_p: float = 10.0, c_c: float = 50.0) -> FiniteRenewal:
    """Ages 0..n-1 with increasing hazard; actions 0 = continue, 1 = replace (forced at the last age)."""
    hazard = np.linspace(0.05, 0.6, n)
    c = np.zeros((n, 2))
    P = np.zeros((2, n, n))
    c[:, 0] = hazard * c_c
    c[:, 1] = c_p
    for k in range(n - 1):
        P[0, k, k + 1] = 1.0 - hazard[k]
    c[n - 1, 0] = c_c * hazard[-1] + (1 - hazard[-1]) * c_p  # continuing at the last age renews anyway
    return FiniteRenewal(c, P)


def random_renewal(seed: int, n: int = 5, a: int = 3) -> FiniteRenewal:
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(n + 1), size=(a, n))[..., :n] * 0.9  # renewal probability >= 0.1 per step
    c = rng.uniform(0.0, 10.0, size=(n, a))
    return FiniteRenewal(c, P)


def brute_force(m: FiniteRenewal) -> float:
    best = math.inf
    for pol in itertools.product(range(m.c.shape[1]), repeat=m.n):
        ecc, ecl = m.evaluate(np.array(pol))
        best = min(best, ecc / ecl)
    return best


@pytest.mark.parametrize("model", [age_replacement(), random_renewal(1), random_renewal(2)])
def test_dinkelbach_finds_the_brute_force_optimum(model):
    g_star = brute_force(model)
    ecl_max = 1.0 / 0.1 if model.c.shape[1] == 3 else float(model.n)
    res = dinkelbach(model, g0=float(model.c.max()), ecl_max=ecl_max, gap=1e-12, time_limit=10)
    assert res.status == Status.CONVERGED
    assert res.lower <= g_star + 1e-9 and g_star <= res.upper + 1e-9
    assert res.upper == pytest.approx(g_star, rel=1e-9)
    assert res.n_iter <= 10  # superlinear: a handful of iterations
    assert res.ecc / res.ecl == pytest.approx(g_star, rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("model", [age_replacement(), random_renewal(3)])
def test_discounted_values_approach_the_average_cost(model):
    """(1 - gamma) V_gamma(0) -> g* with an O(1 - gamma) error."""
    g_star = brute_force(model)
    errs = [abs((1 - gm) * model.discounted(gm) - g_star) for gm in (0.99, 0.999)]
    assert errs[1] < errs[0] / 5
    assert errs[1] < 0.02 * g_star


def test_rate_bounds_contain_the_optimum_for_any_bracket():
    model = random_renewal(4)
    g_star = brute_force(model)
    ecl_max = 10.0
    rng = np.random.default_rng(0)
    for g in rng.uniform(0.2 * g_star, 3.0 * g_star, size=40):
        h = float(model.h(g)[0][0])
        for slack in (0.0, 0.1, 1.0):
            lo, hi = rate_bounds(g, h - slack, h + slack, ecl_max)
            assert lo <= g_star + 1e-9 <= hi + 2e-9
        # the sign of h_g alone brackets g*
        assert (h > 0) == (g < g_star)


def test_time_limit_is_reported_not_convergence():
    class Slow(FiniteRenewal):
        def lower(self, g):  # a loose lower bound: never certifies the gap
            return super().lower(g) - 1.0

    m = age_replacement()
    slow = Slow(m.c, m.P)
    res = dinkelbach(slow, g0=10.0, ecl_max=6.0, gap=1e-6, time_limit=0.05)
    assert res.status == Status.TIME_LIMIT
    assert res.lower < brute_force(m) <= res.upper + 1e-9
