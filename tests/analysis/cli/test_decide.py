"""``cbm decide``: the decisions file equals the library's, bad rows exit 2 naming asset and step."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.fleet import decide_fleet

runner = CliRunner()


@pytest.fixture(scope="module")
def pump_policy(example_policy):
    return example_policy("pump")[0]


FLEET = "asset,step,label,inspection\nP1,1,ok,\nP1,2,alarm,clean\nP1,3,warning,\nP2,1,alarm,\nP3,1,ok,\nP3,2,ok,\n"


@pytest.mark.slow
def test_decisions_file_equals_library(pump_policy, tmp_path):
    fleet = tmp_path / "fleet.csv"
    fleet.write_text(FLEET)
    out = tmp_path / "decisions.csv"
    res = runner.invoke(app, ["decide", "--policy", str(pump_policy), "--fleet", str(fleet), "--out", str(out)])
    assert res.exit_code == 0, res.output
    got = pd.read_csv(out, dtype={"asset": str})
    want = decide_fleet(POMDPPolicy.load(pump_policy), pd.read_csv(fleet, dtype={"asset": str}))
    pd.testing.assert_frame_equal(got, want, check_dtype=False)
    assert list(got["asset"]) == ["P1", "P2", "P3"] and set(got["action"]) <= {"none", "replace", "inspect"}
    assert "3 assets" in res.stderr


def test_prints_without_out(pump_policy, tmp_path):
    fleet = tmp_path / "fleet.csv"
    fleet.write_text(FLEET)
    res = runner.invoke(app, ["decide", "--policy", str(pump_policy), "--fleet", str(fleet), "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].startswith("asset,steps,label,action,belief_new")


@pytest.mark.parametrize("bad,needle", [
    ("P1,5,ok,", "fleet asset P1 step 5, column step: step gap"),
    ("P2,2,alrm,", "fleet asset P2 step 2, column label: unknown label"),
    ("P3,2,ok,", "fleet asset P3 step 2, column step: duplicate step"),
    ("P3,3,ok,defect", "fleet asset P3 step 3, column inspection"),
])
def test_bad_row_exit_2_and_no_output(pump_policy, tmp_path, bad, needle):
    fleet = tmp_path / "fleet.csv"
    fleet.write_text(FLEET + bad + "\n")
    out = tmp_path / "decisions.csv"
    res = runner.invoke(app, ["decide", "--policy", str(pump_policy), "--fleet", str(fleet), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert needle in res.stderr and len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert not out.exists()


def test_missing_column_and_bad_out(pump_policy, tmp_path):
    fleet = tmp_path / "fleet.csv"
    fleet.write_text("asset,label\nA,ok\n")
    res = runner.invoke(app, ["decide", "--policy", str(pump_policy), "--fleet", str(fleet)])
    assert res.exit_code == 2 and "missing column 'step'" in res.stderr
    res = runner.invoke(app, ["decide", "--policy", str(pump_policy), "--fleet", str(fleet), "--out",
                              str(tmp_path / "d.txt")])
    assert res.exit_code == 2 and ".csv or .parquet" in res.stderr
