"""The evaluators on the general model: hand-derived renewal equations of the shipped examples, exact
vs Monte Carlo on random problems, invariance to the order of the states, the discounted limit, the
full-information oracle against brute force, and the reductions without observations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from cbm_pomdp.case import example
from cbm_pomdp.evaluation.exact import evaluate_exact, evaluate_tables
from cbm_pomdp.evaluation.montecarlo import evaluate_mc, simulate_cycles
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.source import ObservationSource
from cbm_pomdp.policies.full_info import full_information_policy
from cbm_pomdp.policies.heuristics import (
    CBR0,
    CBR1,
    CBR2,
    TBI,
    TBR,
    Oracle,
    PolicyTables,
    RunToFailure,
    perfect_bank,
)

PUMP = example("pump")
COMPETING = example("competing")


# ---------------------------------------------------------------------- hand-written renewal equations
def _age_policy_by_hand(P: np.ndarray, pf: np.ndarray, c_c: float, cp: np.ndarray, op: np.ndarray,
                        tau: int) -> tuple[float, float]:
    """ECC, ECL of TBR(tau): the state distribution at each age by explicit products with P."""
    x = np.eye(len(pf))[0]  # the state at the start of step 1
    ecc = ecl = 0.0
    for t in range(1, tau + 1):
        ecl += x.sum()  # the cycle reaches step t iff it is alive at its start
        ecc += c_c * (x @ pf)  # a failure in step t
        y = x @ P  # alive after the move of step t
        ecc += y @ op  # operating cost of step t
        if t == tau:
            ecc += y @ cp  # replaced at age tau, in whatever state it is in
        x = y
    return ecc, ecl


def test_pump_tbr_equals_the_hand_derived_renewal_equations():
    prob = PUMP.problem
    assert prob.alive == ("new", "worn", "severe")
    P = np.array([[0.92, 0.08, 0.0], [0.0, 0.85, 0.12], [0.0, 0.0, 0.75]])
    pf = np.array([0.0, 0.03, 0.25])
    cp, op = np.array([15.0, 15.0, 25.0]), np.array([0.0, 0.0, 2.0])
    for tau in (1, 2, 5, 12):
        ecc, ecl = _age_policy_by_hand(P, pf, 120.0, cp, op, tau)
        ev = evaluate_exact(prob, TBR(tau), PUMP.bank)
        assert (ev.ecc, ev.ecl, ev.cost_rate) == pytest.approx((ecc, ecl, ecc / ecl), rel=1e-12)


def test_competing_tbr_equals_the_hand_derived_renewal_equations():
    prob = COMPETING.problem
    assert prob.alive == ("new", "wear", "crack")
    P = np.array([[0.93, 0.04, 0.02], [0.0, 0.90, 0.0], [0.0, 0.0, 0.70]])
    pf = np.array([0.01, 0.10, 0.30])
    for tau in (1, 3, 8):
        ecc, ecl = _age_policy_by_hand(P, pf, 200.0, np.full(3, 20.0), np.zeros(3), tau)
        ev = evaluate_exact(prob, TBR(tau), COMPETING.bank)
        assert ev.cost_rate == pytest.approx(ecc / ecl, rel=1e-12)
        assert ev.ecl == pytest.approx(ecl, rel=1e-12)


def _pump_memoryless(q: np.ndarray, inspect: bool) -> tuple[float, float, float]:
    """ECC, ECL, P(CM) of a memoryless pump policy that ends the cycle w.p. ``q[s']`` after moving into
    ``s'`` (PM, or an inspection that reports a defect), written out for the chain new -> worn -> severe."""
    k = 1.0 - q  # going on after entering a state
    x_new = 1.0 / (1.0 - 0.92 * k[0])
    x_worn = x_new * 0.08 * k[1] / (1.0 - 0.85 * k[1])
    x_sev = x_worn * 0.12 * k[2] / (1.0 - 0.75 * k[2])
    ecl = x_new + x_worn + x_sev
    cm = 0.03 * x_worn + 0.25 * x_sev
    # entering each state: new from new; worn from new and worn; severe from worn and severe
    enter = np.array([0.92 * x_new, 0.08 * x_new + 0.85 * x_worn, 0.12 * x_worn + 0.75 * x_sev])
    pm_cost = enter @ (q * np.array([15.0, 15.0, 25.0]))
    op_cost = enter[2] * 2.0
    ecc = 120.0 * cm + pm_cost + op_cost + (2.0 * enter.sum() if inspect else 0.0)
    return ecc, ecl, cm


def test_pump_cbr0_equals_the_hand_derived_renewal_equations():
    # CBR0 replaces unless the label is "ok" (it maps to new): q = 1 - Z[:, ok]
    q = 1.0 - np.array([0.90, 0.25, 0.05])
    ecc, ecl, cm = _pump_memoryless(q, inspect=False)
    ev = evaluate_exact(PUMP.problem, CBR0(), PUMP.bank)
    assert (ev.ecc, ev.ecl, ev.corrective) == pytest.approx((ecc, ecl, cm), rel=1e-12)
    assert ev.operating > 0 and "operating" in ev.to_dict()


def test_pump_tbi1_uses_the_imperfect_inspection():
    q = np.array([0.02, 0.80, 0.95])  # false alarm of a new pump, detection of worn and severe
    ecc, ecl, cm = _pump_memoryless(q, inspect=True)
    ev = evaluate_exact(PUMP.problem, TBI(1), PUMP.bank)
    assert (ev.ecc, ev.ecl, ev.corrective) == pytest.approx((ecc, ecl, cm), rel=1e-12)
    assert ev.inspections == pytest.approx(ecl - cm, rel=1e-12)  # one per step that does not fail


def test_competing_cbr0_reads_the_label_map():
    # two labels for three states: "alarm" maps to crack, so CBR0 replaces on an alarm in any state
    q = np.array([0.05, 0.60, 0.80])
    k = 1.0 - q
    x_new = 1.0 / (1.0 - 0.93 * k[0])
    x_wear = x_new * 0.04 * k[1] / (1.0 - 0.90 * k[1])
    x_crack = x_new * 0.02 * k[2] / (1.0 - 0.70 * k[2])
    enter = np.array([0.93 * x_new, 0.04 * x_new + 0.90 * x_wear, 0.02 * x_new + 0.70 * x_crack])
    cm = 0.01 * x_new + 0.10 * x_wear + 0.30 * x_crack
    ecl = x_new + x_wear + x_crack
    g = (200.0 * cm + 20.0 * enter @ q) / ecl
    assert evaluate_exact(COMPETING.problem, CBR0(), COMPETING.bank).cost_rate == pytest.approx(g, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("case", [PUMP, COMPETING], ids=["pump", "competing"])
def test_examples_mc_agrees_with_exact(case):
    z = float(norm.ppf(1 - 0.05 / (2 * 5)))
    for p in (TBR(4), TBI(2), CBR0(), CBR2(0.9), Oracle()):
        ex = evaluate_exact(case.problem, p, case.bank)
        mc = evaluate_mc(case.problem, p, case.bank, cycles=200_000, seed=3)
        assert abs(mc.cost_rate - ex.cost_rate) <= mc.cost_rate_half_width * z / 1.96, (p.name, mc, ex)


# ---------------------------------------------------------------------- random general problems
@st.composite
def problems(draw, discount: bool = False):
    m = draw(st.integers(2, 6))
    n_failed = draw(st.integers(1, 2))
    n = m + n_failed
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    P = np.zeros((n, n))
    for s in range(m):
        mask = rng.random(n) < 0.6
        if s < m - 1 and not mask[s + 1:].any():
            mask[rng.integers(s + 1, n)] = True  # a path upwards, so to failure
        if s == m - 1:
            mask[m + rng.integers(n_failed)] = True
        P[s, mask] = rng.uniform(0.05, 1.0, mask.sum())
        P[s] /= P[s].sum()
    P[0, 0] = min(P[0, 0], 0.9)  # the new state is left
    P[0] /= P[0].sum()
    for f in range(m, n):
        P[f, f] = 1.0
    names = [f"s{k}" for k in range(m)] + [f"f{k}" for k in range(n_failed)]
    kw = {"c_i": float(rng.uniform(0, 3)), "c_p": list(rng.uniform(1, 10, m)), "c_c": float(rng.uniform(10, 60)),
          "operating": list(np.where(rng.random(m) < 0.5, rng.uniform(0, 2, m), 0.0)),
          "detection": [float(rng.uniform(0, 0.1))] + list(rng.uniform(0.5, 1.0, m - 1))}
    if discount:
        kw["discount"] = float(draw(st.sampled_from([0.9, 0.97])))
    prob = CBMProblem(P, states=tuple(names), failed=tuple(names[m:]), **kw)
    weighted = draw(st.booleans())
    if weighted:  # a confusion-matrix bank over fewer labels than states
        n_lab = int(rng.integers(2, m + 1))
        Z = rng.dirichlet(np.ones(n_lab), size=m)
        labels = tuple(f"l{j}" for j in range(n_lab))
        targets = [prob.alive[0]] + [prob.alive[int(k)] for k in rng.integers(0, m, n_lab - 1)]
        bank = ObservationSource.confusion(prob, Z, labels, dict(zip(labels, targets, strict=True))).bank
        persistent = False
    else:  # a posterior bank with two defects per degraded state
        states = np.repeat(np.arange(m), 6)
        ids = np.where(states > 0, states * 2 + np.tile(np.arange(6) % 2, m), -1)
        probs = rng.dirichlet(np.full(m, 0.7), size=len(states))
        bank = PosteriorBank(states, probs, ids, labels=prob.alive, state_names=prob.alive)
        persistent = draw(st.booleans())
    return prob, bank, persistent


RANDOM_POLICIES = (TBR(3), TBI(2), CBR0(), CBR2(0.6))
Z_RANDOM = float(norm.ppf(1 - 0.05 / (2 * len(RANDOM_POLICIES) * 12)))


def _agree(prob, bank, persistent, key):
    for p in RANDOM_POLICIES:
        ex = evaluate_exact(prob, p, bank, persistent=persistent)
        mc = evaluate_mc(prob, p, bank, cycles=100_000, seed=5, persistent=persistent)
        est = mc.value_est if key == "value" else mc.cost_rate_est
        exact = getattr(ex, key)  # (+ rounding, for a chain whose cycles are all alike: half-width 0)
        assert abs(est.mean - exact) <= est.half_width * Z_RANDOM / 1.96 + 1e-9 * abs(exact), (p.name, mc, ex)


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_random_problems_exact_within_the_mc_interval(case):
    _agree(*case, "cost_rate")


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(discount=True))
def test_random_discounted_problems_exact_within_the_mc_interval(case):
    _agree(*case, "value")


@pytest.mark.slow
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_kernel_equals_python_reference_on_random_problems(case):
    prob, bank, persistent = case
    for p in (TBI(2), CBR0(), CBR2(0.6)):
        a = simulate_cycles(prob, p, bank, cycles=400, seed=1, persistent=persistent, engine="tables")
        b = simulate_cycles(prob, p, bank, cycles=400, seed=1, persistent=persistent, engine="python")
        np.testing.assert_array_equal(a, b, err_msg=p.name)


# ---------------------------------------------------------------------- invariance, limits, oracle
def _pump_in_order(degraded: tuple[str, str], failed: tuple[str, ...]) -> tuple[CBMProblem, PosteriorBank]:
    """The pump with its states listed in another order (and, optionally, failure split in two modes)."""
    base = {"new": [0.92, 0.08, 0.0], "worn": [0.0, 0.85, 0.12], "severe": [0.0, 0.0, 0.75]}
    fail = {"new": 0.0, "worn": 0.03, "severe": 0.25}
    alive = ("new", *degraded)
    names = [*alive, *failed]
    order = {"new": 0, "worn": 1, "severe": 2}
    P = np.zeros((len(names), len(names)))
    for i, s in enumerate(alive):
        for j, s2 in enumerate(alive):
            P[i, j] = base[s][order[s2]]
        split = [0.4, 0.6] if len(failed) == 2 else [1.0]
        P[i, len(alive):] = np.array(split) * fail[s]
    for f in range(len(alive), len(names)):
        P[f, f] = 1.0
    prob = CBMProblem(P, c_i=2.0, c_p={"new": 15.0, "worn": 15.0, "severe": 25.0}, c_c=120.0, states=tuple(names),
                      failed=failed, operating={"severe": 2.0}, detection={"new": 0.02, "worn": 0.8, "severe": 0.95})
    Z = {"new": [0.90, 0.08, 0.02], "worn": [0.25, 0.60, 0.15], "severe": [0.05, 0.25, 0.70]}
    src = ObservationSource.confusion(prob, [Z[s] for s in prob.alive], ("ok", "warning", "alarm"),
                                      {"ok": "new", "warning": "worn", "alarm": "severe"})
    return prob, src.bank


def test_permuting_the_states_changes_no_cost():
    ref_prob, ref_bank = _pump_in_order(("worn", "severe"), ("failed",))
    other_prob, other_bank = _pump_in_order(("severe", "worn"), ("burst", "seized"))
    assert other_prob.alive == ("new", "severe", "worn")
    for p in (TBR(3), TBI(2), CBR0(), CBR1(0.5), CBR2(0.7), RunToFailure(), Oracle()):
        a = evaluate_exact(ref_prob, p, ref_bank)
        b = evaluate_exact(other_prob, p, other_bank)
        assert (a.cost_rate, a.ecl, a.inspections, a.operating) == pytest.approx(
            (b.cost_rate, b.ecl, b.inspections, b.operating), rel=1e-12), p.name
    # and the pump as shipped is the same problem
    assert evaluate_exact(PUMP.problem, CBR0(), PUMP.bank).cost_rate == pytest.approx(
        evaluate_exact(other_prob, CBR0(), other_bank).cost_rate, rel=1e-12)


@pytest.mark.parametrize("policy", [TBR(3), CBR0(), TBI(2), Oracle()], ids=lambda p: p.name)
def test_discounted_value_tends_to_the_cost_rate(policy):
    """Abelian limit: (1 - gamma) V(gamma) -> g, at the rate O(1 - gamma)."""
    prob, bank = PUMP.problem, PUMP.bank
    g = evaluate_exact(prob, policy, bank).cost_rate
    eps = np.array([1e-1, 1e-2, 1e-3, 1e-4])
    gap = np.array([(e * evaluate_exact(prob.replace(discount=1 - e), policy, bank).value) - g for e in eps])
    ratio = np.abs(gap) / eps
    noise = 1e-7 * g  # rounding of (1 - gamma) V, relative to 1 - gamma
    assert np.all(ratio[1:] <= 1.5 * ratio[0] + noise)  # bounded by one constant: O(1 - gamma)
    assert abs(gap[-1]) < 1e-3 * g
    assert np.all(np.abs(np.diff(ratio[1:])) < 0.2 * ratio[0] + noise)  # the ratio settles


def _replace_set_tables(problem: CBMProblem, subset: tuple[int, ...]) -> PolicyTables:
    rows = np.full(problem.n_alive, int(Action.NONE), dtype=np.int64)
    rows[list(subset)] = Action.PM
    return PolicyTables(np.zeros(1, dtype=np.int64), True, rows)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.booleans())
