"""The ``[observation]`` section: bank, confusion matrix or none, label maps, and every bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp.case import EXAMPLES, example, example_text, load_case
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank
from cbm_pomdp.observe.source import ObservationSource

PUMP = example("pump").problem
MATRIX = [[0.90, 0.08, 0.02], [0.25, 0.60, 0.15], [0.05, 0.25, 0.70]]
LABELS = ["ok", "warning", "alarm"]
MAP = {"ok": "new", "warning": "worn", "alarm": "severe"}


def test_every_example_loads_and_its_text_is_the_shipped_file():
    for name in EXAMPLES:
        case = example(name)
        assert case.name == name and case.problem.n_alive == len(case.bank.state_names)
        assert "[model]" in example_text(name)
        assert case.pomdp.Z.shape[0] == case.problem.n_alive
    with pytest.raises(InputError, match="example: unknown example"):
        example("boiler")


def test_a_confusion_matrix_is_a_weighted_bank_of_one_hot_rows():
    src = ObservationSource.confusion(PUMP, MATRIX, LABELS, MAP)
    bank = src.bank
    # the bank's law per state is the matrix: weights of the one-hot rows
    np.testing.assert_allclose(bank.confusion(), MATRIX)
    assert bank.fault_labels.tolist() == [False, True, True]
    obs = src.observation_model()
    np.testing.assert_allclose(obs.Z, MATRIX)
    assert obs.encode(np.eye(3)).tolist() == [0, 1, 2]
    # the estimated model from the weighted bank (argmax, no smoothing) is the matrix again
    from cbm_pomdp.observe.observation import ObservationModel

    np.testing.assert_allclose(ObservationModel.from_bank(bank, kind="argmax", smoothing=0.0).Z, MATRIX)


def test_fewer_labels_than_states_and_no_observations():
    comp = example("competing")
    assert comp.bank.labels == ("ok", "alarm") and comp.problem.n_alive == 3
    assert comp.bank.fault_labels.tolist() == [False, True]
    none = ObservationSource.none(PUMP)
    assert none.bank.labels == ("none",) and not none.bank.fault_labels.any()
    assert none.observation_model().n_obs == 1


def test_the_paper_default_is_the_embedded_bank():
    case = load_case()
    assert case.problem.is_paper_layout and case.bank.labels == ("H", "O", "I", "B")
    np.testing.assert_array_equal(case.bank.probs, default_bank().probs)


def _pump_config(tmp_path, obs: dict) -> str:
    import tomli_w

    data = PUMP.to_dict()
    data["observation"] = obs
    path = tmp_path / "pump.toml"
    path.write_text(tomli_w.dumps(data))
    return str(path)


@pytest.mark.parametrize(
    "obs,field",
    [
        ({"kind": "confusion", "labels": LABELS, "map": MAP,
          "matrix": [[0.9, 0.08, 0.03], *MATRIX[1:]]}, "observation.matrix[new]"),   # row sums to 1.01
        ({"kind": "confusion", "labels": LABELS, "map": MAP, "matrix": MATRIX[:2]}, "observation.matrix"),
        ({"kind": "confusion", "labels": LABELS, "map": {**MAP, "alarm": "failed"}, "matrix": MATRIX},
         "observation.map.alarm"),                                                    # maps to no state
        ({"kind": "confusion", "labels": LABELS, "map": {"ok": "new", "siren": "worn"}, "matrix": MATRIX},
         "observation.map.siren"),                                                    # unknown label
        ({"kind": "confusion", "labels": LABELS, "map": MAP}, "observation.matrix"),  # missing
        ({"kind": "telepathy"}, "observation.kind"),
        ({"kind": "none", "labels": LABELS}, "observation.labels"),
        ({"kind": "bank", "bank": "missing.csv"}, "bank"),
        ({"kind": "bank", "encoder": "fuzzy"}, "observation.encoder"),
        ({"colour": "red"}, "observation.colour"),
    ],
)
def test_bad_observation_sections_name_the_field(tmp_path, obs, field):
    with pytest.raises(InputError) as err:
        load_case(_pump_config(tmp_path, obs))
    msg = str(err.value)
    assert msg.startswith(field + ":") and "\n" not in msg, msg


def test_a_bank_label_unknown_to_the_config_is_refused(tmp_path):
    path = tmp_path / "bank.csv"
    path.write_text("state,p_ok,p_alarm,p_smoke\nnew,0.8,0.1,0.1\nworn,0.2,0.7,0.1\nsevere,0.1,0.2,0.7\n")
    cfg = _pump_config(tmp_path, {"kind": "bank", "bank": "bank.csv", "labels": ["ok", "alarm"],
                                  "map": {"ok": "new", "alarm": "worn"}})
    with pytest.raises(InputError, match=r"observation.labels: the bank has label 'smoke', unknown to the config"):
        load_case(cfg)
    cfg = _pump_config(tmp_path, {"kind": "bank", "bank": "bank.csv",
                                  "map": {"ok": "new", "alarm": "worn", "smoke": "severe"}})
    case = load_case(cfg)  # relative to the config's folder
    assert case.bank.labels == ("ok", "alarm", "smoke") and case.bank.label_states.tolist() == [0, 1, 2]


def test_a_state_the_chain_cannot_reach_needs_no_rows(tmp_path):
    prob = CBMProblem([[0.9, 0.1, 0.0, 0.0], [0.0, 0.8, 0.0, 0.2], [0.0, 0.0, 0.5, 0.5], [0, 0, 0, 1.0]],
                      states=("new", "worn", "spare", "failed"))  # "spare" is unreachable from new
    path = tmp_path / "b.csv"
    path.write_text("state,p_new,p_worn\nnew,0.9,0.1\nworn,0.3,0.7\n")
    from cbm_pomdp.observe.bank import PosteriorBank

    bank = PosteriorBank.read(path).for_problem(prob)
    assert bank.state_names == ("new", "worn", "spare") and not np.any(bank.states == 2)
    prob2 = prob.replace(transition=[[0.9, 0.05, 0.05, 0.0], [0.0, 0.8, 0.0, 0.2], [0.0, 0.0, 0.5, 0.5],
                                     [0, 0, 0, 1.0]])
    with pytest.raises(InputError, match="bank.state: the chain can reach this state but the bank has no rows"):
        PosteriorBank.read(path).for_problem(prob2)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.floats(0, 1, allow_nan=False), min_size=3, max_size=3), min_size=3, max_size=3))
def test_any_confusion_matrix_is_accepted_iff_its_rows_are_distributions(rows):
    ok = all(abs(sum(r) - 1.0) <= 1e-6 for r in rows)
    try:
        src = ObservationSource.confusion(PUMP, rows, LABELS, MAP)
    except InputError as exc:
        assert not ok and str(exc).startswith("observation.matrix[") and "\n" not in str(exc)
    else:
        assert ok
        np.testing.assert_allclose(src.bank.confusion()[np.array(rows).sum(1) > 0], np.array(rows), atol=1e-6)


def test_confusion_rows_follow_the_users_order_of_states(tmp_path):
    """States listed worn, new, severe, failed: the matrix rows are read in that order, whatever the
    problem's canonical order (new first)."""
    text = (
        '[model]\nstates = ["worn", "new", "severe", "failed"]\nnew = "new"\n'
        "transition = [[0.85, 0.0, 0.12, 0.03], [0.08, 0.92, 0.0, 0.0], [0.0, 0.0, 0.75, 0.25], [0, 0, 0, 1.0]]\n"
        '[observation]\nkind = "confusion"\nlabels = ["ok", "warning", "alarm"]\n'
        'map = {ok = "new", warning = "worn", alarm = "severe"}\n'
        "matrix = [[0.25, 0.60, 0.15], [0.90, 0.08, 0.02], [0.05, 0.25, 0.70]]\n"
    )
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    case = load_case(cfg)
    assert case.problem.alive == ("new", "worn", "severe")
    np.testing.assert_allclose(case.source.matrix, MATRIX)
    np.testing.assert_allclose(case.problem.transition, example("pump").problem.transition)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_matrix_is_refused_by_the_one_check_of_every_observation_matrix(bad):
    """The policies' bank (evaluate, optimize) and the POMDP's model (solve, report) refuse it alike; a NaN
    row used to pass the sum check (NaN compares false) and give the policies a wrong bank."""
    from cbm_pomdp.observe.observation import ObservationModel, check_stochastic_rows

    rows = [MATRIX[0], [0.25, bad, 0.15], MATRIX[2]]
    with pytest.raises(InputError, match=r"^observation\.matrix: entries must be finite \(row worn\)"):
        ObservationSource.confusion(PUMP, rows, ["ok", "warning", "alarm"])
    with pytest.raises(InputError, match=r"^observation\.Z: entries must be finite \(row 1\)"):
        ObservationModel.confusion(np.array(rows), ("ok", "warning", "alarm"))
    np.testing.assert_array_equal(check_stochastic_rows(MATRIX), MATRIX)
