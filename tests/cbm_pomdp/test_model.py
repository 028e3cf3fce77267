"""The problem model: the paper's case, TOML round trip, and every validation rule of eq. (14)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import FAULTS, CBMProblem, State

PAPER_P = CBMProblem.paper().transition


def test_paper_case():
    p = CBMProblem.paper()
    assert p.c_i == 2 and p.c_p == 10 and p.c_c == 50
    np.testing.assert_allclose(p.onset, [0.1, 0.1, 0.05])
    np.testing.assert_allclose(p.fail_prob, [0.2, 0.3, 0.4])
    assert p.p_hh == 0.75
    assert not p.transition.flags.writeable


def test_toml_round_trip(tmp_path):
    import tomli_w

    p = CBMProblem.paper().replace(c_i=1.25, c_c=80.0)
    f = tmp_path / "case.toml"
    f.write_text(tomli_w.dumps(p.to_dict()))
    q = CBMProblem.from_toml(f)
    np.testing.assert_array_equal(q.transition, p.transition)
    assert (q.c_i, q.c_p, q.c_c, q.name) == (1.25, 10.0, 80.0, "case")


def test_missing_entries_default_to_the_paper(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[costs]\ninspection = 3\n")
    q = CBMProblem.from_toml(f)
    assert q.c_i == 3.0 and q.c_p == 10.0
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
        (_with(0, 4, 0.05, fix=0), "model.transition[H][F]"),  # H cannot fail directly
        (_with(1, 2, 0.1, fix=1), "model.transition[O][I]"),  # fault -> fault
        (_with(2, 0, 0.1, fix=2), "model.transition[I][H]"),  # fault -> H
        (_with(4, 4, 0.5, fix=None), "model.transition[F]"),  # F row not stochastic
        (_with(3, 4, 0.0, fix=3), "model.transition[B][F]"),  # B never fails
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
    if sum(onset) < 1e-6:
        return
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
