"""The problem model: the paper's case, general chains (roles, canonical order), TOML round trip, and
every validation rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import FAULTS, MAX_EXPECTED_CYCLE, CBMProblem, State

PAPER_P = CBMProblem.paper().transition


def test_paper_case():
    p = CBMProblem.paper()
    assert p.c_i == 2 and p.c_c == 50
    np.testing.assert_array_equal(p.c_p, [10.0] * 4)
    np.testing.assert_allclose(p.onset, [0.1, 0.1, 0.05])
    np.testing.assert_allclose(p.p_fail[1:], [0.2, 0.3, 0.4])
    assert p.p_hh == 0.75
    assert not p.transition.flags.writeable


def test_toml_round_trip(tmp_path):
    import tomli_w

    p = CBMProblem.paper().replace(c_i=1.25, c_c=80.0)
    f = tmp_path / "case.toml"
    f.write_text(tomli_w.dumps(p.to_dict()))
    q = CBMProblem.from_toml(f)
    np.testing.assert_array_equal(q.transition, p.transition)
    assert (q.c_i, q.c_c, q.name) == (1.25, 80.0, "case")
    np.testing.assert_array_equal(q.c_p, [10.0] * 4)


def test_missing_entries_default_to_the_paper(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[costs]\ninspection = 3\n")
    q = CBMProblem.from_toml(f)
    assert q.c_i == 3.0
    np.testing.assert_array_equal(q.c_p, [10.0] * 4)
    np.testing.assert_array_equal(q.transition, PAPER_P)


def _with(i, j, value, fix=None):
    P = PAPER_P.copy()
    P[i, j] = value
    if fix is not None:
        P[i, fix] -= value - PAPER_P[i, j]
    return P


@pytest.mark.parametrize(
    "P,field",
    [
        (_with(0, 0, 0.7), "model.transition[H]"),  # row sums to 0.95
        (_with(1, 1, 1.2, fix=4), "model.transition[O]"),  # negative entry
        (_with(4, 4, 0.5, fix=None), "model.transition[F]"),  # F row not stochastic
        (_with(4, 4, 0.5, fix=0), "model.transition[F][F]"),  # F not absorbing
        (_with(3, 4, 0.0, fix=3), "model.transition[B]"),  # B never fails: no path to failure
        (np.vstack([np.eye(5)[0], PAPER_P[1:]]), "model.transition[H][H]"),  # never degrades
        (np.ones((4, 5)) / 5, "model.transition"),  # wrong shape
        (np.full((5, 5), np.nan), "model.transition"),
    ],
)
def test_bad_transition(P, field):
    with pytest.raises(InputError) as err:
        CBMProblem(P)
    assert str(err.value).startswith(field)
    assert "\n" not in str(err.value)


def test_f_must_be_absorbing():
    P = PAPER_P.copy()
    P[4] = [0.0, 0.0, 0.0, 0.0, 1.0]
    CBMProblem(P)  # fine
    P[4] = [0.5, 0.0, 0.0, 0.0, 0.5]
    with pytest.raises(InputError, match=r"\[F\]"):
        CBMProblem(P)


@pytest.mark.parametrize(
    "costs,field",
    [({"c_i": -1.0}, "costs.inspection"), ({"c_p": -0.5}, "costs.preventive"), ({"c_c": -2.0}, "costs.corrective"),
     ({"c_c": 0.0}, "costs.corrective"), ({"c_p": float("inf")}, "costs.preventive"),
     ({"c_i": "2"}, "costs.inspection")],
)
def test_bad_costs(costs, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        CBMProblem(PAPER_P, **costs)


def test_bad_config_tables(tmp_path):
    cases = {
        "[model]\nfoo = 1\n": "model.foo",
        "[costs]\nrepair = 1\n": "costs.repair",
        "[costs]\ninspection = -2\n": "costs.inspection",
        "[model]\ntransition = [[1, 2], [3]]\n": "model.transition",
        "[model\n": "config",
    }
    for text, field in cases.items():
        f = tmp_path / "bad.toml"
        f.write_text(text)
        with pytest.raises(InputError) as err:
            CBMProblem.from_toml(f)
        assert err.value.field == field
    with pytest.raises(InputError, match="file not found"):
        CBMProblem.from_toml(tmp_path / "missing.toml")


@settings(max_examples=60, deadline=None)
@given(
    onset=st.lists(st.floats(0.0, 0.3), min_size=3, max_size=3),
    fail=st.lists(st.floats(0.01, 1.0), min_size=3, max_size=3),
)
def test_every_eq14_matrix_is_accepted(onset, fail):
    h = sum(onset)
    if h <= 0 or 1 / h + sum(o / h / q for o, q in zip(onset, fail, strict=True)) > 0.99 * MAX_EXPECTED_CYCLE:
        return  # over (or at, up to rounding) the expected-life limit, tested on its own
    P = np.zeros((5, 5))
    P[0, 1:4] = onset
    P[0, 0] = 1.0 - sum(onset)
    for f, q in zip(FAULTS, fail, strict=True):
        P[f, f], P[f, State.F] = 1.0 - q, q
    P[4, 4] = 1.0
    prob = CBMProblem(P)
    np.testing.assert_allclose(prob.transition.sum(axis=1), 1.0)


def test_from_rates_builds_the_paper_matrix():
    paper = CBMProblem.paper()
    built = CBMProblem.from_rates([0.1, 0.1, 0.05], [0.2, 0.3, 0.4])
    np.testing.assert_allclose(built.transition, paper.transition, atol=1e-15)
    with pytest.raises(InputError, match="model.rates"):
        CBMProblem.from_rates([0.1, 0.1], [0.2, 0.3, 0.4])
    with pytest.raises(InputError, match=r"model.transition\[H\]"):
        CBMProblem.from_rates([0.6, 0.6, 0.1], [0.2, 0.3, 0.4])


def test_the_general_rules_allow_what_eq_14_forbade():
    """Sudden failure from new, sequential wear and a return to new are all allowed now."""
    P = PAPER_P.copy()
    P[0] = [0.70, 0.10, 0.10, 0.05, 0.05]  # H -> F
    P[1] = [0.05, 0.70, 0.05, 0.0, 0.20]   # O -> H, O -> I
    prob = CBMProblem(P)
    assert prob.states == ("H", "O", "I", "B", "F") and prob.n_alive == 4
    np.testing.assert_allclose(prob.p_fail, [0.05, 0.2, 0.3, 0.4])


PUMP = [[0.92, 0.08, 0.0, 0.0], [0.0, 0.85, 0.12, 0.03], [0.0, 0.0, 0.75, 0.25], [0.0, 0.0, 0.0, 1.0]]


def test_canonical_order_puts_new_first_and_failed_last():
    order = [3, 1, 0, 2]  # failed, worn, new, severe
    names = ("new", "worn", "severe", "failed")
    P = np.array(PUMP)[np.ix_(order, order)]
    prob = CBMProblem(P, states=tuple(names[i] for i in order), new="new", failed=("failed",),
                      c_p={"new": 15, "worn": 15, "severe": 25}, operating=[0.0, 0.0, 1.0])  # worn, new, severe
    assert prob.states == names and prob.alive == names[:3] and prob.degraded == ("worn", "severe")
    np.testing.assert_array_equal(prob.transition, PUMP)
    np.testing.assert_array_equal(prob.c_p, [15, 15, 25])
    np.testing.assert_array_equal(prob.operating, [0, 0, 1.0])  # the list followed the given order
    np.testing.assert_allclose(prob.Pa, [[0.92, 0.08, 0, 0], [0, 0.85, 0.12, 0.03], [0, 0, 0.75, 0.25]])
    # expected life from new, by hand: 1/0.08 + (1 + 0.12 * 4) / 0.15
    assert prob.mean_life == pytest.approx(1 / 0.08 + (1 + 0.12 / 0.25) / 0.15)


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"states": ("a", "b")}, "model.transition"),                            # 4x4 matrix, 2 names
        ({"states": ("new", "worn", "severe", "new")}, "model.states"),          # duplicate
        ({"failed": ("worn",)}, "model.transition[worn][worn]"),                 # failed but not absorbing
        ({"failed": ("broken",)}, "model.failed"),                               # unknown
        ({"new": "failed", "failed": ("failed",)}, "model.new"),                 # new is failed
        ({"c_p": {"new": 1, "worn": 2}}, "costs.preventive.severe"),             # missing state
        ({"c_p": {"new": 1, "worn": 2, "severe": 3, "gone": 1}}, "costs.preventive.gone"),
        ({"detection": {"worn": 1.5}}, "inspection.detection.worn"),            # outside [0, 1]
        ({"detection": -0.1}, "inspection.detection"),
        ({"operating": [1, 2]}, "costs.operating"),                              # wrong length
        ({"discount": 1.0}, "objective.discount"),                               # outside (0, 1)
        ({"discount": 0.0}, "objective.discount"),
    ],
)
def test_general_problems_name_the_bad_field(kw, field):
    base = {"states": ("new", "worn", "severe", "failed")}
    base.update(kw)
    with pytest.raises(InputError) as err:
        CBMProblem(np.array(PUMP), **base)
    assert str(err.value).startswith(field + ":"), str(err.value)
    assert "\n" not in str(err.value)


def test_no_path_to_failure_and_an_absorbing_new_state_are_refused():
    with pytest.raises(InputError, match=r"model.transition\[stuck\]: this state has no path"):
        CBMProblem([[0.9, 0.05, 0.05], [0, 1.0, 0], [0, 0, 1.0]], states=("new", "stuck", "failed"),
                   failed=("failed",))
    with pytest.raises(InputError, match=r"model.transition\[new\]\[new\]: must be < 1"):
        CBMProblem([[1.0, 0.0], [0.0, 1.0]], states=("new", "failed"), failed=("failed",))


def test_a_general_config_round_trips(tmp_path):
    import tomli_w

    prob = CBMProblem(np.array(PUMP), c_i=2, c_p={"new": 15, "worn": 15, "severe": 25}, c_c=120,
                      states=("new", "worn", "severe", "failed"), operating={"severe": 2.0},
                      detection={"new": 0.02, "worn": 0.8, "severe": 0.95}, discount=0.97, name="pump")
    f = tmp_path / "pump.toml"
    f.write_text(tomli_w.dumps(prob.to_dict()))
    back = CBMProblem.from_toml(f)
    assert back.to_dict() == prob.to_dict() and back.objective == "discounted"
    np.testing.assert_array_equal(back.detection, [0.02, 0.8, 0.95])


@pytest.mark.parametrize(
    "text,field",
    [
        ('[objective]\nkind = "npv"\n', "objective.kind"),
        ('[objective]\nkind = "discounted"\n', "objective.discount"),
        ('[objective]\nkind = "discounted"\ndiscount = 1.2\n', "objective.discount"),
        ("[inspection]\nfalse_alarm = 2\n", "inspection.false_alarm"),
        ("[inspection]\nrecall = 0.9\n", "inspection.recall"),
        ('[model]\nstates = ["a", "b"]\n', "model.transition"),
        ("[costs]\noperating = {Z = 1.0}\n", "costs.operating.Z"),
    ],
)
def test_bad_general_config_names_the_field(tmp_path, text, field):
    f = tmp_path / "c.toml"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        CBMProblem.from_toml(f)
    assert str(err.value).startswith(field + ":"), str(err.value)
