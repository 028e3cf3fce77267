"""Fuzz the readers of the files users hand over: the fleet CSV of ``cbm decide``, a policy JSON, a maintenance log.

Every input ends in a valid result or one :class:`InputError` (one line), never another exception and
never a warning (warnings are errors here: a ``RuntimeWarning`` before an error line is what the user
saw). The config and ``.POMDP`` texts are fuzzed in ``test_fuzz_inputs.py``.
"""

from __future__ import annotations

import copy
import json
import string

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_pomdp import solve
from cbm_pomdp.case import example
from cbm_pomdp.observe.logs import LOG_COLUMNS, MaintenanceLog, read_logs
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.fleet import FLEET_COLUMNS, decide_fleet, read_fleet

pytestmark = pytest.mark.filterwarnings("error")

FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
PUMP = example("pump")


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    path = tmp_path_factory.mktemp("pol") / "pump.json"
    solve(PUMP.pomdp, "pbvi", rel_gap=1e-2, time_limit=30.0).policy.save(path)
    return POMDPPolicy.load(path), json.loads(path.read_text())


def _one_line(exc: InputError) -> None:
    assert "\n" not in str(exc) and str(exc).strip()


# ---------------------------------------------------------------------- the fleet CSV
fleet_names = st.sampled_from([*FLEET_COLUMNS, "p_ok", "p_warning", "p_alarm", "Inspection", "inspection ", "p_siren",
                               "label", "step"])
fleet_cells = st.one_of(st.sampled_from(["ok", "warning", "alarm", "clean", "defect", "none", "inspect", "replace",
                                         "", "nan", "1e300", "-1", "0", "1", "2", "3", "0.5", "A", "B", '"a,b"']),
                        st.integers(-3, 12).map(str), st.floats(-1, 2).map(str))


@st.composite
def near_valid(draw, header, row, cells, max_assets=3, max_steps=5):
    """A valid table (assets with consecutive steps from 1; ``row(asset, step)`` draws a row's cells),
    then up to three cells or header names replaced by fuzz (``cells``), or a header drawn at random."""
    assets = draw(st.lists(st.sampled_from(["A", "B", "C", "P-1"]), min_size=1, max_size=max_assets, unique=True))
    rows = [draw(row(a, k)) for a in assets for k in range(1, draw(st.integers(1, max_steps)) + 1)]
    head = list(header)
    for _ in range(draw(st.integers(0, 3))):
        if draw(st.booleans()) and rows:
            r = draw(st.integers(0, len(rows) - 1))
            rows[r][draw(st.integers(0, len(head) - 1))] = draw(cells)
        elif draw(st.integers(0, 3)) == 0:
            head[draw(st.integers(0, len(head) - 1))] = draw(st.sampled_from(["Inspection", "label", "p_siren", "x"]))
    return head, rows


def _fleet_row(asset, step):
    return st.tuples(st.just(asset), st.just(str(step)), st.sampled_from(["ok", "warning", "alarm"]),
                     st.sampled_from(["", "", "clean"])).map(list)


fleet_tables = st.one_of(
    near_valid(["asset", "step", "label", "inspection"], _fleet_row, fleet_cells),
    st.tuples(st.lists(fleet_names, min_size=1, max_size=7),
              st.lists(st.lists(fleet_cells, min_size=1, max_size=7), max_size=14)))


@FUZZ
@given(table=fleet_tables)
def test_fleet_csv(tmp_path_factory, policy, table):
    cols, body = table
    pol = policy[0]
    path = tmp_path_factory.mktemp("fleet") / "fleet.csv"
    path.write_text("\n".join([",".join(cols)] + [",".join(r) for r in body]) + "\n")
    try:
        out = decide_fleet(pol, read_fleet(path))
    except InputError as exc:
        _one_line(exc)
        return
    beliefs = out[[f"belief_{s}" for s in pol.problem.alive]].to_numpy()
    assert np.allclose(beliefs.sum(axis=1), 1.0) and (beliefs >= 0).all()
    assert set(out["action"]) <= {"none", "replace", "inspect"} and out["asset"].is_unique


@FUZZ
@given(data=st.binary(max_size=300))
def test_fleet_bytes(tmp_path_factory, policy, data):
    for suffix in (".csv", ".parquet"):
        path = tmp_path_factory.mktemp("fleet") / f"fleet{suffix}"
        path.write_bytes(data)
        try:
            decide_fleet(policy[0], read_fleet(path))
        except InputError as exc:
            _one_line(exc)


