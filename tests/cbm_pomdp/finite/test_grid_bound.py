"""The .pomdp grid upper bound against REFERENCE_VALUES.md (part A) and the point-based lower bound."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.finite.grid_bound import discounted_grid_bound, mdp_bound
from cbm_pomdp.finite.model import FinitePOMDP
from cbm_pomdp.finite.pomdp_io import read_pomdp

# file: (V* lower, V* upper) from REFERENCE_VALUES.md part A (tests/data/pomdp/PROVENANCE.md); cheese.95
# and 1d are CC BY-NC files, so they run only where ../shared/pomdp-benchmarks exists
REFERENCE = {
    "tiger.95.POMDP": (19.37137, 19.37137),
    "cheese.95.POMDP": (3.48620, 3.48621),
    "paint.95.POMDP": (3.29360, 3.29360),
    "1d.POMDP": (1.26034, 1.26034),
}


@pytest.mark.pomdp_files(*REFERENCE)
def test_upper_bound_is_valid_and_tight_on_reference_files(pomdp_file, pomdp_name):
    name = pomdp_name
    lb, ub = REFERENCE[name]
    model = read_pomdp(pomdp_file(name))
    res = discounted_grid_bound(model, resolution=8 if name == "1d.POMDP" else None, time_limit=20)
    assert res.success and np.isnan(res.lower)
    assert res.upper >= lb - 1e-4  # a valid upper bound on V*(b0)
    assert res.upper <= ub + 2e-3  # and tight on these files
    assert res.upper <= mdp_bound(model).upper + 1e-9  # never looser than the fully observed MDP


def random_pomdp(seed: int, values: str = "reward") -> FinitePOMDP:
    rng = np.random.default_rng(seed)
    S, A, O = rng.integers(2, 5), rng.integers(2, 4), rng.integers(2, 4)
    T = rng.dirichlet(np.ones(S) * 0.5, size=(A, S))
    Z = rng.dirichlet(np.ones(O), size=(A, S))
    R = rng.normal(size=(A, S))
    return FinitePOMDP(T, Z, R, 0.9, values=values)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_bracket_with_point_based_lower_bound_on_random_pomdps(seed):
    model = random_pomdp(seed)
    up = discounted_grid_bound(model, max_points=150, resolution=6, time_limit=10).upper
    pb = solve(model, "pbvi", abs_gap=1e-3, time_limit=2)  # any stop: valid bounds
    assert pb.lower <= up + 1e-7
    assert up <= mdp_bound(model).upper + 1e-7


def test_cost_files_give_a_lower_bound_on_the_cost():
    rew = random_pomdp(7)
    cost = FinitePOMDP(rew.T, rew.Z, -rew.R, rew.discount, values="cost")
    r1 = discounted_grid_bound(rew, max_points=60, time_limit=10)
    r2 = discounted_grid_bound(cost, max_points=60, time_limit=10)
    assert np.isnan(r2.upper) and r2.lower == pytest.approx(-r1.upper, abs=1e-9)
    assert r2.lower <= solve(cost, "pbvi", abs_gap=1e-3, time_limit=2).upper + 1e-7


def test_bad_input():
    model = random_pomdp(1)
    with pytest.raises(InputError, match="discount"):
        discounted_grid_bound(FinitePOMDP(model.T, model.Z, model.R, 1.0))
    with pytest.raises(InputError, match="resolution"):
        discounted_grid_bound(model, resolution=10**6)