def test_oracle_is_the_best_replace_set_by_brute_force(case, discounted):
    prob, bank, _ = case
    if discounted:
        prob = prob.replace(discount=0.95)
    perfect = perfect_bank(prob)
    degraded = range(1, prob.n_alive)
    values = {S: evaluate_tables(prob, _replace_set_tables(prob, S), perfect).value
              for r in range(len(degraded) + 1) for S in itertools.combinations(degraded, r)}
    best = min(values.values())
    acts, value = full_information_policy(prob)
    assert value == pytest.approx(best, rel=1e-10)
    assert values[tuple(np.flatnonzero(acts == Action.PM))] == pytest.approx(best, rel=1e-10)
    oracle = evaluate_exact(prob, Oracle(), bank)
    assert oracle.value == pytest.approx(best, rel=1e-10)
    for p in (TBR(2), TBI(1), CBR0(), CBR2(0.7), RunToFailure()):  # a lower bound on every policy
        assert evaluate_exact(prob, p, bank).value >= best * (1 - 1e-12)


def test_oracle_of_the_paper_replaces_at_the_first_fault():
    acts, value = full_information_policy(CBMProblem.paper())
    assert acts.tolist() == [Action.NONE, Action.PM, Action.PM, Action.PM]
    assert value == pytest.approx(2.5, abs=1e-12)


