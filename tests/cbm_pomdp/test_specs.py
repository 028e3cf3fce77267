"""Policy specs: the parser of `KIND[:key=value,...]`, the table of kinds and a user-added kind."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import Action
from cbm_pomdp.specs import (
    DEFAULT_POLICY_SPECS,
    default_policies,
    parse_policy_spec,
    policy_kinds,
    register_policy_kind,
)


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
