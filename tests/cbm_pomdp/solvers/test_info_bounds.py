"""Information bounds against closed forms, exhaustive schedules and the exact policy evaluator."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.policies.heuristics import TBI, TBR
from cbm_pomdp.solvers.info_bounds import (
    full_information,
    inspection_only,
    oracle_rate,
    run_to_failure_rate,
)


def random_problem(seed: int) -> CBMProblem:
    rng = np.random.default_rng(seed)
    onset = rng.dirichlet(np.ones(3)) * rng.uniform(0.05, 0.5)
    fail = [rng.uniform(0.05, 0.9) for _ in range(3)]
    c_i, c_p = rng.uniform(0.1, 8), rng.uniform(1, 30)
    return CBMProblem.from_rates(onset, fail, c_i=c_i, c_p=c_p, c_c=c_p * rng.uniform(1.0, 10.0))


def full_info_closed_form(pr: CBMProblem) -> float:
    """min over the 8 per-fault choices (replace at detection / run to failure) by renewal-reward."""
    q = pr.onset / (1 - pr.p_hh)
    best = np.inf
    for run in itertools.product([False, True], repeat=3):
        run = np.array(run)
        cost = q @ np.where(run, pr.c_c, pr.c_p[1:])
        length = 1 / (1 - pr.p_hh) + q @ np.where(run, 1 / pr.p_fail[1:], 0.0)
        best = min(best, cost / length)
    return best


def inspection_schedule_closed_form(pr: CBMProblem, K: int = 200) -> float:
    """min over 'continue to age tau, then PM / IN (replacing each fault found)' and run to failure.

    A clean inspection returns to the new-component decision point, so each such episode is a renewal
    cycle of the belief process.
    """
    P = pr.transition
    Q, fail = P[:4, :4], P[:4, 4]
    pi = np.array([1.0, 0, 0, 0])
    ecc_f = ecl_f = 0.0  # failures before age tau
    best = run_to_failure_rate(pr)
    for tau in range(1, K + 1):
        f = pi @ fail
        ecc_f += f * pr.c_c
        ecl_f += f * tau
        pi = pi @ Q
        alive = pi.sum()
        # PM, or IN: a fault it reports is replaced in the same step (the model's timing)
        cands = [(pr.c_p[0] * alive, 0.0), (alive * pr.c_i + pi[1:] @ pr.c_p[1:], 0.0)]
        for c, extra in cands:
            best = min(best, (ecc_f + c) / (ecl_f + alive * tau + extra))
    return best


def test_full_information_paper_case_is_the_oracle():
    pr = CBMProblem.paper()
    res = full_information(pr)
    assert res.success
    assert oracle_rate(pr) == pytest.approx(2.5, abs=1e-15)
    assert abs(res.value - 2.5) < 1e-6
    assert res.lower <= 2.5 + 1e-12 and abs(res.upper - 2.5) < 1e-12
    assert res.extra["actions"] == {"H": "NONE", "O": "PM", "I": "PM", "B": "PM"}


@pytest.mark.parametrize("seed", range(8))
def test_full_information_random_variants(seed):
    pr = random_problem(seed)
    res = full_information(pr)
    assert res.value == pytest.approx(full_info_closed_form(pr), abs=1e-6)
    assert res.upper == pytest.approx(full_info_closed_form(pr), rel=1e-12)
    assert res.value <= oracle_rate(pr) + 1e-7


def test_inspection_only_paper_case():
    pr = CBMProblem.paper()
    res = inspection_only(pr)
    assert res.success
    tbi1 = evaluate_exact(pr, TBI(1)).cost_rate  # the exact evaluator's TBI tau=1 (4.5)
    assert tbi1 == pytest.approx(4.5, abs=1e-9)
    assert res.value <= tbi1 + 1e-7
    assert res.value == pytest.approx(inspection_schedule_closed_form(pr), abs=1e-6)
    assert res.value <= evaluate_exact(pr, TBR(4)).cost_rate
    assert full_information(pr).value <= res.value
    assert res.extra["first_action_age"] == 1 and res.extra["first_action"] == "IN"


@pytest.mark.parametrize("seed", range(6))
def test_inspection_only_random_variants(seed):
    pr = random_problem(100 + seed)
    res = inspection_only(pr, horizon=150)
    exact = inspection_schedule_closed_form(pr, 150)
    assert res.value == pytest.approx(exact, rel=1e-6)  # the interior-point optimum
    assert res.upper == pytest.approx(exact, rel=1e-9)  # the read-off policy, evaluated exactly
    assert res.lower <= exact + 1e-9
    assert full_information(pr).value <= res.value + 1e-7
    assert res.value <= run_to_failure_rate(pr) + 1e-9