# ---------------------------------------------------------------------- the policy JSON
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10**6), st.floats(allow_nan=True, allow_infinity=True),
              st.text(string.printable, max_size=6)),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(string.ascii_lowercase, max_size=8), inner,
                                                                max_size=3), max_leaves=20)


def _paths(node, prefix=()):
    """Every path into a JSON document (keys and indices), the document's own included."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:3]):
            yield from _paths(v, (*prefix, i))


@FUZZ
@given(data=st.data())
def test_policy_json(tmp_path_factory, policy, data):
    doc = copy.deepcopy(policy[1])
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(list(_paths(doc))))
        value = data.draw(json_values)
        if not where:
            doc = value
            continue
        node = doc
        for k in where[:-1]:
            node = node[k]
        if data.draw(st.booleans()) and isinstance(node, dict):
            node.pop(where[-1], None)
        else:
            node[where[-1]] = value
    path = tmp_path_factory.mktemp("pol") / "p.json"
    path.write_text(json.dumps(doc))
    try:
        pol = POMDPPolicy.load(path)
    except InputError as exc:
        _one_line(exc)
        return
    # what loads meets the invariants: the rate is a cost inside its bounds, plans are non-negative
    assert pol.rate >= 0 and np.all(pol.cost >= 0) and np.all(pol.length >= 0)
    assert not (pol.lower > pol.upper) and np.isfinite(pol.A).all()
    assert pol.act(np.eye(pol.pomdp.m)[0]) in (0, 1, 2)


@FUZZ
@given(text=st.one_of(st.text(max_size=200), st.text("[]{}\":,0123456789.e-", max_size=400)))
def test_policy_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("pol") / "p.json"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        POMDPPolicy.load(path)
    _one_line(info.value)


# ---------------------------------------------------------------------- the maintenance log
log_names = st.sampled_from([*LOG_COLUMNS, "p_ok", "p_warning", "p_alarm", "p_x", "Step", "cycle ", "asset"])
log_cells = st.one_of(st.sampled_from(["ok", "warning", "alarm", "clean", "defect", "preventive", "corrective",
                                       "new", "worn", "severe", "failed", "", "nan", "1e300", "-1", "P-1", "P-2",
                                       "0.5", "0.25", '"x,y"']),
                      st.integers(-2, 8).map(str))


def _log_row(asset, step):
    return st.tuples(st.just(asset), st.just(str(step)), st.sampled_from(["ok", "warning", "alarm", ""]),
                     st.sampled_from(["", "", "clean"])).map(list)


log_tables = st.one_of(
    near_valid(["asset", "step", "label", "inspection"], _log_row, log_cells, max_steps=8),
    st.tuples(st.lists(log_names, min_size=1, max_size=7),
              st.lists(st.lists(log_cells, min_size=1, max_size=7), max_size=16)))


@FUZZ
@given(table=log_tables)
def test_log_csv(tmp_path_factory, table):
    cols, body = table
    path = tmp_path_factory.mktemp("log") / "log.csv"
    path.write_text("\n".join([",".join(cols)] + [",".join(r) for r in body]) + "\n")
    try:
        log = read_logs(path, PUMP.problem, PUMP.source.observation_model())
    except InputError as exc:
        _one_line(exc)
        return
    assert isinstance(log, MaintenanceLog) and log.n_assets >= 1 and log.n_steps >= 1


@FUZZ
@given(data=st.binary(max_size=300))
def test_log_bytes(tmp_path_factory, data):
    for suffix in (".csv", ".parquet"):
        path = tmp_path_factory.mktemp("log") / f"log{suffix}"
        path.write_bytes(data)
        try:
            read_logs(path, PUMP.problem, PUMP.source.observation_model())
        except InputError as exc:
            _one_line(exc)


def test_a_log_column_given_twice_or_misspelt_is_refused(tmp_path):
    path = tmp_path / "log.csv"
    for header, message in (("asset,step,label,label", "given twice"),
                            ("asset,step,Label", "nearest known column is 'label'")):
        path.write_text(f"{header}\nP-1,1,ok" + (",ok" if header.count("label") == 2 else "") + "\n")
        with pytest.raises(InputError, match=message):
            read_logs(path, PUMP.problem, PUMP.source.observation_model())
    pd.DataFrame({"asset": ["P-1"], "step": [1], "label": ["ok"]}).to_csv(path, index=False)
    assert read_logs(path, PUMP.problem, PUMP.source.observation_model()).n_steps == 1
