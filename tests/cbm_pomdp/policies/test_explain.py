"""The policy explained: decision-table probabilities, merging, the controller, the rule and its exact cost."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbm_pomdp import solve
from cbm_pomdp.case import example
from cbm_pomdp.evaluation.montecarlo import evaluate_mc, simulate_cycles
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP, bayes_update
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies import explain as E
from cbm_pomdp.policies.belief_policy import POMDPPolicy


def _solved(pomdp: MaintenancePOMDP, tmp_path_factory, name: str) -> POMDPPolicy:
    res = solve(pomdp, "pbvi", rel_gap=1e-3, time_limit=60.0)
    path = tmp_path_factory.mktemp("pol") / f"{name}.json"
    res.policy.save(path)
    return POMDPPolicy.load(path)  # the saved file, as `cbm explain` reads it


@pytest.fixture(scope="module")
def pump(example_policy):
    return example("pump"), POMDPPolicy.load(example_policy("pump")[0])  # the saved file, as `cbm explain` reads it


@pytest.fixture(scope="module")
def paper(example_policy):
    return example("paper"), POMDPPolicy.load(example_policy("paper")[0])


@pytest.fixture(scope="module")
def paper_exact_bank(tmp_path_factory):
    """The paper's case observed through the bank's own i.i.d. law (no smoothing): Monte Carlo on the
    bank then draws exactly what the POMDP's model says."""
    case = example("paper")
    return case, _solved(case.with_observation(smoothing=0.0).pomdp, tmp_path_factory, "paper0")


def _never(pomdp: MaintenancePOMDP) -> E.BeliefRule:
    return E.BeliefRule(pomdp, (1,), math.inf, int(Action.PM), math.inf, int(Action.IN))


@pytest.mark.slow
def test_table_mass_is_survival_without_actions(pump):
    """Never acting, the decision at step t is reached with probability P(T_F > t) = e_new Q^t 1."""
    _, pol = pump
    table, depths = E.decision_table(pol.pomdp, _never(pol.pomdp), depth=8, min_prob=0.0)
    m = pol.pomdp.m
    Q = pol.problem.transition[:m, :m]
    surv = [np.linalg.matrix_power(Q, t).sum(axis=1)[0] for t in range(1, 9)]
    np.testing.assert_allclose(depths["reached"], surv, rtol=1e-12)
    np.testing.assert_allclose(table.groupby("depth")["prob"].sum(), surv, rtol=1e-12)
    assert (table["action"] == "none").all()


@pytest.mark.slow
def test_table_mass_conserved_and_matches_simulation(pump):
    """Mass flows: reached(t+1) = reached(t) - replaced(t) - defect(t) - failed(t+1); and the reach
    probabilities agree with a direct simulation of the step timing."""
    case, pol = pump
    _, d = E.decision_table(pol.pomdp, pol, depth=6, min_prob=0.0)
    r = d["reached"].to_numpy()
    np.testing.assert_allclose(r[1:], r[:-1] - d["replaced"].to_numpy()[:-1] - d["defect_found"].to_numpy()[:-1]
                               - d["failed"].to_numpy()[1:], atol=1e-12)
    # an independent simulation (true states, labels from Z, the policy's own belief and action)
    rng = np.random.default_rng(7)
    P, Z, det, m = pol.problem.transition, pol.pomdp.Z, pol.pomdp.detection, pol.pomdp.m
    n, reached = 8000, np.zeros(6)
    for _ in range(n):
        s, b = 0, pol.initial_info()
        for t in range(6):
            s = rng.choice(len(P), p=P[s])
            if s >= m:
                break
            reached[t] += 1
            b = bayes_update(b, rng.choice(Z.shape[1], p=Z[s]), pol.pomdp.Pa, Z)[0]
            a = pol.act(b)
            if a == Action.PM or (a == Action.IN and rng.random() < det[s]):
                break
            if a == Action.IN:
                b = pol.pomdp.inspect(b)[1][0]
    est = reached / n
    se = np.sqrt(est * (1 - est) / n)
    assert np.all(np.abs(est - r) < 4.5 * se + 1e-12), (est, r)


