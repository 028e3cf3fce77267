"""The POMDP solvers on the general model (any m alive states, per-state C_P, operating costs, imperfect
inspection, discount) against independent truth computed here: brute force over replace-sets, closed-form
renewal equations of the age policies, a plain-Python simulation, an age value iteration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.case import example
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies._belief_kernels import belief_act, belief_init, belief_update
from cbm_pomdp.policies.full_info import fi_rate
from cbm_pomdp.solvers.discounted import to_finite
from cbm_pomdp.solvers.grid_lp import GridLP
from cbm_pomdp.solvers.info_bounds import full_information, inspection_only
from cbm_pomdp.solvers.pbvi import RenewalPBVI

GAP = 1e-3
SETTINGS = settings(max_examples=4, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ---------------------------------------------------------------- random general problems
def random_problem(seed: int, m: int, perfect: bool = True, op: bool = True, discount: float | None = None):
    """A chain on m alive states + 1 failed: forward moves between degraded states, sudden failure from new."""
    rng = np.random.default_rng(seed)
    n = m + 1
    P = np.zeros((n, n))
    for s in range(m):
        w = rng.uniform(0.0, 1.0, size=n - s - 1) * (rng.random(n - s - 1) < 0.8)
        w[-1] = max(w[-1], 0.05 if s == 0 else 0.2)  # a failure path everywhere
        stay = rng.uniform(0.6, 0.95) if s == 0 else rng.uniform(0.3, 0.85)
        P[s, s] = stay
        P[s, s + 1:] = (1 - stay) * w / w.sum()
    P[m, m] = 1.0
    names = [f"s{k}" for k in range(m)] + ["failed"]
    c_p = {s: float(rng.uniform(3, 15)) for s in names[:m]}
    det = None if perfect else {s: float(rng.uniform(0.6, 1.0)) for s in names[1:m]} | {"s0": 0.05}
    opc = {s: float(rng.uniform(0, 2)) for s in names[1:m]} if op else 0.0
    return CBMProblem(P, c_i=float(rng.uniform(0.5, 3)), c_p=c_p, c_c=float(rng.uniform(40, 90)), states=names,
                      operating=opc, detection=det, discount=discount)


def random_obs(seed: int, m: int, n_obs: int = 3) -> ObservationModel:
    rng = np.random.default_rng(seed + 1000)
    Z = rng.dirichlet(np.ones(n_obs) * 0.7, size=m) + 0.5 * np.eye(m, n_obs)
    return ObservationModel(Z / Z.sum(axis=1, keepdims=True), kind="matrix", smoothing=0.0, source="test")


def brute_force_full_information(pr: CBMProblem) -> float:
    """min over every replace-set R of the alive states of ECC / ECL (renewal reward, linear solves)."""
    m = pr.n_alive
    Q = pr.transition[:m, :m]
    step = pr.p_fail * pr.c_c + Q @ pr.operating
    best = np.inf
    for R in itertools.product([False, True], repeat=m):
        R = np.array(R)
        A = np.eye(m) - Q * (~R)[None, :]
        cost = np.linalg.solve(A, step + Q @ np.where(R, pr.c_p, 0.0))[0]
        length = np.linalg.solve(A, np.ones(m))[0]
        best = min(best, cost / length)
    return best


def age_policies_best(pr: CBMProblem, K: int = 400) -> float:
    """min over TBR(tau), TBI(tau) (perfect inspection) and run to failure, by renewal reward over the age."""
    m = pr.n_alive
    Q, fail = pr.transition[:m, :m], pr.p_fail
    pi = np.zeros(m)
    pi[0] = 1.0                                   # P(alive state at age k, no failure yet)
    ecc = ecl = 0.0                               # failure and operating costs, lengths before age tau
    best = np.inf
    for tau in range(1, K + 1):
        f = pi @ fail
        nxt = pi @ Q
        ecc += f * pr.c_c + nxt @ pr.operating
        ecl += f * tau
        pi = nxt
        alive = pi.sum()
        best = min(best, (ecc + pi @ pr.c_p) / (ecl + alive * tau))                 # TBR(tau)
        # TBI(tau): a clean report leaves a new component (the cycle of the belief process restarts)
        found = pi[1:] @ pr.c_p[1:]
        best = min(best, (ecc + alive * pr.c_i + found) / (ecl + alive * tau))
    life = np.linalg.solve(np.eye(m) - Q, np.ones(m))[0]
    op_life = np.linalg.solve(np.eye(m) - Q, Q @ pr.operating)[0]
    return min(best, (pr.c_c + op_life) / life)                                       # run to failure


def simulate(policy, pr: CBMProblem, obs: ObservationModel, cycles: int, seed: int) -> tuple[float, float]:
    """Cost rate and its 95 % half-width of the belief policy, by a plain-Python simulation of the model's timing."""
    rng = np.random.default_rng(seed)
    m, P, Z, det, pomdp = pr.n_alive, pr.transition, obs.Z, pr.detection, policy.pomdp
    cost = np.zeros(cycles)
    length = np.zeros(cycles)
    for i in range(cycles):
        s, b, c, t = 0, pomdp.b0, 0.0, 0
        while True:
            t += 1
            s = int(rng.choice(P.shape[0], p=P[s]))
            if s >= m:
                c += pr.c_c
                break
            c += pr.operating[s]
            o = int(rng.choice(Z.shape[1], p=Z[s]))
            b = pomdp.update(b, o)
            a = policy.act(b)
            if a == Action.PM:
                c += pr.c_p[s]
                break
            if a == Action.IN:
                c += pr.c_i
                if rng.random() < det[s]:
                    c += pr.c_p[s]
                    break
                b = pomdp.inspect(b)[1][0]
        cost[i], length[i] = c, t
    g = cost.sum() / length.sum()
    r = cost - g * length  # delta method for the ratio estimator
    return g, 1.96 * r.std(ddof=1) / np.sqrt(cycles) / length.mean()


