"""Monte Carlo: agreement with the exact values, kernels vs the Python reference, CRN, seeding."""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pytest
from scipy.stats import norm

from cbm_common import InputError
from cbm_pomdp.case import example
from cbm_pomdp.evaluation import _mc_kernels as K
from cbm_pomdp.evaluation import montecarlo
from cbm_pomdp.evaluation.exact import evaluate_exact, evaluate_tables
from cbm_pomdp.evaluation.montecarlo import DEFAULT_CYCLES, engine_of, evaluate_mc, simulate_cycles
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle, PolicyTables, RunToFailure
from cbm_pomdp.protocols import MCKernel
from cbm_pomdp.specs import default_policies

PAPER = CBMProblem.paper()
PUMP, COMPETING = example("pump"), example("competing")
POLICIES = [*default_policies(), TBR(3), TBI(2), CBR1(0.6), CBR2(0.5)]
#: Bonferroni over the exact-vs-MC comparisons of this module (cost rate and ECL x 2 modes x policies,
#: + 2 others).
N_COMPARISONS = 2 * 2 * len(POLICIES) + 2
Z_FAMILY = float(norm.ppf(1 - 0.05 / (2 * N_COMPARISONS)))


@pytest.fixture(scope="module")
def bank():
    return synthetic_bank(seed=0)


def _within(ev, exact_value: float, key: str = "cost_rate") -> bool:
    """Exact value inside the MC interval of ``key`` at family-wise level 95 % (interval scaled from 1.96)."""
    return abs(getattr(ev, key) - exact_value) <= getattr(ev, f"{key}_half_width") * Z_FAMILY / 1.959963984540054


@pytest.mark.slow
@pytest.mark.parametrize("persistent", [False, True], ids=["iid", "persistent"])
@pytest.mark.parametrize("policy", POLICIES, ids=lambda p: p.name)
def test_mc_agrees_with_exact(policy, persistent, bank):
    exact = evaluate_exact(PAPER, policy, bank, persistent=persistent)
    mc = evaluate_mc(PAPER, policy, bank, cycles=300_000, seed=11, persistent=persistent)
    assert mc.method == "mc" and mc.cycles == 300_000
    assert _within(mc, exact.cost_rate), (mc, exact)
    assert _within(mc, exact.ecl, "ecl"), (mc, exact)
    assert mc.preventive + mc.corrective == pytest.approx(1.0)


def test_default_cycles_reach_half_percent(bank):
    for p in default_policies():
        ev = evaluate_mc(PAPER, p, bank, cycles=DEFAULT_CYCLES, seed=0)
        assert ev.cost_rate_half_width <= 0.005 * ev.cost_rate, ev


@pytest.mark.slow
def test_delta_method_interval_covers_at_its_level():
    exact = evaluate_exact(PAPER, TBR(4)).cost_rate
    hits = [evaluate_mc(PAPER, TBR(4), cycles=2000, seed=s).contains(exact) for s in range(100)]
    assert 88 <= sum(hits) <= 100  # Binomial(100, 0.95): P(< 88) ~ 0.3 %


@pytest.mark.slow
@pytest.mark.parametrize("persistent", [False, True], ids=["iid", "persistent"])
def test_kernel_equals_python_reference_cycle_by_cycle(persistent, bank, monkeypatch):
    monkeypatch.setattr(montecarlo, "CHUNK", 700)  # cross chunk boundaries in both engines
    for p in [*default_policies(), TBI(3)]:
        a = simulate_cycles(PAPER, p, bank, cycles=1500, seed=4, persistent=persistent, engine="tables")
        b = simulate_cycles(PAPER, p, bank, cycles=1500, seed=4, persistent=persistent, engine="python")
        np.testing.assert_array_equal(a, b, err_msg=p.name)