def _brute(pol: POMDPPolicy, depth: int):
    """Every label sequence (and inspection outcome) to ``depth``: (depth, belief, prob) of each path."""
    out = []

    def walk(b, w, t):
        p_fail, joint, succ = pol.pomdp.successors(b)
        for o in range(pol.pomdp.n_obs):
            if joint[0, o] <= 0:
                continue
            d, wd = succ[0, o], w * joint[0, o]
            out.append((t, d, wd))
            a = pol.act(d)
            if t == depth or a == Action.PM:
                continue
            if a == Action.IN:
                pc, bc = pol.pomdp.inspect(d)
                if pc[0] > 0:
                    walk(bc[0], wd * pc[0], t + 1)
            else:
                walk(d, wd, t + 1)

    walk(pol.initial_info(), 1.0, 1)
    return out


def test_merged_nodes_are_equal_beliefs(pump):
    """Each brute-force path belongs to the node of its belief (max-norm <= TOL) and the path probabilities
    add up to the node's; nodes of one step are distinct beliefs."""
    _, pol = pump
    table, _ = E.decision_table(pol.pomdp, pol, depth=4, min_prob=0.0)
    cols = [f"P({s})" for s in pol.problem.alive]
    paths = _brute(pol, 4)
    total = np.zeros(len(table))
    for t, b, w in paths:
        sub = table[table["depth"] == t]
        dist = np.abs(sub[cols].to_numpy() - b).max(axis=1)
        k = int(np.argmin(dist))
        assert dist[k] <= E.TOL
        total[sub.index[k]] += w
    np.testing.assert_allclose(total, table["prob"].to_numpy(), rtol=1e-10, atol=1e-15)
    assert len(paths) > len(table)  # some label sequences did merge
    for _, sub in table.groupby("depth"):
        B = sub[cols].to_numpy()
        diff = np.abs(B[:, None, :] - B[None, :, :]).max(axis=2) + np.eye(len(B))
        assert diff.min() > E.TOL


def test_paper_policy_is_a_controller_with_exact_cost(paper):
    """The paper's beliefs close (perfect inspection resets them): the controller's transitions are the
    belief updates, and its exact cost rate is the solver's upper bound (the policy's own plans)."""
    _, pol = paper
    fsc = E.finite_state_controller(pol.pomdp, pol)
    assert fsc is not None and len(fsc) > 0
    g = E.belief_graph(pol.pomdp, pol, min_prob=0.0)
    cols = [f"P({s})" for s in pol.problem.alive]
    labels = list(pol.obs.labels)
    for row in fsc.sample(60, random_state=1).itertuples(index=False):
        b = np.array([getattr(row, f"_{k + 1}") for k in range(len(cols))])
        nxt, _, joint = bayes_update(b, labels.index(row.label), pol.pomdp.Pa, pol.pomdp.Z)
        assert joint == pytest.approx(row.prob, rel=1e-12)
        assert row.action == E.ACTION_NAMES[int(pol.act(nxt))]
        if row.next >= 0:
            target = pol.pomdp.inspect(nxt)[1][0] if row.action == "inspect" else nxt
            assert np.abs(g.beliefs[row.next] - target).max() <= 1e-8
    ev = E.evaluate_graph(g)
    assert ev.exact and ev.n_open == 0
    assert ev.cost_rate == pytest.approx(pol.upper, rel=1e-5)
    assert pol.lower <= ev.cost_rate * (1 + 1e-9)


def test_perfect_information_is_the_oracle():
    """Observing the state, the optimal policy is the oracle (2.5 on the paper's case): the graph
    closes, the exact cost is 2.5 and the rule is 'replace at any fault', at distance 0."""
    pomdp = MaintenancePOMDP(CBMProblem.paper(), ObservationModel.perfect(4))
    pol = solve(pomdp, "pbvi", rel_gap=1e-4, time_limit=30.0).policy
    rule, dist = E.rule_distance(pomdp, pol)
    assert dist.policy.exact and dist.rule_eval.exact
    assert dist.policy.cost_rate == pytest.approx(2.5, abs=1e-9)
    assert dist.rule_eval.cost_rate == pytest.approx(2.5, abs=1e-9)
    assert dist.agreement == pytest.approx(1.0) and rule.states == (1, 2, 3) and rule.high == Action.PM


@pytest.mark.slow
def test_rule_cost_agrees_with_monte_carlo(paper_exact_bank):
    """The rule's and the policy's exact cost rates lie in their Monte Carlo intervals on the bank (at the
    99.9 % level: z = 3.29, the evaluator's half-width is at 95 %, z = 1.96)."""
    case, pol = paper_exact_bank
    rule, dist = E.rule_distance(pol.pomdp, pol)
    assert dist.rule_eval.exact and dist.policy.exact
    assert dist.gap_lower == dist.gap_upper  # exact both sides
    for p, exact in ((rule, dist.rule_eval.cost_rate), (pol, dist.policy.cost_rate)):
        mc = evaluate_mc(case.problem, p, case.bank, cycles=600_000, seed=1)
        assert abs(mc.cost_rate - exact) <= mc.cost_rate_half_width * 3.29 / 1.96, (mc.cost_rate_ci95, exact)