# ---------------------------------------------------------------- identities
@SETTINGS
@given(seed=st.integers(0, 10_000), m=st.integers(2, 4))
def test_perfect_observation_gives_the_full_information_optimum(seed, m):
    pr = random_problem(seed, m)
    g_fi = brute_force_full_information(pr)
    assert fi_rate(pr)[0] == pytest.approx(g_fi, rel=1e-10)
    assert full_information(pr).upper == pytest.approx(g_fi, rel=1e-9)
    res = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(MaintenancePOMDP(pr, ObservationModel.perfect(m)))
    assert res.success
    assert res.lower - 1e-9 <= g_fi <= res.upper + 1e-9


@SETTINGS
@given(seed=st.integers(0, 10_000), m=st.integers(2, 4))
def test_uninformative_observation_gives_the_best_age_policy(seed, m):
    pr = random_problem(seed, m)
    g_age = age_policies_best(pr)
    res = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(MaintenancePOMDP(pr, ObservationModel.uninformative(m)))
    assert res.success
    assert res.lower - 1e-7 <= g_age <= res.upper + 1e-7
    assert inspection_only(pr, horizon=300).value == pytest.approx(g_age, rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 8])
def test_permuting_the_states_changes_no_bound(seed):
    m = 4
    pr = random_problem(seed, m, perfect=False)
    obs = random_obs(seed, m)
    perm = [0, 3, 1, 2]  # the degraded states given in another order (canonical order follows it)
    full = perm + [m]
    pr2 = CBMProblem(pr.transition[np.ix_(full, full)], c_i=pr.c_i, c_p=pr.c_p[perm], c_c=pr.c_c,
                     states=[pr.states[k] for k in full], operating=pr.operating[perm], detection=pr.detection[perm])
    obs2 = ObservationModel(obs.Z[perm], kind="matrix", smoothing=0.0, source="test")
    assert pr2.alive == tuple(pr.alive[k] for k in perm)
    assert fi_rate(pr2)[0] == pytest.approx(fi_rate(pr)[0], rel=1e-12)
    # certified bounds are valid at any stop (a time limit included): both brackets hold the same g*
    a = RenewalPBVI(rel_gap=GAP, time_limit=15).solve(MaintenancePOMDP(pr, obs))
    b = RenewalPBVI(rel_gap=GAP, time_limit=15).solve(MaintenancePOMDP(pr2, obs2))
    assert max(a.lower, b.lower) <= min(a.upper, b.upper) + 1e-9
    assert a.rel_gap < 0.01 and b.rel_gap < 0.01
    # the Kuhn triangulation depends on the coordinate order, so the grid bounds differ: both stay below
    for po in (MaintenancePOMDP(pr, obs), MaintenancePOMDP(pr2, obs2)):
        assert GridLP(6).solve(po).lower <= min(a.upper, b.upper) + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pump", "competing"])
def test_bounds_bracket_the_simulated_cost_of_the_solved_policy(name):
    case = example(name)
    pomdp = case.pomdp
    res = RenewalPBVI(rel_gap=GAP, time_limit=60).solve(pomdp)
    assert res.success
    g, hw = simulate(res.policy, case.problem, pomdp.obs, cycles=6000, seed=1)
    assert g - hw <= res.upper and res.lower <= g + hw  # an achievable cost, within sampling error of [L, U]
    grid = GridLP(20).solve(pomdp)
    assert grid.success and grid.lower <= res.upper + 1e-9


