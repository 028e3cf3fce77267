"""Policies: the design note's rules and their array tables."""

from __future__ import annotations

import numpy as np

from cbm_pomdp.model import Action, State
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle, RunToFailure, perfect_bank
from cbm_pomdp.protocols import Policy
from cbm_pomdp.specs import (
    default_policies,
)

H = np.array([0.7, 0.1, 0.1, 0.1])
O_SURE = np.array([0.1, 0.7, 0.1, 0.1])
O_WEAK = np.array([0.3, 0.35, 0.2, 0.15])
TIE_HO = np.array([0.4, 0.4, 0.1, 0.1])


def test_all_follow_the_protocol_with_stable_names():
    names = [p.name for p in default_policies()]
    assert names == ["TBR(tau=4)", "TBI(tau=1)", "CBR0", "CBR1(eta1=0.4)", "CBR2(eta2=0.4)", "RTF", "Oracle"]
    for p in default_policies():
        assert isinstance(p, Policy)
        assert p.initial_info() == 0


def test_tbr_replaces_in_step_tau():
    p = TBR(4)
    acts = [p.action(age, O_SURE) for age in range(4)]
    assert acts == [Action.NONE] * 3 + [Action.PM]


def test_tbi_inspects_every_tau_steps():
    p = TBI(3)
    acts = [p.action(age, H) for age in range(9)]
    assert [a for a, act in enumerate(acts) if act == Action.IN] == [2, 5, 8]
    assert set(acts) <= {Action.NONE, Action.IN}


def test_threshold_rules():
    assert CBR0().action(0, H) == Action.NONE
    assert CBR0().action(0, O_WEAK) == Action.PM
    assert CBR0().action(0, TIE_HO) == Action.NONE  # tie towards H
    assert CBR1(0.4).action(0, O_SURE) == Action.PM
    assert CBR1(0.4).action(0, O_WEAK) == Action.NONE  # 0.35 is not > 0.4
    assert CBR1(0.7).action(0, O_SURE) == Action.NONE  # strict inequality
    assert CBR2(0.4).action(0, O_WEAK) == Action.IN  # max p < eta2: inspect
    assert CBR2(0.4).action(0, O_SURE) == Action.PM  # confident: act as CBR0
    assert CBR2(0.4).action(0, H) == Action.NONE
    assert CBR2(0.4).action(0, TIE_HO) == Action.NONE  # 0.4 is not < 0.4; argmax H
    assert RunToFailure().action(10**6, O_SURE) == Action.NONE


def test_oracle_sees_the_true_state():
    o = Oracle()
    assert o.uses_true_state
    bank = perfect_bank()
    assert [o.action(0, bank.probs[bank.rows_of(s)[0]]) for s in range(4)] == [Action.NONE] + [Action.PM] * 3


def test_tables_agree_with_action_on_every_row_and_age():
    bank = synthetic_bank(seed=5)
    for p in [*default_policies(), TBR(2), TBI(3), CBR1(0.9), CBR2(0.55)]:
        tab = p.tables(bank)
        assert not tab.age_actions.flags.writeable and not tab.row_actions.flags.writeable
        for age in range(7):
            forced = tab.age_actions[tab.age_index(age)]
            for r in range(0, bank.n, 37):
                expect = forced if forced != Action.NONE else tab.row_actions[r]
                assert p.action(age, bank.probs[r]) == expect


def test_update_counts_the_age():
    p = TBI(2)
    assert p.update(3, Action.IN, H, State.H) == 4
