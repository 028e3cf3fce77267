"""AlphaVectorPolicy: act/value in both senses, .alpha save/load, belief update, Monte Carlo vs Bellman value."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.finite.alpha import AlphaVectorPolicy
from cbm_pomdp.finite.model import FinitePOMDP


def tiger(values: str = "reward") -> FinitePOMDP:
    T = np.array([np.eye(2), np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    Z = np.array([[[0.85, 0.15], [0.15, 0.85]], np.full((2, 2), 0.5), np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]])
    return FinitePOMDP(T, Z, R if values == "reward" else -R, 0.95, values=values,
                       actions=("listen", "open-left", "open-right"))


@pytest.fixture(scope="module")
def solved():
    return solve(tiger(), "pbvi", abs_gap=1e-4, time_limit=30)


def test_act_and_value_both_senses():
    al = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.6]])
    p = AlphaVectorPolicy(al, [0, 1, 2])
    assert p.act(np.array([0.9, 0.1])) == 0 and p.act(np.array([0.5, 0.5])) == 2
    assert p.value(np.array([0.5, 0.5])) == pytest.approx(0.6)
    np.testing.assert_array_equal(p.act(np.array([[0.9, 0.1], [0.1, 0.9]])), [0, 1])
    c = AlphaVectorPolicy(al, [0, 1, 2], values="cost")
    assert c.act(np.array([0.5, 0.5])) in (0, 1) and c.value(np.array([0.5, 0.5])) == pytest.approx(0.5)
    with pytest.raises(InputError):
        AlphaVectorPolicy(al, [0, 1])
    with pytest.raises(InputError, match="model"):
        p.update(np.array([0.5, 0.5]), 0, 0)


def test_tiger_policy_listens_then_opens(solved):
    p = solved.policy
    b = p.initial_belief()
    assert p.model.actions[p.act(b)] == "listen"
    b = p.update(b, 0, 0)                       # hear left once: 0.85
    assert p.model.actions[p.act(b)] == "listen"
    b = p.update(b, 0, 0)                       # twice: 0.97 -> open the right door
    assert p.model.actions[p.act(b)] == "open-right"
    assert p.value(p.initial_belief()) == pytest.approx(solved.value)


def test_save_load_round_trip(tmp_path, solved):
    solved.policy.save(tmp_path / "tiger.alpha")
    back = AlphaVectorPolicy.load(tmp_path / "tiger.alpha", model=solved.policy.model)
    np.testing.assert_array_equal(back.alphas, solved.policy.alphas)
    np.testing.assert_array_equal(back.actions, solved.policy.actions)
    with pytest.raises(InputError):
        AlphaVectorPolicy.load(tmp_path / "tiger.alpha", model=FinitePOMDP(np.ones((1, 1, 1)), np.ones((1, 1, 1)),
                                                                            np.zeros((1, 1)), 0.9))


def test_monte_carlo_return_matches_bellman_value(solved):
    """Simulated discounted return (independent of the backups) covers the certified value of the policy."""
    est = solved.policy.simulate(n_runs=4000, max_steps=200, seed=1)
    assert est.n == 4000 and est.half_width < 1.5
    assert est.lo - 0.05 <= solved.value <= est.hi + 0.05       # 0.95**200 * 100 < 0.004 truncation
    cost = solve(tiger("cost"), "pbvi", abs_gap=1e-3, time_limit=30).policy.simulate(n_runs=2000, max_steps=200, seed=2)
    assert cost.lo - 0.05 <= -solved.value <= cost.hi + 0.05


def test_terminal_states_end_runs():
    T = np.array([[[0.0, 1.0], [0.0, 1.0]]])
    m = FinitePOMDP(T, np.ones((1, 2, 1)), np.array([[1.0, 5.0]]), 0.5, [1.0, 0.0])
    p = AlphaVectorPolicy(np.zeros((1, 2)), [0], model=m)
    assert p.simulate(n_runs=10, max_steps=50, terminal=[1]).mean == pytest.approx(1.0)
    assert p.simulate(n_runs=10, max_steps=50).mean == pytest.approx(1.0 + 5.0 * (1 - 0.5**49) / (1 - 0.5) * 0.5)