def test_belief_kernels_match_the_python_filter_and_inspection():
    case = example("pump")
    pomdp = case.pomdp
    res = RenewalPBVI(rel_gap=1e-2, time_limit=20).solve(pomdp)
    pol = res.policy
    probs = case.bank.probs
    kern = pol.mc_kernel(probs)
    assert kern.mem_size == 3 * pomdp.m
    mem = np.zeros(kern.mem_size)
    rng = np.random.default_rng(0)
    for _ in range(40):
        belief_init(mem, kern.params)
        info = pol.initial_info()
        for _ in range(int(rng.integers(1, 15))):
            r = int(rng.integers(len(probs)))
            a_py = pol.action(info, probs[r])
            assert int(belief_act(mem, r, kern.params)) == int(a_py)
            if a_py == Action.PM:
                break
            revealed = 0 if a_py == Action.IN else -1
            info = pol.update(info, a_py, probs[r], 0 if revealed == 0 else None)
            belief_update(mem, int(a_py), r, revealed, kern.params)
            np.testing.assert_allclose(mem[: pomdp.m], info, atol=1e-12)
    # a clean inspection: b (1 - detect) normalised
    b = np.array([0.5, 0.3, 0.2])
    expect = b * (1 - pomdp.detection) / (b * (1 - pomdp.detection)).sum()
    np.testing.assert_allclose(pomdp.inspect(b)[1][0], expect)


def test_policy_file_keeps_names(tmp_path):
    case = example("competing")
    res = RenewalPBVI(rel_gap=1e-2, time_limit=20).solve(case.pomdp)
    path = res.policy.save(tmp_path / "p.json")
    back = type(res.policy).load(path)
    assert back.problem.alive == case.problem.alive and back.obs.labels == res.policy.obs.labels
    np.testing.assert_array_equal(back.A, res.policy.A)


# ---------------------------------------------------------------- discounted
def age_discounted_value(pr: CBMProblem, gamma: float, K: int = 400) -> float:
    """V* from a new component of the uninformative problem with perfect inspection: value iteration over
    the age. Values at a decision point are in units of the weight of its step; continuing charges the
    next step's cost one step later (``gamma``); a renewal restarts with ``W`` (the first step weighted 1)."""
    m = pr.n_alive
    Q, fail = pr.transition[:m, :m], pr.p_fail
    B = np.zeros((K + 2, m))
    d = np.zeros(m)
    d[0] = 1.0
    for k in range(K + 2):
        B[k] = d / d.sum()
        d = d @ Q
    step = B @ (fail * pr.c_c + Q @ pr.operating)
    qF = B @ fail
    V = np.zeros(K + 2)   # V[k]: decision point at age k (k >= 1); V[K + 1] stands for every later age
    W = 0.0
    for _ in range(200_000):
        nxt = np.append(V[1:], V[-1])
        cont = gamma * (step + (1 - qF) * nxt + qF * gamma * W)
        pm = B @ pr.c_p + gamma * W
        insp = pr.c_i + B @ (pr.detection * pr.c_p) + gamma * W  # a clean report leaves a new component
        newV = np.minimum(np.minimum(cont, pm), insp)
        newW = step[0] + (1 - qF[0]) * V[1] + qF[0] * gamma * W
        if max(np.abs(newV - V).max(), abs(newW - W)) < 1e-11:
            return newW
        V, W = newV, newW
    raise AssertionError("no convergence")


@pytest.mark.slow
def test_discounted_bounds_bracket_the_age_optimum_and_approach_the_average():
    m = 3
    pr = random_problem(5, m, discount=0.9)
    pomdp = MaintenancePOMDP(pr, ObservationModel.uninformative(m))
    flat = to_finite(pomdp)
    assert flat.discount == 0.9 and len(flat.states) == 2 * m + 1
    res = solve(pomdp, "hsvi", rel_gap=1e-5, time_limit=30)
    v = age_discounted_value(pr, 0.9)
    assert res.lower - 1e-7 <= v <= res.upper + 1e-7
    # (1 - gamma) V* -> g* = the best age policy's rate (the age value iteration, an independent truth)
    g = age_policies_best(pr.replace(discount=None))
    errs = [abs((1 - gamma) * age_discounted_value(pr, gamma, K=3000) - g) for gamma in (0.99, 0.999)]
    # O(1 - gamma); 0 when the optimum renews at every step
    assert errs[1] <= max(errs[0] / 5, 1e-9) and errs[1] < 1e-2 * g


def test_average_methods_refuse_a_discounted_problem():
    pomdp = MaintenancePOMDP(random_problem(1, 2, discount=0.95), ObservationModel.perfect(2))
    with pytest.raises(InputError, match="average"):
        solve(pomdp, "grid-lp")
    with pytest.raises(InputError, match="objective"):
        RenewalPBVI().solve(pomdp)
