"""``cbm explain``: the printed rule and table, the JSON contract, the report files, bad input."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.reports.explain import explain_policy
from cbm_pomdp import solve
from cbm_pomdp.policies.belief_policy import POMDPPolicy

runner = CliRunner()
PUMP = "cbm_pomdp/data/examples/pump.toml"


@pytest.fixture(scope="module")
def policies(example_policy):
    return {name: example_policy(name)[0] for name in ("paper", "pump")}


def run(*args: str):
    return runner.invoke(app, ["explain", *args])


@pytest.mark.slow
def test_table_output_prints_rule_and_table(policies):
    res = run("--policy", str(policies["paper"]), "--depth", "2")
    assert res.exit_code == 0, res.output
    assert "plain rule: Replace when P(" in res.stdout
    assert "exact (both reachable-belief graphs close" in res.stdout
    assert "finite-state controller:" in res.stdout and "decision table" in res.stdout


def test_json_equals_library(policies):
    res = run("--policy", str(policies["paper"]), "--depth", "3", "--format", "json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    ex = explain_policy(POMDPPolicy.load(policies["paper"]), depth=3)
    assert d["rule"] == ex.rule.describe()
    assert d["distance"]["gap_upper"] == pytest.approx(ex.distance.gap_upper)
    assert len(d["table"]) == len(ex.table) > 0 and d["fsc_nodes"] == ex.fsc["node"].nunique()


@pytest.mark.slow
def test_report_files(policies, tmp_path):
    out = tmp_path / "explained"
    res = run("--policy", str(policies["pump"]), "--config", PUMP, "--depth", "4", "--budget", "3000",
              "--out", str(out))
    assert res.exit_code == 0, res.output
    html = (out / "report.html").read_text()
    assert "The optimal policy, explained" in html and "data:image/png;base64," in html
    assert "Monte Carlo check" in html  # the pump's beliefs do not close: certified interval and MC
    figs = sorted((out / "figures").glob("*.png"))
    assert figs
    for f in figs:
        img = mpimg.imread(f)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    for f in (out / "tables").glob("*.csv"):
        assert len(pd.read_csv(f)) > 0, f
    assert json.loads((out / "summary.json").read_text())["kind"] == "cbm-explain"
    # a second run may overwrite its own output
    assert run("--policy", str(policies["pump"]), "--depth", "2", "--budget", "500", "--out", str(out)).exit_code == 0


def test_bad_input_exits_2(policies, tmp_path):
    res = run("--policy", str(tmp_path / "missing.json"))
    assert res.exit_code == 2 and "policy file not found" in res.output and "Traceback" not in res.output
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    res = run("--policy", str(policies["paper"]), "--out", str(other))
    assert res.exit_code == 2 and "not a previous cbm explain output" in res.output
    assert sorted(p.name for p in other.iterdir()) == ["keep.txt"]
    res = run("--policy", str(policies["paper"]), "--config", PUMP)
    assert res.exit_code == 2 and "not the policy's" in res.output


def _two_state_policy():
    import numpy as np

    from cbm_pomdp.model import CBMProblem
    from cbm_pomdp.observe.belief import MaintenancePOMDP
    from cbm_pomdp.observe.observation import ObservationModel

    prob = CBMProblem(np.array([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 1.0]]), c_i=1.0, c_p=10.0, c_c=60.0,
                      states=("new", "worn", "failed"), new="new", failed=("failed",), name="two")
    pomdp = MaintenancePOMDP(prob, ObservationModel.confusion(np.array([[0.8, 0.2], [0.3, 0.7]]), ("ok", "alarm")))
    return solve(pomdp, "pbvi", rel_gap=1e-3, time_limit=30.0).policy


@pytest.mark.slow
@pytest.mark.parametrize("which", ["two", "paper"])
def test_sections_for_two_and_four_states(policies, tmp_path, which):
    """The belief line (2 states) and the principal-direction plane (4 states) decode; tables are not empty."""
    from analysis.reports.explain import explain_sections

    pol = _two_state_policy() if which == "two" else POMDPPolicy.load(policies["paper"])
    secs = explain_sections(pol, depth=4, figure_dir=tmp_path)
    assert secs[0].title == "The optimal policy, explained"
    figs = [p for s in secs for p in s.figures.values()]
    assert len(figs) == 1
    assert mpimg.imread(figs[0]).shape[0] > 100
    for s in secs:
        for frame in s.tables.values():
            assert len(frame) > 0
    assert any(s.title == "The policy as a finite-state controller" for s in secs)  # both close