def test_certified_interval_contains_monte_carlo(pump):
    """When the beliefs do not close, the certified interval holds the Monte Carlo estimate; the rule's
    linear tail bound keeps it narrow (under 5 % of the rate at 5,000 explored beliefs)."""
    case, pol = pump
    rule, dist = E.rule_distance(pol.pomdp, pol, max_nodes=5000)
    assert not dist.rule_eval.exact and dist.rule_eval.lower < dist.rule_eval.upper
    assert dist.policy.upper - dist.policy.lower < 0.05 * pol.upper  # the policy's own linear tail bound
    assert dist.policy.lower <= pol.upper * (1 + 1e-9) and pol.lower <= dist.policy.upper
    mc = evaluate_mc(case.problem, rule, case.bank, cycles=100_000, seed=5)
    assert dist.rule_eval.lower <= mc.cost_rate_ci95[1] and mc.cost_rate_ci95[0] <= dist.rule_eval.upper
    assert dist.rule_eval.upper - dist.rule_eval.lower < 0.05 * pol.upper
    assert dist.opt_lower == pytest.approx(pol.lower) and dist.opt_upper == pytest.approx(pol.upper)
    assert dist.opt_gap_lower <= 0 <= dist.opt_gap_upper
    assert dist.agreement > 0.95


def _bellman(d: MaintenancePOMDP, decide, g: float, pi: np.ndarray, u: np.ndarray) -> float:
    """``(T_mu U)(pi)`` for ``U(b) = b . u``, straight from the step timing (filter, policy, inspection)."""
    prob = d.problem
    p_fail, joint, succ = d.successors(pi)
    q = d.predict(pi)[0]
    val = -g + p_fail[0] * prob.c_c + q[: d.m] @ prob.operating
    for o in range(d.n_obs):
        b = succ[0, o]
        a = int(decide(b[None, :], np.array([o]))[0])
        if a == Action.NONE:
            val += joint[0, o] * (b @ u)
        elif a == Action.PM:
            val += joint[0, o] * (b @ prob.c_p)
        else:
            pc, bc = d.inspect(b)
            val += joint[0, o] * (prob.c_i + b @ (d.detection * prob.c_p) + pc[0] * (bc[0] @ u))
    return float(val)


def test_rule_tail_bound_is_a_sup_solution(pump):
    """The linear bound satisfies T_mu U <= U at random beliefs (its certificate, checked directly)."""
    _, pol = pump
    rule, _ = E.find_rule(pol.pomdp, pol, E.belief_graph(pol.pomdp, pol, max_nodes=3000))
    rule = E.BeliefRule(pol.pomdp, rule.states, rule.t_high, rule.high, rule.t_mid, rule.mid, {"ok": int(Action.NONE)})
    g = 1.7
    u = E.rule_sup_solution(rule, g, np.ones(pol.pomdp.m) / pol.pomdp.m)
    assert u is not None
    rng = np.random.default_rng(4)
    for pi in rng.dirichlet(np.full(pol.pomdp.m, 0.3), size=400):
        assert _bellman(pol.pomdp, rule.decide, g, pi, u) <= pi @ u + 1e-9


@pytest.mark.parametrize("lower", [False, True])
@pytest.mark.parametrize("which", ["pump", "paper"])
def test_policy_tail_bound_is_a_sup_solution(which, lower, pump, paper):
    """The per-label (decoupled) LP for the optimal policy's plan regions (pump: 47 plans x 3 labels) and
    for a rule over 64 labels (paper): T_mu U <= U at random beliefs (>= for the lower bound)."""
    case, pol = pump if which == "pump" else paper
    if which == "pump":
        decide, regions = E.policy_decider(pol), E.policy_regions(pol)
    else:
        rule = E.BeliefRule(pol.pomdp, (1, 2, 3), 0.8, int(Action.PM), 0.21, int(Action.IN))
        decide, regions = rule.decide, E.policy_regions(rule)
    g = pol.rate - 0.05
    u = E.linear_sup_solution(pol.pomdp, regions, g, np.ones(pol.pomdp.m) / pol.pomdp.m, lower=lower)
    assert u is not None and np.all(np.isfinite(u))
    rng = np.random.default_rng(5)
    for pi in rng.dirichlet(np.full(pol.pomdp.m, 0.3), size=300):
        step = _bellman(pol.pomdp, decide, g, pi, u)
        assert (step >= pi @ u - 1e-9) if lower else (step <= pi @ u + 1e-9)


