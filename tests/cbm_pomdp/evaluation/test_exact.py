"""Exact evaluation: the design note's reference numbers and independent closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import EVALUATION_KEYS, evaluate_exact
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank, synthetic_bank
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle, RunToFailure

PAPER = CBMProblem.paper()
OTHER = CBMProblem(
    np.array([
        [0.9, 0.02, 0.05, 0.03, 0.0],
        [0.0, 0.6, 0.0, 0.0, 0.4],
        [0.0, 0.0, 0.85, 0.0, 0.15],
        [0.0, 0.0, 0.0, 0.5, 0.5],
        [0.0, 0.0, 0.0, 0.0, 1.0],
    ]),
    c_i=1.5, c_p=7.0, c_c=80.0,
)


@pytest.fixture(scope="module")
def bank() -> PosteriorBank:
    return synthetic_bank(seed=0)


# design note, "Exact reference numbers (paper's case)": policy, g, ECC, ECL, PM, CM, IN
REFERENCE = [
    (TBR(4), 5.6653, 21.293, 3.7585, 0.7177, 0.2823, 0.0),
    (TBR(3), 5.7543, 16.860, 2.930, 0.8285, 0.1715, 0.0),
    (TBI(1), 4.5000, 18.000, 4.000, 1.0, 0.0, 4.000),
    (TBI(2), 4.5175, 20.651, 4.571, 0.8400, 0.1600, 2.126),
    (RunToFailure(), 6.3830, 50.0, 7.8333, 0.0, 1.0, 0.0),
    (Oracle(), 2.5000, 10.0, 4.0, 1.0, 0.0, 0.0),
]


@pytest.mark.parametrize("row", REFERENCE, ids=lambda r: r[0].name)
@pytest.mark.parametrize("persistent", [False, True])
def test_reference_numbers(row, persistent, bank):
    policy, g, ecc, ecl, pm, cm, insp = row
    ev = evaluate_exact(PAPER, policy, bank, persistent=persistent)
    assert ev.method == "exact" and ev.policy == policy.name
    assert ev.cost_rate == pytest.approx(g, abs=1e-4)
    assert ev.ecc == pytest.approx(ecc, abs=1e-3)
    assert ev.ecl == pytest.approx(ecl, abs=1e-3)
    assert ev.preventive == pytest.approx(pm, abs=1e-4)
    assert ev.corrective == pytest.approx(cm, abs=1e-4)
    assert ev.inspections == pytest.approx(insp, abs=1e-3)


def _failure_time(problem: CBMProblem, horizon: int = 400) -> np.ndarray:
    """``P(T_F <= t)`` for t = 0..horizon by matrix powers."""
    x = np.eye(5)[0]
    out = [0.0]
    for _ in range(horizon):
        x = x @ problem.transition
        out.append(x[4])
    return np.array(out)


@pytest.mark.parametrize("problem", [PAPER, OTHER], ids=["paper", "other"])
@pytest.mark.parametrize("tau", [1, 2, 5, 9])
def test_tbr_matches_failure_time_formula(problem, tau):
    cdf = _failure_time(problem)
    ecl = np.sum(1.0 - cdf[:tau])  # E[min(T_F, tau)] = sum_{t < tau} P(T_F > t)
    cm = cdf[tau]
    ev = evaluate_exact(problem, TBR(tau))
    assert ev.ecl == pytest.approx(ecl, rel=1e-12)
    assert ev.corrective == pytest.approx(cm, rel=1e-12)
    assert ev.ecc == pytest.approx(problem.c_c * cm + problem.c_p[0] * (1 - cm), rel=1e-12)


@pytest.mark.parametrize("problem", [PAPER, OTHER], ids=["paper", "other"])
def test_rtf_oracle_and_tbi1_closed_forms(problem):
    leave = 1.0 - problem.p_hh
    e_tf = 1.0 / leave + np.sum(problem.onset / leave / problem.p_fail[1:])
    rtf = evaluate_exact(problem, RunToFailure())
    assert rtf.ecl == pytest.approx(e_tf, rel=1e-12) and rtf.cost_rate == pytest.approx(problem.c_c / e_tf)
    oracle = evaluate_exact(problem, Oracle())
    assert oracle.cost_rate == pytest.approx(problem.c_p[0] * leave, rel=1e-12)
    tbi = evaluate_exact(problem, TBI(1))
    assert tbi.inspections == pytest.approx(1.0 / leave)
    assert tbi.cost_rate == pytest.approx(problem.c_i + problem.c_p[0] * leave, rel=1e-12)


def _memoryless_pm(problem: CBMProblem, q: list[np.ndarray]) -> tuple[float, float]:
    """ECL and P(CM) of a PM-only memoryless policy; ``q[s]``: PM probability of each defect of state s.

    From H a step continues in H w.p. r = p_HH (1 - q_H); entering fault m (defect d) the policy
    replaces w.p. q_d, else the fault phase lasts a geometric time with stop probability
    s_d = p_F + (1 - p_F) q_d, ending in CM w.p. p_F / s_d.
    """
    qh = float(q[0][0])
    r = problem.p_hh * (1.0 - qh)
    ecl, cm = 1.0 / (1.0 - r), 0.0
    for m in (1, 2, 3):
        p_f = problem.p_fail[m]
        qd = q[m]
        s = p_f + (1 - p_f) * qd
        w = problem.onset[m - 1] / (1.0 - r)
        ecl += w * np.mean((1 - qd) / s)
        cm += w * np.mean((1 - qd) * p_f / s)
    return ecl, cm


@pytest.mark.parametrize("policy", [CBR0(), CBR1(0.4), CBR1(0.6)], ids=lambda p: p.name)
@pytest.mark.parametrize("problem", [PAPER, OTHER], ids=["paper", "other"])
def test_cbr_matches_closed_form_iid_and_persistent(policy, problem, bank):
    pm = policy.tables(bank).row_actions == Action.PM
    q_iid = [np.array([pm[bank.states == s].mean()]) for s in range(4)]
    q_per = [q_iid[0]] + [
        np.array([pm[(bank.states == s) & (bank.defect_ids == d)].mean() for d in bank.defects_of(s)])
        for s in (1, 2, 3)
    ]
    for persistent, q in ((False, q_iid), (True, q_per)):
        ecl, cm = _memoryless_pm(problem, q)
        ev = evaluate_exact(problem, policy, bank, persistent=persistent)
        assert ev.ecl == pytest.approx(ecl, rel=1e-10)
        assert ev.corrective == pytest.approx(cm, rel=1e-10)
        assert ev.cost_rate == pytest.approx((problem.c_c * cm + problem.c_p[0] * (1 - cm)) / ecl, rel=1e-10)


def test_persistence_matters_only_when_defects_differ(bank):
    # the default bank's defects differ: persistence changes CBR1
    a = evaluate_exact(PAPER, CBR1(0.4), bank)
    b = evaluate_exact(PAPER, CBR1(0.4), bank, persistent=True)
    assert abs(a.cost_rate - b.cost_rate) > 1e-3
    # one defect per mode: persistent == i.i.d.
    one = PosteriorBank(bank.states, bank.probs, np.where(bank.states > 0, bank.states, -1))
    for p in (CBR0(), CBR2(0.4)):
        assert evaluate_exact(PAPER, p, one, persistent=True).cost_rate == pytest.approx(
            evaluate_exact(PAPER, p, one).cost_rate, rel=1e-12)


def test_perfect_diagnostics_make_cbr0_the_oracle():
    perfect = PosteriorBank(np.arange(4), np.eye(4))
    assert evaluate_exact(PAPER, CBR0(), perfect).cost_rate == pytest.approx(2.5, abs=1e-12)
    # CBR2 with any eta never inspects a one-hot posterior
    assert evaluate_exact(PAPER, CBR2(0.9), perfect).inspections == 0.0


def test_uninformative_cbr2_is_tbi1():
    flat = PosteriorBank(np.arange(4), np.full((4, 4), 0.25))
    ev = evaluate_exact(PAPER, CBR2(0.3), flat)  # max p = 0.25 < 0.3: inspect every step
    assert ev.cost_rate == pytest.approx(evaluate_exact(PAPER, TBI(1)).cost_rate, rel=1e-12)


def test_persistent_needs_defect_ids(bank):
    no_ids = PosteriorBank(bank.states, bank.probs)
    with pytest.raises(InputError, match="defect_id"):
        evaluate_exact(PAPER, CBR1(0.4), no_ids, persistent=True)


def test_policies_with_memory_are_refused():
    class Memory:
        name = "MEM"

        def initial_info(self):
            return 0

        def action(self, info, posterior):
            return Action.NONE

        def update(self, info, action, posterior, revealed):
            return info

    with pytest.raises(InputError, match="method.*Monte Carlo"):
        evaluate_exact(PAPER, Memory())


def test_to_dict_keys(bank):
    assert tuple(evaluate_exact(PAPER, TBR(4), bank).to_dict()) == EVALUATION_KEYS
