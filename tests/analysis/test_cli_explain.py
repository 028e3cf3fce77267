"""``cbm explain``: the printed rule and table, the JSON contract, the report files, bad input."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli import app
from analysis.explain_report import explain_policy
from cbm_pomdp.case import example
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.solvers.registry import solve

runner = CliRunner()
PUMP = "cbm_pomdp/data/examples/pump.toml"


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    d = tmp_path_factory.mktemp("pol")
    out = {}
    for name in ("paper", "pump"):
        path = d / f"{name}.json"
        solve(example(name).pomdp(), "pbvi", rel_gap=1e-3, time_limit=60.0).policy.save(path)
        out[name] = path
    return out


def run(*args: str):
    return runner.invoke(app, ["explain", *args])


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