def test_common_random_numbers_couple_the_policies(bank):
    rtf = simulate_cycles(PAPER, RunToFailure(), bank, cycles=50_000, seed=9)
    for tau in (1, 3, 6):
        tbr = simulate_cycles(PAPER, TBR(tau), bank, cycles=50_000, seed=9)
        np.testing.assert_array_equal(tbr[:, 0], np.minimum(rtf[:, 0], tau))
        np.testing.assert_array_equal(tbr[:, 2], rtf[:, 0] <= tau)
    tbi = simulate_cycles(PAPER, TBI(1), bank, cycles=50_000, seed=9)
    oracle = simulate_cycles(PAPER, Oracle(), bank, cycles=50_000, seed=9)
    np.testing.assert_array_equal(tbi[:, 0], oracle[:, 0])
    # CBR1 replaces on a subset of CBR0's rows, on the same paths and rows: its cycles are no shorter
    cbr0 = simulate_cycles(PAPER, CBR0(), bank, cycles=50_000, seed=9)
    cbr1 = simulate_cycles(PAPER, CBR1(0.5), bank, cycles=50_000, seed=9)
    assert np.all(cbr1[:, 0] >= cbr0[:, 0]) and np.any(cbr1[:, 0] > cbr0[:, 0])


def test_seeded_prefix_stable_and_thread_independent(bank):
    a = evaluate_mc(PAPER, CBR2(0.4), bank, cycles=200_000, seed=3)
    assert evaluate_mc(PAPER, CBR2(0.4), bank, cycles=200_000, seed=3) == a
    assert evaluate_mc(PAPER, CBR2(0.4), bank, cycles=200_000, seed=4).cost_rate != a.cost_rate
    long = simulate_cycles(PAPER, CBR2(0.4), bank, cycles=70_000, seed=3)
    np.testing.assert_array_equal(simulate_cycles(PAPER, CBR2(0.4), bank, cycles=1000, seed=3), long[:1000])
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = evaluate_mc(PAPER, CBR2(0.4), bank, cycles=200_000, seed=3)
    finally:
        numba.set_num_threads(threads)
    assert one == a


def _weighted(bank):
    """``bank`` with unequal row weights (a weighted bank that keeps its defect ids)."""
    return dataclasses.replace(bank, weights=np.random.default_rng(5).uniform(0.2, 2.0, bank.n))


#: (problem, bank, persistent, the kernel variant's flags: persistent, weighted, imperfect, has_op, disc)
VARIANTS = {
    "paper": (PAPER, None, False, (False, False, False, False, False)),
    "paper-persistent": (PAPER, None, True, (True, False, False, False, False)),
    "paper-discounted": (PAPER.replace(discount=0.9), None, False, (False, False, False, False, True)),
    "weighted-persistent": (PAPER, "weighted", True, (True, True, False, False, False)),
    "pump": (PUMP.problem, PUMP.bank, False, (False, True, True, True, False)),
    "pump-discounted": (PUMP.problem.replace(discount=0.95), PUMP.bank, False, (False, True, True, True, True)),
    "competing": (COMPETING.problem, COMPETING.bank, False, None),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(VARIANTS))
