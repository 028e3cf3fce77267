"""The maintenance-chain generator: structure, scale-free life, bad input, and a solve checked two ways."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.finite.finite_horizon import finite_horizon_value
from cbm_pomdp.finite.hsvi import HSVI
from cbm_pomdp.finite.pbvi import PBVI
from cbm_pomdp.finite.pomdp_io import format_pomdp, parse_pomdp
from cbm_pomdp.maintenance_chain import maintenance_chain
from cbm_pomdp.results import Status


@pytest.mark.parametrize("k", [2, 8, 32])
def test_structure(k):
    m = maintenance_chain(k)
    assert (m.n_states, m.n_actions, m.n_obs, m.values) == (k + 1, 3, 8, "cost")
    assert m.actions == ("continue", "inspect", "replace") and m.states[-1] == "failed"
    np.testing.assert_array_equal(m.T[2], np.tile(np.eye(k + 1)[0], (k + 1, 1)))     # replace: a new item
    assert np.all(m.Z[:, -1, 7] == 1.0) and np.all(m.Z[:, :-1, 7] == 0.0)             # failure is evident
    assert np.all(np.triu(m.T[0]) == m.T[0]) and m.T[0, -1, -1] == 1.0               # wear only grows
    # inspection is sharper: its symbol distribution has less spread at every working level
    spread = lambda Z: (Z[:-1, :7] * (np.arange(7) - (Z[:-1, :7] * np.arange(7)).sum(1, keepdims=True)) ** 2).sum(1)  # noqa: E731
    assert np.all(spread(m.Z[1]) < spread(m.Z[0]))
    back = parse_pomdp(format_pomdp(m))
    assert back.allclose(m, atol=1e-12)


def test_mean_life_does_not_depend_on_the_number_of_levels():
    """Expected steps to failure from new under 'continue' (absorbing-chain formula), k = 8 .. 64."""
    lives = []
    for k in (8, 16, 32, 64):
        W = maintenance_chain(k).T[0][:k, :k]
        lives.append(np.linalg.solve(np.eye(k) - W, np.ones(k))[0])
    assert max(lives) / min(lives) < 1.25


def test_hsvi_and_pbvi_bracket_the_same_value():
    m = maintenance_chain(3)
    h = HSVI(rel_gap=2e-3, time_limit=60).solve(m)
    p = PBVI(abs_gap=0.05, time_limit=60).solve(m)
    assert h.status == Status.CONVERGED and h.lower <= p.upper + 1e-9 and p.lower <= h.upper + 1e-9
    # costs are >= 0, so the infinite-horizon optimum is at least the exact 3-step optimum
    fh = finite_horizon_value(m, 3, method="tree")
    assert fh.status == Status.OPTIMAL and 0.0 < fh.value <= h.upper + 1e-9


@pytest.mark.parametrize(("kwargs", "field"), [({"n_wear": 1}, "n_wear"), ({"n_wear": 4, "discount": 1.0}, "discount"),
                                               ({"n_wear": 4, "noise": 0.0}, "noise"),
                                               ({"n_wear": 4, "preventive": -1.0}, "preventive")])
def test_bad_input_names_the_parameter(kwargs, field):
    with pytest.raises(InputError) as err:
        maintenance_chain(**kwargs)
    assert err.value.field == field
