"""Sweep parameters on any config: names by the user's states, the self-loop absorbing a change."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.sweeps.grid import PARAMETERS, apply_params, param_values, parameter_names, parse_grid
from analysis.sweeps.sensitivity import tornado_points
from cbm_common import InputError
from cbm_pomdp.case import example
from cbm_pomdp.model import CBMProblem

PAPER = CBMProblem.paper()
PUMP = example("pump").problem


def test_the_paper_keeps_its_nine_parameters_and_p_HO_is_P_H_O():
    assert parameter_names(PAPER) == PARAMETERS
    a, b = apply_params(PAPER, {"p_HO": 0.2}), apply_params(PAPER, {"P[H][O]": 0.2})
    expected = PAPER.transition.copy()
    expected[0, 1] = 0.2
    expected[0, 0] = 1.0 - (0.2 + 0.10 + 0.05)
    np.testing.assert_array_equal(a.transition, b.transition)
    np.testing.assert_allclose(a.transition, expected, rtol=0, atol=1e-15)


def test_a_transition_entry_moves_only_its_row_and_the_self_loop_absorbs():
    q = apply_params(PUMP, {"P[worn][severe]": 0.2})
    w = PUMP.states.index("worn")
    expected = PUMP.transition.copy()
    expected[w] = [0.0, 1.0 - 0.2 - 0.03, 0.2, 0.03]
    np.testing.assert_allclose(q.transition, expected, rtol=0, atol=1e-15)
    assert q.states == PUMP.states and np.array_equal(q.c_p, PUMP.c_p) and np.array_equal(q.detection, PUMP.detection)


def test_an_entry_names_the_same_transition_whatever_the_input_order():
    order = [2, 0, 3, 1]  # severe, new, failed, worn
    P = PUMP.transition[np.ix_(order, order)]
    shuffled = PUMP.replace(transition=P, states=tuple(PUMP.states[i] for i in order), new="new",
                            failed=("failed",))
    a, b = apply_params(PUMP, {"P[new][worn]": 0.1}), apply_params(shuffled, {"P[new][worn]": 0.1})
    for s in PUMP.states:  # the degraded states keep the input order, so compare entry by entry by name
        for t in PUMP.states:
            assert a.transition[a.state_index(s), a.state_index(t)] == pytest.approx(
                b.transition[b.state_index(s), b.state_index(t)], abs=1e-15)
    assert a.transition[0, a.state_index("worn")] == 0.1


def test_costs_and_inspection_parameters():
    q = apply_params(PUMP, {"C_P": 50.0})
    np.testing.assert_allclose(q.c_p, [30.0, 30.0, 50.0])  # scaled so that the largest is the value
    q = apply_params(PUMP, {"C_P": 50.0, "C_P.new": 1.0, "C_O.worn": 0.5, "C_I": 3.0})
    np.testing.assert_allclose(q.c_p, [1.0, 30.0, 50.0])
    np.testing.assert_allclose(q.operating, [0.0, 0.5, 2.0])
    assert q.c_i == 3.0
    q = apply_params(PUMP, {"detection": 0.6, "false_alarm": 0.1})
    np.testing.assert_allclose(q.detection, [0.1, 0.6, 0.6])
    q = apply_params(PUMP, {"detection.severe": 0.7})
    np.testing.assert_allclose(q.detection, [0.02, 0.8, 0.7])


@pytest.mark.parametrize("name", parameter_names(PUMP))
def test_every_default_parameter_round_trips(name):
    base = param_values(PUMP)[name]
    v = base * 0.9
    assert param_values(apply_params(PUMP, {name: v}), [name])[name] == pytest.approx(v, abs=1e-15)


def test_discount_is_a_parameter_of_a_discounted_problem_only():
    disc = PUMP.replace(discount=0.9)
    assert "discount" in parameter_names(disc) and "discount" not in parameter_names(PUMP)
    assert apply_params(disc, {"discount": 0.95}).discount == 0.95
    with pytest.raises(InputError, match="average"):
        apply_params(PUMP, {"discount": 0.95})
    with pytest.raises(InputError, match="invalid problem"):
        apply_params(disc, {"discount": 1.0})


@pytest.mark.parametrize(("params", "needle"), [
    ({"P[worn][severe]": 0.99}, "P[worn][worn] = -0.02"),
    ({"P[worn][worn]": 0.5}, "self-loop"),
    ({"P[failed][new]": 0.1}, "failed state"),
    ({"detection.worn": 1.5}, "inspection.detection.worn"),
    ({"C_P.severe": -1.0}, "costs.preventive.severe"),
])
def test_invalid_points_are_refused_naming_the_parameter(params, needle):
    with pytest.raises(InputError) as exc:
        apply_params(PUMP, params)
    assert exc.value.field == "--grid" and needle in str(exc.value)


def test_parse_grid_takes_state_names_with_brackets_and_dots():
    assert parse_grid("P[worn][severe]=0.05:0.2:4").name == "P[worn][severe]"
    assert parse_grid(" C_P.severe = 20:30:3").name == "C_P.severe"


def test_tornado_on_a_general_config_moves_one_parameter_per_point():
    pts = tornado_points(PUMP, rel=0.5)
    names = parameter_names(PUMP)
    base = param_values(PUMP)
    assert set(pts["parameter"]) - {"base"} == set(names)
    for rec in pts.to_dict("records"):
        changed = [n for n in names if rec[n] != base[n]]
        assert changed == ([] if rec["side"] == "base" else [rec["parameter"]])
        q = apply_params(PUMP, {n: rec[n] for n in names})  # every point is a valid problem
        assert param_values(q, [rec["parameter"]] if rec["side"] != "base" else ["C_I"])
