"""The CBM belief policy: protocol vs compiled kernel, persistence, Monte Carlo cost inside the bounds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.evaluation.montecarlo import evaluate_mc, simulate_cycles
from cbm_pomdp.model import Action, CBMProblem, State
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.protocols import Policy
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.specs import parse_policy_spec

#: The belief of a new component of the paper's case (all mass on H).
NEW = np.array([1.0, 0.0, 0.0, 0.0])

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return default_bank()


@pytest.fixture(scope="module")
def solved(bank):
    """Unsmoothed model: its observation law is exactly the bank's i.i.d. law, as in the simulation."""
    obs = ObservationModel.from_bank(bank, smoothing=0.0)
    return RenewalPBVI(rel_gap=1e-3, time_limit=60).solve(MaintenancePOMDP(PAPER, obs))


def test_is_a_policy(solved):
    pol = solved.policy
    assert isinstance(pol, Policy)
    np.testing.assert_array_equal(pol.initial_info(), NEW)
    # a clean inspection resets the belief; otherwise the filter moves it
    p = np.array([0.2, 0.7, 0.05, 0.05])
    assert np.array_equal(pol.update(NEW, Action.IN, p, State.H), NEW)
    b = pol.update(NEW, Action.NONE, p, None)
    np.testing.assert_allclose(b, pol.pomdp.update(NEW, int(pol.obs.encode(p)[0])))


def test_compiled_kernel_runs_the_same_cycles_as_the_protocol(solved, bank):
    pol = solved.policy
    fast = simulate_cycles(PAPER, pol, bank, cycles=3000, seed=5, engine="hook")
    slow = simulate_cycles(PAPER, pol, bank, cycles=3000, seed=5, engine="python")
    np.testing.assert_array_equal(fast, slow)
    fast_p = simulate_cycles(PAPER, pol, bank, cycles=2000, seed=6, engine="hook", persistent=True)
    slow_p = simulate_cycles(PAPER, pol, bank, cycles=2000, seed=6, engine="python", persistent=True)
    np.testing.assert_array_equal(fast_p, slow_p)


def test_save_load_round_trip(solved, bank, tmp_path):
    pol = solved.policy
    path = pol.save(tmp_path / "p.json")
    back = POMDPPolicy.load(path)
    np.testing.assert_array_equal(back.A, pol.A)
    np.testing.assert_array_equal(back.obs.encode(bank.probs), pol.obs.encode(bank.probs))
    spec = parse_policy_spec(f"pomdp:file={path}")
    a = simulate_cycles(PAPER, spec, bank, cycles=2000, seed=1)
    np.testing.assert_array_equal(a, simulate_cycles(PAPER, pol, bank, cycles=2000, seed=1))


def test_bad_files_name_the_problem(tmp_path, solved):
    with pytest.raises(InputError, match="not found"):
        POMDPPolicy.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="JSON"):
        POMDPPolicy.load(bad)
    d = solved.policy.to_dict()
    d["schema_version"] = 99
    bad.write_text(json.dumps(d))
    with pytest.raises(InputError, match="schema_version"):
        POMDPPolicy.load(bad)
    d = solved.policy.to_dict()
    d["plans"]["action"][0] = 7
    bad.write_text(json.dumps(d))
    with pytest.raises(InputError, match="action"):
        POMDPPolicy.load(bad)
    with pytest.raises(InputError, match="unknown parameter"):
        parse_policy_spec("pomdp:tau=3")


def test_monte_carlo_cost_falls_inside_the_bounds(solved, bank):
    res = solved
    ev = evaluate_mc(PAPER, res.policy, bank, cycles=400_000, seed=11)
    lo, hi = ev.cost_rate_ci95
    assert lo <= res.upper and res.lower <= hi  # the CI meets [lower, upper]
    # defect-persistent draws break the POMDP's independence assumption; the cost moves (reported, not asserted)
    evp = evaluate_mc(PAPER, res.policy, bank, cycles=400_000, seed=11, persistent=True)
    print(f"i.i.d. {ev.cost_rate:.4f} {ev.cost_rate_ci95}, persistent {evp.cost_rate:.4f} {evp.cost_rate_ci95}, "
          f"bounds [{res.lower:.4f}, {res.upper:.4f}]")
    assert np.isfinite(evp.cost_rate)
