"""Policies: the design note's rules, their array tables, the spec parser and its registry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import Action, State
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import CBR0, CBR1, CBR2, TBI, TBR, Oracle, RunToFailure, perfect_bank
from cbm_pomdp.protocols import Policy
from cbm_pomdp.specs import (
    DEFAULT_POLICY_SPECS,
    default_policies,
    parse_policy_spec,
    policy_kinds,
    register_policy_kind,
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
        tab = p.tables(bank.probs)
        assert not tab.age_actions.flags.writeable and not tab.row_actions.flags.writeable
        for age in range(7):
            forced = tab.age_actions[tab.age_index(age)]
            for r in range(0, bank.n, 37):
                expect = forced if forced != Action.NONE else tab.row_actions[r]
                assert p.action(age, bank.probs[r]) == expect


def test_update_counts_the_age():
    p = TBI(2)
    assert p.update(3, Action.IN, H, State.H) == 4


def test_parser_round_trips_the_defaults():
    for spec, p in zip(DEFAULT_POLICY_SPECS, default_policies(), strict=True):
        assert parse_policy_spec(spec) == p
    assert parse_policy_spec(" TBR : tau = 7 ").name == "TBR(tau=7)"
    assert parse_policy_spec("cbr2:eta=1").name == "CBR2(eta2=1)"


@pytest.mark.parametrize(
    "spec",
    ["", "nope", "tbr", "tbr:", "tbr:tau=0", "tbr:tau=-3", "tbr:tau=2.5", "tbr:tau=x", "tbi:tau=0",
     "cbr1:eta=0", "cbr1:eta=1.01", "cbr2:eta=-0.2", "cbr2:eta=nan", "cbr1:eta=inf", "cbr1:tau=4",
     "cbr0:eta=0.3", "tbr:tau=4,tau=5", "tbr:tau", "oracle:x=1"],
)
def test_parser_rejects_bad_specs(spec):
    with pytest.raises(InputError) as err:
        parse_policy_spec(spec)
    assert err.value.field == "policy"
    assert "\n" not in str(err.value)
    assert repr(spec) in str(err.value)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_eta_accepted_iff_in_unit_interval(eta):
    ok = bool(np.isfinite(eta) and 0 < eta <= 1)
    try:
        p = parse_policy_spec(f"cbr1:eta={eta!r}")
    except InputError:
        assert not ok
    else:
        assert ok and p.eta1 == eta


@given(st.integers(-5, 50))
def test_tau_accepted_iff_positive(tau):
    if tau >= 1:
        assert parse_policy_spec(f"tbi:tau={tau}").tau == tau
    else:
        with pytest.raises(InputError):
            parse_policy_spec(f"tbi:tau={tau}")


def test_registry_accepts_new_kinds():
    class Always:
        name = "ALWAYS_IN"

        def initial_info(self):
            return None

        def action(self, info, posterior):
            return Action.IN

        def update(self, info, action, posterior, revealed):
            return info

    def factory(params):
        if params:
            raise InputError("policy", params, "takes no parameters")
        return Always()

    register_policy_kind("always-test", factory)
    try:
        assert "always-test" in policy_kinds()
        assert parse_policy_spec("always-test").name == "ALWAYS_IN"
        with pytest.raises(InputError, match="always-test:k=1"):
            parse_policy_spec("always-test:k=1")
    finally:
        from cbm_pomdp import specs

        specs._REGISTRY.pop("always-test")