def test_rule_tail_bounds_bracket_the_exact_value():
    """On a chain whose beliefs close, the linear bounds lie above and below the rule's exact relative
    value at every reachable belief."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    prob = CBMProblem(np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 1.0]]), c_i=1.0, c_p=10.0, c_c=60.0,
                      states=("new", "worn", "failed"), new="new", failed=("failed",), name="two")
    pomdp = MaintenancePOMDP(prob, ObservationModel.confusion(np.array([[0.8, 0.2], [0.3, 0.7]]), ("ok", "alarm")))
    rule = E.BeliefRule(pomdp, (1,), 0.6, int(Action.PM), 0.08, int(Action.IN))
    graph = E.belief_graph(pomdp, rule, min_prob=0.0)
    ev = E.evaluate_graph(graph)
    assert ev.exact
    A = (sp.identity(graph.n, format="csc") - graph.T.tocsc())
    W = spsolve(A, graph.step_cost) - ev.cost_rate * spsolve(A, graph.step_len)
    u = E.rule_sup_solution(rule, ev.cost_rate, np.ones(2) / 2)
    v = E.linear_sup_solution(pomdp, E.policy_regions(rule), ev.cost_rate, np.ones(2) / 2, lower=True)
    assert u is not None and v is not None
    assert np.all(graph.beliefs @ v <= W + 1e-9) and np.all(W <= graph.beliefs @ u + 1e-9)
    assert abs(W[0]) < 1e-9  # the relative value of a renewal is 0 at the rule's own rate


@pytest.mark.slow
def test_rule_kernel_equals_protocol(pump):
    """The rule's compiled Monte Carlo hook and its Python Policy methods give the same cycles."""
    case, pol = pump
    rule, _ = E.find_rule(pol.pomdp, pol, E.belief_graph(pol.pomdp, pol, max_nodes=3000))
    a = simulate_cycles(case.problem, rule, case.bank, cycles=3000, seed=11, engine="hook")
    b = simulate_cycles(case.problem, rule, case.bank, cycles=3000, seed=11, engine="python")
    np.testing.assert_array_equal(a, b)
    assert "P(" in rule.describe()


def test_rule_exceptions_and_bad_label(pump):
    _, pol = pump
    r = E.BeliefRule(pol.pomdp, (2,), 0.5, int(Action.PM), 0.2, int(Action.IN), {"alarm": int(Action.IN)})
    B = np.array([[0.1, 0.1, 0.8], [0.1, 0.1, 0.8], [0.7, 0.0, 0.3]])
    np.testing.assert_array_equal(r.decide(B, np.array([0, 2, 1])), [Action.PM, Action.IN, Action.IN])
    assert "after label alarm: inspect" in r.describe().lower()
    with pytest.raises(Exception, match="unknown label"):
        E.BeliefRule(pol.pomdp, (2,), 0.5, 1, 0.2, 2, {"nope": 1})


def test_depth_is_validated(pump):
    _, pol = pump
    with pytest.raises(Exception, match="depth"):
        E.decision_table(pol.pomdp, pol, depth=0)


def test_rule_with_exception_in_table_and_graph(pump):
    """A rule whose action depends on the label: the table keeps (belief, label) apart and its mass still
    flows; its graph evaluation agrees with Monte Carlo's interval when it closes or brackets it."""
    case, pol = pump
    rule = E.BeliefRule(pol.pomdp, (1, 2), 0.9, int(Action.PM), math.inf, int(Action.IN), {"alarm": int(Action.PM)})
    table, d = E.decision_table(pol.pomdp, rule, depth=5, min_prob=0.0)
    assert (table.loc[table["label"] == "alarm", "action"] == "replace").all()
    r = d["reached"].to_numpy()
    np.testing.assert_allclose(r[1:], r[:-1] - d["replaced"].to_numpy()[:-1] - d["failed"].to_numpy()[1:], atol=1e-12)
    ev = E.evaluate_graph(E.belief_graph(pol.pomdp, rule, max_nodes=20000))
    mc = evaluate_mc(case.problem, rule, case.bank, cycles=100_000, seed=2)
    assert ev.lower <= mc.cost_rate_ci95[1] and mc.cost_rate_ci95[0] <= ev.upper
