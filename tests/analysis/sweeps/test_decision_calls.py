"""The decision-layer calls a sweep point makes, against independent truth: a brute-force search over tau,
the ordering oracle <= POMDP <= inspections only, and the paper's closed-form values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.sweeps import decision_calls as calls
from analysis.sweeps.grid import SweepSettings
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.policies.heuristics import TBI, TBR

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return default_bank()


@pytest.mark.parametrize(("kind", "cls"), [("TBR", TBR), ("TBI", TBI)])
def test_optimised_tau_is_the_brute_force_minimum(bank, kind, cls):
    tau, g = calls.optimised(PAPER, bank, kind, tau_max=30, persistent=False)
    brute = {t: evaluate_exact(PAPER, cls(t)).cost_rate for t in range(1, 31)}
    best = min(brute, key=brute.get)
    assert tau == best and math.isclose(g, brute[best], rel_tol=1e-12)


def test_cbr0_has_no_parameter(bank):
    tau, g = calls.optimised(PAPER, bank, "CBR0", tau_max=30, persistent=False)
    assert math.isnan(tau) and g > 0


def test_bounds_bracket_the_pomdp(bank):
    settings = SweepSettings(rel_gap=0.01, time_limit=60.0)
    oracle, no_diag = calls.information_bounds(PAPER, bank, settings, np.random.SeedSequence(0))
    assert math.isclose(oracle, 2.5, rel_tol=1e-9)  # perfect information on the paper's chain
    assert math.isclose(no_diag, 4.5, rel_tol=1e-6)  # inspect every step, replace on a defect: TBI(1)
    assert no_diag <= evaluate_exact(PAPER, TBI(1)).cost_rate + 1e-6  # an LP optimum, to its solver tolerance
    res = calls.pomdp(PAPER, bank, settings, np.random.SeedSequence(0))
    assert res.success and res.rel_gap <= 0.01
    assert oracle - 1e-9 <= res.lower <= res.upper <= no_diag + 1e-6
