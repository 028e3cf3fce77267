"""Limits that keep every computation finite: refused up front, or a clear error, never a hang.

Each test states the independent truth it checks: the closed-form expected life of the chain, the
per-cycle lengths of an uncapped run, the declared limits.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.evaluation import _mc_kernels as K
from cbm_pomdp.evaluation import montecarlo as mc
from cbm_pomdp.evaluation.exact import MAX_CHAIN_STATES, evaluate_exact
from cbm_pomdp.evaluation.montecarlo import MAX_CYCLES, evaluate_mc
from cbm_pomdp.model import MAX_COST, MAX_EXPECTED_CYCLE, CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.policies.heuristics import TBR, RunToFailure
from cbm_pomdp.results import SolverError

PAPER = np.array(CBMProblem.paper().transition)


def test_a_failure_probability_near_zero_is_refused_with_the_expected_life():
    P = PAPER.copy()
    P[1] = [0.0, 1.0, 0.0, 0.0, 1e-300]  # sums to 1 in floating point, and P[O][F] > 0
    life = 1 / (1 - 0.75) + (0.1 / 0.25) / 1e-300  # E[time to H->fault] + P(O | onset) / p_OF
    with pytest.raises(InputError, match=f"expected time to failure is {life:.3g}".replace("+", r"\+")):
        CBMProblem(P)


def test_the_expected_life_limit_is_the_closed_form_of_run_to_failure():
    """A chain just under the cap is accepted and its RTF cycle length is that closed form."""
    p_f = 1.05 / MAX_EXPECTED_CYCLE  # life 1/0.25 + 1/p_f < 1e6
    prob = CBMProblem.from_rates([0.1, 0.1, 0.05], [p_f, p_f, p_f])
    life = 1 / 0.25 + 1 / p_f
    assert evaluate_exact(prob, RunToFailure()).ecl == pytest.approx(life, rel=1e-9)
    with pytest.raises(InputError, match="expected time to failure"):
        CBMProblem.from_rates([0.1, 0.1, 0.05], [p_f / 2, p_f, p_f])


@pytest.mark.parametrize("field,value", [("c_i", 1e308), ("c_p", MAX_COST * 10), ("c_c", float("inf"))])
def test_costs_that_would_overflow_are_refused(field, value):
    with pytest.raises(InputError, match="costs"):
        CBMProblem(PAPER, **{field: value})


def test_numbers_written_as_strings_are_refused(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[model]\ntransition = [["0.75", 0.1, 0.1, 0.05, 0], [0, 0.8, 0, 0, 0.2], [0, 0, 0.7, 0, 0.3], '
                   "[0, 0, 0, 0.6, 0.4], [0, 0, 0, 0, 1]]\n")
    with pytest.raises(InputError, match=r"model.transition\[0\]\[0\]: must be a number"):
        CBMProblem.from_toml(cfg)


def test_a_typo_in_a_section_name_is_refused_with_a_hint(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[cost]\ninspection = 5\n")
    with pytest.raises(InputError, match=r"unknown section.*did you mean \[costs\]"):
        CBMProblem.from_toml(cfg)


def test_absurd_cycle_counts_are_refused_at_once():
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="cycles"):
        evaluate_mc(CBMProblem.paper(), TBR(4), default_bank(), cycles=MAX_CYCLES + 1)
    assert time.perf_counter() - t0 < 5  # refused before any allocation or simulation


def test_an_exact_chain_too_large_to_factorise_is_refused():
    tau = MAX_CHAIN_STATES // 4 + 1  # 4 conditions (H, O, I, B) per age
    with pytest.raises(InputError, match="Monte Carlo"):
        evaluate_exact(CBMProblem.paper(), TBR(tau))


def test_the_kernel_step_cap_counts_exactly_the_cycles_that_reach_it():
    """With a cap of k steps, the truncated count equals the number of uncapped cycles of length >= k."""
    prob, bank = CBMProblem.paper(), default_bank()
    lay, cum = mc._setup(prob, RunToFailure(), bank, False)
    ages, cyclic, rows = mc._table_arrays(RunToFailure(), lay)
    n = 20_000
    keys = mc._keys(7, -(-n // mc.CHUNK))
    length, _, _ = K.table_cycles(keys, mc.CHUNK, n, mc._thr(cum), ages, cyclic, rows, *mc._layout_args(lay))
    cap = 12
    sums = K.table_chunks(keys, mc.CHUNK, n, mc._costs(prob), mc._thr(cum), ages, cyclic, rows,
                          *mc._layout_args(lay), cap).sum(axis=0)
    assert sums[9] == np.sum(length >= cap) > 0
    with pytest.raises(SolverError, match="reached"):
        mc._check_truncated("RTF", sums)


def test_batched_kernel_calls_give_the_same_sums_as_one_call(monkeypatch):
    """The interruptible batching (BATCH chunks per call) changes no bit of the estimate."""
    monkeypatch.setattr(mc, "BATCH", 2)
    prob, bank = CBMProblem.paper(), default_bank()
    n = 5 * mc.CHUNK + 123
    lay, cum = mc._setup(prob, TBR(4), bank, False)
    ages, cyclic, rows = mc._table_arrays(TBR(4), lay)
    keys = mc._keys(3, -(-n // mc.CHUNK))
    costs = mc._costs(prob)
    one = K.table_chunks(keys, mc.CHUNK, n, costs, mc._thr(cum), ages, cyclic, rows, *mc._layout_args(lay))
    ev = evaluate_mc(prob, TBR(4), bank, cycles=n, seed=3)
    assert ev.cost_rate == one.sum(axis=0)[3] / one.sum(axis=0)[1]


@pytest.mark.parametrize("sizes", ["states: 100000000\nactions: 2\nobservations: 2",
                                   "states: 100000\nactions: 2\nobservations: 100000000",
                                   "states: 20000\nactions: 100000\nobservations: 2"])
def test_declared_pomdp_sizes_are_refused_before_allocating(sizes):
    """The dense model of the declared sizes (8 bytes x A x S x (S + O + 1)) is over the 4 GiB default."""
    from cbm_pomdp.finite.pomdp_io import parse_pomdp

    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"GiB, more than the limit"):
        parse_pomdp("discount: 0.9\nvalues: reward\n" + sizes + "\n")
    assert time.perf_counter() - t0 < 5


def test_max_memory_raises_the_pomdp_limit():
    from cbm_pomdp.finite.pomdp_io import parse_pomdp

    text = "discount: 0.9\nvalues: reward\nstates: 300\nactions: 2\nobservations: 2\n"
    with pytest.raises(InputError, match="GiB"):
        parse_pomdp(text, max_memory=1e5)  # 8 * 2 * 300 * 303 = 1.45 MB > 100 kB
    with pytest.raises(InputError, match="row sums to 0"):  # passes the size check, then the file is incomplete
        parse_pomdp(text, max_memory=1e7)


def test_discount_zero_is_the_one_step_value():
    """gamma = 0: V*(b0) = max_a b0 . R[a] exactly (it raised ZeroDivisionError in the trial's excess gap)."""
    from cbm_pomdp.finite.pbvi import PBVI
    from cbm_pomdp.finite.pomdp_io import parse_pomdp

    text = """discount: 0
values: reward
states: 2
actions: 3
observations: 2
start: uniform
T: * identity
O: 0 : 0 0.85 0.15
O: 0 : 1 0.15 0.85
O: 1 uniform
O: 2 uniform
R: 0 : * : * : * -1
R: 1 : 0 : * : * 10
R: 1 : 1 : * : * -100
R: 2 : 0 : * : * -100
R: 2 : 1 : * : * 10
"""
    model = parse_pomdp(text)  # Tiger with gamma = 0: listen (-1) beats opening a door (-45)
    one_step = max(model.start @ model.rewards()[a] for a in range(3))
    res = PBVI(abs_gap=1e-9).solve(model)
    assert res.success and res.lower == pytest.approx(one_step) == pytest.approx(-1.0)
    assert res.upper == pytest.approx(one_step)


def test_every_stage_section_is_a_known_config_section():
    """The simulator's own sections are accepted by the one reader (one file serves every stage)."""
    from cbm_common.config import SECTIONS as KNOWN
    from simulator.config import SECTIONS

    assert set(SECTIONS) <= set(KNOWN)
