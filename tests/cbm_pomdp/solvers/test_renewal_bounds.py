"""The CBM POMDP optimum: sanity identities (oracle, age DP), ordering against threshold policies."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_pomdp.case import example
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.evaluation.optimize import optimize
from cbm_pomdp.finite.pbvi import sawtooth
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.observe.observation import ETA_GRID, ObservationModel
from cbm_pomdp.policies._belief_kernels import sawtooth_lower
from cbm_pomdp.policies.full_info import fi_rate, fi_values
from cbm_pomdp.policies.heuristics import CBR1, CBR2
from cbm_pomdp.results import Status
from cbm_pomdp.solvers.pbvi import RenewalPBVI
from cbm_pomdp.solvers.renewal_bounds import CBMBounds

PAPER = CBMProblem.paper()
GAP = 1e-3


def _bracket(res, value, slack=1e-9):
    return res.lower - slack <= value <= res.upper + slack


# ---------------------------------------------------------------- independent age DP (uninformative model)
def age_dp_rate(problem: CBMProblem, horizon: int = 150) -> float:
    """Best age-based continue/inspect/replace schedule: bisection on g of h_g(new) = 0, with h_g by backward
    induction over the age (the belief after a steps without information is the normalised e_H P^a) and a
    bisection for the value v0 after a clean inspection (age 0 again; f(v0) - v0 decreases since the
    slope of f is the probability of a clean inspection before the renewal, < 1)."""
    P = problem.transition
    dists = [np.array([1.0, 0, 0, 0, 0])]
    for _ in range(horizon):
        dists.append(dists[-1] @ P)
    beliefs = [d[:4] / d[:4].sum() for d in dists]
    pf = problem.p_fail[1:]

    def c0(g: float, v0: float, v_fault: np.ndarray) -> float:
        V_next = problem.c_p[0]  # beyond the horizon (survival < 1e-14): replace, a negligible restriction
        for a in range(horizon - 1, -1, -1):
            b = beliefs[a]
            q = b @ P[:4]
            cont = -g + q[4] * problem.c_c + (1 - q[4]) * V_next
            if a == 0:
                return cont
            V_next = min(cont, problem.c_p[0], problem.c_i + b[0] * v0 + b[1:] @ v_fault)
        raise AssertionError

    def h(g: float) -> float:
        v_fault = np.minimum(problem.c_p[0], problem.c_c - g / pf)
        lo, hi = -100.0 * problem.c_c, problem.c_p[0]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if min(problem.c_p[0], c0(g, mid, v_fault)) > mid else (lo, mid)
        return c0(g, 0.5 * (lo + hi), v_fault)

    lo, hi = 0.0, problem.c_p[0]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if h(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def age_discounted_renewal_value(problem: CBMProblem, gamma: float, horizon: int = 150) -> float:
    """``V_gamma`` at a renewal of the uninformative CBM problem with discounted costs (value iteration over
    the age; a renewal, including PM at a decision point, restarts at age 0 with value ``W``)."""
    P = problem.transition
    d = np.array([1.0, 0, 0, 0, 0])
    B = []
    for _ in range(horizon + 1):
        B.append(d[:4] / d[:4].sum())
        d = d @ P
    B = np.array(B)
    qF = (B @ P[:4])[:, 4]
    pf = problem.p_fail[1:]
    V = np.zeros(horizon + 1)
    Vk = np.zeros(3)
    W = 0.0
    for _ in range(200_000):
        cont = gamma * (qF * (problem.c_c + W) + (1 - qF) * np.append(V[1:], problem.c_p[0] + W))
        insp = problem.c_i + B[:, 0] * V[0] + B[:, 1:] @ Vk
        newV = np.minimum(np.minimum(cont, problem.c_p[0] + W), insp)
        newV[0] = min(cont[0], problem.c_p[0] + W)  # V after a clean inspection (a decision point at age 0)
        newVk = np.minimum(problem.c_p[0] + W, gamma * (pf * (problem.c_c + W) + (1 - pf) * Vk))
        newW = cont[0]
        if max(np.abs(newV - V).max(), np.abs(newVk - Vk).max(), abs(newW - W)) < 1e-10:
            return newW
        V, Vk, W = newV, newVk, newW
    raise AssertionError("value iteration did not converge")


# ---------------------------------------------------------------- memoryless policies under Z
def memoryless_rate(problem: CBMProblem, Z: np.ndarray, act: np.ndarray) -> float:
    """Exact rate of the symbol -> action policy ``act`` when symbols follow ``Z`` (4 linear equations)."""
    P = problem.transition
    A = np.zeros((4, 4))
    rc = np.zeros(4)
    rl = np.ones(4)
    for s in range(4):
        rc[s] += P[s, 4] * problem.c_c
        for t in range(4):
            for o in range(Z.shape[1]):
                w = P[s, t] * Z[t, o]
                if act[o] == 0:
                    A[s, t] += w
                elif act[o] == 1:
                    rc[s] += w * problem.c_p[0]
                else:
                    rc[s] += w * (problem.c_i + (problem.c_p[0] if t > 0 else 0.0))
                    if t == 0:
                        A[s, 0] += w
    x = np.linalg.solve(np.eye(4) - A, rc)
    y = np.linalg.solve(np.eye(4) - A, rl)
    return x[0] / y[0]


def threshold_actions(obs: ObservationModel, kind: str, eta: float) -> np.ndarray:
    """CBR1/CBR2(eta) as a symbol -> action map for the bins encoder (eta on the grid)."""
    k = list(obs.edges).index(eta)
    act = np.zeros(obs.n_obs, dtype=int)
    for o in range(obs.n_obs):
        s_hat, j = divmod(o, obs.n_bins)
        if kind == "cbr1":
            act[o] = 1 if (s_hat > 0 and j > k) else 0
        else:
            act[o] = 2 if j <= k else (1 if s_hat > 0 else 0)
    return act


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def bank():
    return default_bank()


@pytest.fixture(scope="module")
def solved_default(bank):
    return RenewalPBVI(rel_gap=GAP, time_limit=60).solve(MaintenancePOMDP.from_bank(PAPER, bank))


@pytest.fixture(scope="module")
def solved_unsmoothed(bank):
    obs = ObservationModel.from_bank(bank, smoothing=0.0)
    return obs, RenewalPBVI(rel_gap=GAP, time_limit=60).solve(MaintenancePOMDP(PAPER, obs))


# ---------------------------------------------------------------- the identities
def test_perfect_observation_gives_the_oracle(bank):
    res = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(MaintenancePOMDP(PAPER, ObservationModel.perfect()))
    assert res.status == Status.CONVERGED and res.rel_gap <= GAP
    assert _bracket(res, 2.5)


def test_uninformative_model_gives_the_best_age_schedule(bank):
    g_dp = age_dp_rate(PAPER)
    assert g_dp <= 4.5 + 1e-9  # TBI(1) is an age schedule with rate 4.5
    res = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(MaintenancePOMDP(PAPER, ObservationModel.uninformative()))
    assert res.status == Status.CONVERGED
    assert _bracket(res, g_dp, slack=1e-7)
    assert res.lower <= 4.5 and res.upper <= 4.5 * (1 + GAP)  # g* = g_dp <= 4.5; upper within the gap


@pytest.mark.slow
def test_discounted_values_approach_the_average_cost(bank):
    """(1 - gamma) V_gamma at a renewal -> g* (O(1 - gamma)), on the uninformative model where V_gamma is exact."""
    res = RenewalPBVI(rel_gap=1e-4, time_limit=30).solve(MaintenancePOMDP(PAPER, ObservationModel.uninformative()))
    errs = [abs((1 - gm) * age_discounted_renewal_value(PAPER, gm) - res.upper) for gm in (0.99, 0.999)]
    assert errs[1] < errs[0] / 5 and errs[1] < 5e-3


@pytest.mark.slow
def test_uninformative_on_other_costs(bank):
    """A case where the age schedule is not TBI(1): cheap replacement, dear inspection."""
    prob = PAPER.replace(c_i=4.0, c_p=6.0)
    g_dp = age_dp_rate(prob)
    res = RenewalPBVI(rel_gap=GAP, time_limit=30).solve(MaintenancePOMDP(prob, ObservationModel.uninformative()))
    assert res.status == Status.CONVERGED and _bracket(res, g_dp, slack=1e-7)


def test_default_bank_between_oracle_and_threshold_policies(bank, solved_default):
    res = solved_default
    assert res.status == Status.CONVERGED and res.rel_gap <= GAP
    best = min(optimize(PAPER, k, bank).evaluation.cost_rate for k in ("tbr", "tbi", "cbr1", "cbr2"))
    assert 2.5 <= res.lower <= res.upper <= best
    # the same ordering on the model's own (smoothed) observation law, for every threshold on the grid
    obs = res.policy.obs
    for kind in ("cbr1", "cbr2"):
        for eta in ETA_GRID:
            assert res.lower <= memoryless_rate(PAPER, obs.Z, threshold_actions(obs, kind, eta)) + 1e-12


def test_unsmoothed_model_is_the_bank_and_beats_every_grid_threshold(bank, solved_unsmoothed):
    obs, res = solved_unsmoothed
    assert res.status == Status.CONVERGED
    for kind, cls in (("cbr1", CBR1), ("cbr2", CBR2)):
        for eta in ETA_GRID[::3]:
            exact = evaluate_exact(PAPER, cls(eta), bank).cost_rate
            # the test's evaluator under Z reproduces the exact evaluator on the bank (alpha = 0)
            assert memoryless_rate(PAPER, obs.Z, threshold_actions(obs, kind, eta)) == pytest.approx(exact, rel=1e-9)
            assert res.lower <= exact + 1e-12


def test_time_limit_returns_bounds_without_claiming_convergence(bank):
    res = RenewalPBVI(rel_gap=1e-9, time_limit=0.3).solve(MaintenancePOMDP.from_bank(PAPER, bank))
    assert res.status in (Status.TIME_LIMIT, Status.MAX_ITER) and not res.success
    assert res.lower <= res.upper
    assert "time limit" in res.message or "iterations" in res.message


def test_persistent_is_refused(bank):
    """The POMDP assumes i.i.d. observations given the state: no solver takes ``persistent``."""
    import cbm_pomdp
    from cbm_common import InputError
    from cbm_pomdp.case import MaintenanceCase

    with pytest.raises(InputError, match="^persistent: is not a setting of method 'pbvi'"):
        cbm_pomdp.solve(MaintenanceCase.from_problem(PAPER, bank), "pbvi", persistent=True)


# ---------------------------------------------------------------- the bounds themselves
@pytest.mark.slow
def test_lower_bound_lies_below_the_plans(solved_unsmoothed):
    obs, _ = solved_unsmoothed
    bd = CBMBounds(MaintenancePOMDP(PAPER, obs))
    rng = np.random.default_rng(0)
    g = 3.3
    bd.set_lb_rate(g)
    for _ in range(6):
        bd.expand(g, rng)
        bd.ub_sweep(g)
        bd.lb_sweep()
    B = np.concatenate([bd.points, rng.dirichlet(np.ones(4) * 0.3, size=200)])
    ub = bd.ub_values(B, g)[0]
    lb = bd.lb_eval(B)
    assert np.all(lb <= ub + 1e-9)
    # the fault corners are exact: both bounds agree there
    np.testing.assert_allclose(bd.lb_eval(np.eye(4)[1:]), bd.exact_corners(g)[1:])


def test_compiled_sawtooth_matches_the_generic_one():
    rng = np.random.default_rng(1)
    pts = rng.dirichlet(np.ones(4), size=40)
    corners = rng.uniform(0, 5, size=4)
    values = pts @ corners + rng.uniform(-1, 2, size=40)
    Q = rng.dirichlet(np.ones(4), size=300) * rng.uniform(0.1, 2.0, size=(300, 1))
    np.testing.assert_allclose(sawtooth_lower(Q, corners, pts, values), -sawtooth(Q, -corners, pts, -values),
                               rtol=1e-12, atol=1e-12)


def _informed_sawtooth_reference(Q, corners, pts, values, alphas):
    """Plain numpy: ``max(q . c, f(q), max_i phi_i v_i + max(r_i . c, f(r_i)))``, ``r_i = q - phi_i b_i``,
    ``f = min_k . alpha_k``."""
    out = []
    for q in Q:
        best = max(q @ corners, (alphas @ q).min())
        for b, v in zip(pts, values, strict=True):
            phi = np.min(q[b > 0] / b[b > 0])
            r = q - phi * b
            best = max(best, phi * v + max(r @ corners, (alphas @ r).min()))
        out.append(best)
    return np.array(out)


def test_compiled_informed_sawtooth_matches_the_plain_formula():
    rng = np.random.default_rng(2)
    pts = rng.dirichlet(np.ones(5) * 0.5, size=30)
    pts[:5, 4] = 0.0  # some points on a face
    pts /= pts.sum(axis=1, keepdims=True)
    corners = rng.uniform(0, 5, size=5)
    alphas = rng.uniform(-1, 6, size=(3, 5))
    values = pts @ corners + rng.uniform(-1, 2, size=30)
    Q = rng.dirichlet(np.ones(5), size=200) * rng.uniform(0.1, 2.0, size=(200, 1))
    np.testing.assert_allclose(sawtooth_lower(Q, corners, pts, values, alphas),
                               _informed_sawtooth_reference(Q, corners, pts, values, alphas), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["paper", "pump", "competing"])
def test_informed_bound_is_the_fully_observed_value_under_perfect_observation(name):
    """Seeing the next state makes the fast informed bound's relaxation exact: min_k alpha_k(s) = V_FI(s)."""
    pr = example(name).problem
    bd = CBMBounds(MaintenancePOMDP(pr, ObservationModel.perfect(pr.n_alive)))
    for g in (0.5 * fi_rate(pr)[0], fi_rate(pr)[0], 2.0 * fi_rate(pr)[0]):
        np.testing.assert_allclose(bd.informed_vectors(g).min(axis=0), fi_values(pr, g), rtol=1e-9, atol=1e-9)


def test_informed_bound_lies_between_the_full_information_values_and_the_plans():
    """Under the vendor model of the pump: b . V_FI <= f(b) <= the solved plans' value, at random beliefs."""
    case = example("pump")
    bd = CBMBounds(case.pomdp)
    g = fi_rate(case.problem)[0] * 1.3
    rng = np.random.default_rng(3)
    B = rng.dirichlet(np.ones(case.problem.n_alive) * 0.5, size=300)
    for _ in range(4):
        bd.expand(g, rng)
        for _ in range(10):
            bd.ub_sweep(g)
    f = B @ bd.informed_vectors(g).T
    assert np.all(B @ fi_values(case.problem, g) <= f.min(axis=1) + 1e-9)
    assert np.all(f.min(axis=1) <= bd.ub_values(B, g)[0] + 1e-9)