def test_every_kernel_variant_sums_as_the_python_reference(case, bank, monkeypatch):
    """Each compiled variant (flags as constants) against the reference path over the Policy protocol:
    the same 16 sums (lengths, costs, operating and discounted costs), up to the order of summation."""
    monkeypatch.setattr(montecarlo, "CHUNK", 700)  # cross chunk boundaries
    prob, b, persistent, flags = VARIANTS[case]
    b = bank if b is None else _weighted(bank) if b == "weighted" else b
    n = 2000
    keys = montecarlo._keys(6, -(-n // montecarlo.CHUNK))
    costs = montecarlo._costs(prob)
    for p in (TBR(3), TBI(2), CBR2(0.5)):
        lay, cum = montecarlo._setup(prob, p, b, persistent)
        args = montecarlo._layout_args(lay)
        if flags is not None:
            assert K.variant(args[0], args[1], args[-1], costs[2], costs[4]) == flags
        ages, cyclic, rows = montecarlo._table_arrays(p, lay)
        sums = K.table_chunks(keys, montecarlo.CHUNK, n, costs, montecarlo._thr(cum), ages, cyclic, rows, *args)
        ref = montecarlo._sums_of_cycles(montecarlo._python_cycles(p, keys, n, cum, lay, costs))
        np.testing.assert_allclose(sums.sum(axis=0), ref, rtol=1e-12, atol=0, err_msg=f"{case} {p.name}")


# ---------------------------------------------------------------------- policies with memory
class AgeThenCBR1:
    """TBR(tau) + CBR1(eta) written as a policy with memory (no tables): the Python path."""

    def __init__(self, tau: int, eta: float) -> None:
        self.tau, self.cbr1 = tau, CBR1(eta)
        self.name = f"AGE({tau})+{self.cbr1.name}"

    def initial_info(self):
        return {"age": 0}

    def action(self, info, posterior):
        if info["age"] + 1 >= self.tau:
            return Action.PM
        return self.cbr1.action(0, posterior)

    def update(self, info, action, posterior, revealed):
        return {"age": info["age"] + 1}

    def exact_tables(self, bank) -> PolicyTables:
        ages = np.zeros(self.tau, dtype=np.int64)
        ages[-1] = Action.PM
        return PolicyTables(ages, False, self.cbr1.tables(bank).row_actions)


@numba.njit
def _init(mem, params):
    mem[0] = 0.0


@numba.njit
def _act(mem, r, params):
    if mem[0] + 1.0 >= params[0]:
        return 1
    return params[1][r]


@numba.njit
def _update(mem, action, r, revealed, params):
    mem[0] += 1.0


class CompiledAgeThenCBR1(AgeThenCBR1):
    """The same policy with its own compiled kernel (the ``mc_kernel`` hook)."""

    def mc_kernel(self, probs):
        rows = np.array([self.cbr1.action(0, p) for p in probs], dtype=np.int64)  # the paper's labels
        return MCKernel(_init, _act, _update, (float(self.tau), rows), 1)


def test_engines_are_chosen_by_capability():
    assert engine_of(TBR(2)) == "tables"
    assert engine_of(AgeThenCBR1(3, 0.4)) == "python"
    assert engine_of(CompiledAgeThenCBR1(3, 0.4)) == "hook"


@pytest.mark.slow
@pytest.mark.parametrize("persistent", [False, True], ids=["iid", "persistent"])
def test_memory_policies_python_and_hook(persistent, bank):
    py, hook = AgeThenCBR1(5, 0.45), CompiledAgeThenCBR1(5, 0.45)
    a = simulate_cycles(PAPER, py, bank, cycles=3000, seed=2, persistent=persistent, engine="python")
    b = simulate_cycles(PAPER, hook, bank, cycles=3000, seed=2, persistent=persistent, engine="hook")
    np.testing.assert_array_equal(a, b)
    exact = evaluate_tables(PAPER, py.exact_tables(bank), bank, persistent=persistent).cost_rate
    ev_hook = evaluate_mc(PAPER, hook, bank, cycles=300_000, seed=8, persistent=persistent)
    assert _within(ev_hook, exact)
    if not persistent:
        ev_py = evaluate_mc(PAPER, py, bank, cycles=4000, seed=8)
        assert ev_py.cycles == 4000 and abs(ev_py.cost_rate - exact) < 4 * ev_py.cost_rate_half_width


def test_bad_cycles():
    for bad in (0, 1, -5, 2.5, True):
        with pytest.raises(InputError, match="cycles"):
            evaluate_mc(PAPER, TBR(2), cycles=bad)


def test_to_dict_keys(bank):
    d = evaluate_mc(PAPER, TBR(4), bank, cycles=1000).to_dict()
    assert list(d) == ["policy", "method", "cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective",
                       "cycles", "cost_rate_ci95"]
    lo, hi = d["cost_rate_ci95"]
    assert lo < d["cost_rate"] < hi
