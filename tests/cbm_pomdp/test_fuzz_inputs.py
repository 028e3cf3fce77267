"""Fuzz the decision layer's readers: every input ends in a valid object or an InputError.

Never another exception (a traceback at the command line), and never a long run. Hypothesis draws
configs (as parsed TOML tables, and as raw TOML text) and posterior-bank CSV files.
"""

from __future__ import annotations

import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank
from cbm_pomdp.observe.source import ObservationSource

FUZZ = settings(max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6), st.floats(allow_nan=True),
                    st.text(string.printable, max_size=8))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=6) | st.dictionaries(
    st.text(string.ascii_lowercase, max_size=12), inner, max_size=4), max_leaves=40)
probability = st.floats(0, 1)
row5 = st.lists(st.one_of(probability, scalars), min_size=4, max_size=6)


def _problem_or_input_error(build):
    try:
        prob = build()
    except InputError:
        return None
    assert isinstance(prob, CBMProblem)
    P = prob.transition
    assert np.allclose(P.sum(axis=1), 1.0) and np.all(np.isfinite(prob.c_i + prob.c_p + prob.c_c))
    return prob


@pytest.mark.slow
@FUZZ
@given(data=st.dictionaries(st.sampled_from(["model", "costs", "cost", "bearing"]), values, max_size=3))
def test_config_tables(data):
    _problem_or_input_error(lambda: CBMProblem.from_dict(data))


@FUZZ
@given(rows=st.lists(row5, min_size=0, max_size=6),
       costs=st.dictionaries(st.sampled_from(["inspection", "preventive", "corrective", "other"]), scalars))
def test_config_near_valid(rows, costs):
    _problem_or_input_error(lambda: CBMProblem.from_dict({"model": {"transition": rows}, "costs": costs}))


@FUZZ
@given(text=st.text(string.printable, max_size=300))
def test_config_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    path.write_text(text)
    _problem_or_input_error(lambda: CBMProblem.from_toml(path))


cells = st.one_of(st.sampled_from(["H", "O", "I", "B", "F", "x", ""]), st.floats(-1, 2).map(str),
                  st.sampled_from(["0.25", "1", "0", "nan", "1e400", "-0"]), st.integers(-2, 5).map(str))
columns = st.lists(st.sampled_from(["state", "p_H", "p_O", "p_I", "p_B", "defect_id", "extra", "p_X"]),
                   min_size=1, max_size=8)


@pytest.mark.slow
@FUZZ
@given(cols=columns, body=st.lists(st.lists(cells, min_size=1, max_size=8), max_size=12))
def test_bank_csv(tmp_path_factory, cols, body):
    path = tmp_path_factory.mktemp("bank") / "b.csv"
    lines = [",".join(cols)] + [",".join(r) for r in body]
    path.write_text("\n".join(lines) + "\n")
    try:
        bank = PosteriorBank.read(path)
    except InputError:
        return
    assert np.allclose(bank.probs.sum(axis=1), 1.0) and set(np.unique(bank.states)) == {0, 1, 2, 3}


@pytest.mark.parametrize("text", ["state,p_H,p_O,p_I,p_B\n" + "H,1,0,0,0\n" * 2, "\x00\x01", "a,b\n1"])
def test_bank_csv_edge_cases(tmp_path, text):
    """Unreadable files fail when read; a bank of healthy rows only reads, and the paper's problem
    (which reaches O, I and B) refuses it when it binds the bank."""
    path = tmp_path / "b.csv"
    path.write_text(text)
    with pytest.raises(InputError):
        ObservationSource.from_config(CBMProblem.paper(), None, bank=PosteriorBank.read(path))


_POMDP_WORDS = ["discount:", "values:", "reward", "cost", "states:", "actions:", "observations:", "start:",
                "start", "include:", "exclude:", "T:", "O:", "R:", "uniform", "identity", "reset", ":", "*",
                "0", "1", "2", "0.5", "1.0", "-1", "1e9", "100000000", "nan", "a", "s", "#", "\n"]
pomdp_text = st.lists(st.sampled_from(_POMDP_WORDS), max_size=60).map(" ".join)
_VALID_HEAD = "discount: 0.95\nvalues: reward\nstates: 2\nactions: 2\nobservations: 2\n"


@pytest.mark.slow
@FUZZ
@given(text=st.one_of(pomdp_text, pomdp_text.map(lambda t: _VALID_HEAD + t), st.text(string.printable, max_size=200)))
def test_pomdp_text(text):
    from cbm_pomdp.finite.model import FinitePOMDP
    from cbm_pomdp.finite.pomdp_io import parse_pomdp

    try:
        model = parse_pomdp(text)
    except InputError:
        return
    assert isinstance(model, FinitePOMDP)
    assert np.allclose(model.T.sum(axis=2), 1.0, atol=1e-5) and np.isclose(model.start.sum(), 1.0)