@pytest.mark.parametrize("case", [PUMP, COMPETING], ids=["pump", "competing"])
def test_without_observations_the_cbr_policies_run_to_failure(case):
    none = ObservationSource.none(case.problem).bank
    rtf = evaluate_exact(case.problem, RunToFailure(), none)
    cyc = simulate_cycles(case.problem, RunToFailure(), none, cycles=2000, seed=2)
    for p in (CBR0(), CBR1(0.3), CBR2(0.99)):
        ev = evaluate_exact(case.problem, p, none)
        assert (ev.cost_rate, ev.inspections, ev.preventive) == (rtf.cost_rate, 0.0, 0.0)
        np.testing.assert_array_equal(simulate_cycles(case.problem, p, none, cycles=2000, seed=2), cyc)


def test_the_rules_read_the_label_roles_not_their_order():
    """A bank whose first label is an alarm: CBR0 replaces on it, whatever its index."""
    prob = COMPETING.problem
    Z = [[0.05, 0.95], [0.6, 0.4], [0.8, 0.2]]
    bank = ObservationSource.confusion(prob, Z, ("alarm", "ok"), {"alarm": "crack", "ok": "new"}).bank
    tab = CBR0().tables(bank)
    assert tab.row_actions.tolist() == [Action.PM if bank.probs[r, 0] == 1 else Action.NONE for r in range(bank.n)]
    for r in range(bank.n):
        assert CBR0().action(0, bank.probs[r], bank=bank) == tab.row_actions[r]
    same = evaluate_exact(prob, CBR0(), COMPETING.bank).cost_rate
    assert evaluate_exact(prob, CBR0(), bank).cost_rate == pytest.approx(same, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_full_information_agrees_with_the_lp_of_the_information_bounds(seed):
    """Two methods: policy iteration here, the average-cost LP of ``solvers.info_bounds`` (paper layout)."""
    from cbm_pomdp.solvers.info_bounds import full_information as lp_full_information

    rng = np.random.default_rng(seed)
    prob = CBMProblem.from_rates(rng.uniform(0.01, 0.1, 3), rng.uniform(0.05, 0.5, 3), c_i=1.0,
                                 c_p=float(rng.uniform(5, 20)), c_c=float(rng.uniform(15, 60)))
    acts, value = full_information_policy(prob)
    lp = lp_full_information(prob)
    assert [Action[a] for a in lp.extra["actions"].values()] == acts.tolist()  # the same optimal policy
    assert abs(lp.value - value) <= 1e-6 * value  # the interior-point LP is exact to its solver tolerance


def test_general_mc_is_thread_and_chunk_independent(monkeypatch):
    """Weighted rows, imperfect inspection, operating costs, discounting: the same bits on 1 thread."""
    import numba

    from cbm_pomdp.evaluation import montecarlo

    prob = PUMP.problem.replace(discount=0.95)
    a = evaluate_mc(prob, TBI(2), PUMP.bank, cycles=150_000, seed=4)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert evaluate_mc(prob, TBI(2), PUMP.bank, cycles=150_000, seed=4) == a
    finally:
        numba.set_num_threads(threads)
    monkeypatch.setattr(montecarlo, "BATCH", 1)  # one chunk per compiled call
    assert evaluate_mc(prob, TBI(2), PUMP.bank, cycles=150_000, seed=4) == a
