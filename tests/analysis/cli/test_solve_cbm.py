"""`cbm solve --solver pbvi|hsvi|sarsop` on the CBM problem and `cbm evaluate --policy pomdp:file=...`."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.policies.belief_policy import DEFAULT_POLICY_PATH, POMDPPolicy

runner = CliRunner()


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    out = tmp_path_factory.mktemp("solve") / "policy.json"
    res = runner.invoke(app, ["solve", "--solver", "pbvi", "--format", "json", "--out", str(out)])
    return res, out


@pytest.mark.slow
def test_solve_prints_bounds_and_saves_the_policy(solved):
    res, out = solved
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["status"] == "converged"
    assert 2.5 <= d["lower_bound"] <= d["cost_rate"] <= d["upper_bound"] <= 4.5
    assert d["upper_bound"] - d["lower_bound"] <= 1e-3 * d["upper_bound"]
    pol = POMDPPolicy.load(out)
    assert pol.upper == pytest.approx(d["upper_bound"])


def test_solve_saves_to_the_default_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["solve", "--solver", "pbvi", "--rel-gap", "0.01"])
    assert res.exit_code == 0, res.output
    assert "cost_rate" in res.stdout and "lower_bound" in res.stdout
    assert (tmp_path / DEFAULT_POLICY_PATH).is_file()


def test_evaluate_the_saved_policy_by_monte_carlo(solved):
    _, out = solved
    for mode in ("--iid", "--persistent"):
        res = runner.invoke(app, ["evaluate", "--policy", f"pomdp:file={out}", "--method", "mc", "--cycles", "20000",
                                  mode, "--format", "json"])
        assert res.exit_code == 0, res.output
        row = json.loads(res.stdout)[0]
        assert row["policy"] == "POMDP" and 2.5 < row["cost_rate"] < 4.5


def test_evaluating_a_policy_under_another_problem_says_so(solved, tmp_path):
    _, out = solved
    cfg = tmp_path / "dear_pm.toml"
    cfg.write_text("[costs]\npreventive = 20.0\n")
    args = ["evaluate", "--policy", f"pomdp:file={out}", "--method", "mc", "--cycles", "2000", "--format", "json"]
    res = runner.invoke(app, [*args, "--config", str(cfg)])
    assert res.exit_code == 0 and "solved for another problem" in res.stderr
    assert "solved for another problem" not in runner.invoke(app, args).stderr


def test_bad_input_exits_2_without_output(tmp_path):
    out = tmp_path / "p.json"
    res = runner.invoke(app, ["solve", "--solver", "pbvi", "--persistent", "--out", str(out)])
    assert res.exit_code == 2 and "--persistent" in res.output and not out.exists()
    res = runner.invoke(app, ["evaluate", "--policy", f"pomdp:file={tmp_path / 'missing.json'}", "--method", "mc"])
    assert res.exit_code == 2 and "not found" in res.output
    res = runner.invoke(app, ["evaluate", "--policy", "pomdp:file=x,gap=1", "--method", "mc"])
    assert res.exit_code == 2


def test_evaluate_solves_on_the_fly_without_a_file():
    res = runner.invoke(app, ["evaluate", "--policy", "pomdp:gap=0.01", "--method", "mc", "--cycles", "5000",
                              "--format", "json"])
    assert res.exit_code == 0, res.output
    assert 2.5 < json.loads(res.stdout)[0]["cost_rate"] < 4.5


@pytest.mark.parametrize("solver", ["hsvi", "sarsop"])
def test_cli_solves_the_default_config_and_saves_the_policy(solver, tmp_path):
    out = tmp_path / "policy.json"
    res = runner.invoke(app, ["solve", "--solver", solver, "--format", "json", "--out", str(out)])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["status"] == "converged" and d["method"] == solver
    assert d["lower_bound"] <= d["cost_rate"] == d["upper_bound"]
    assert d["upper_bound"] - d["lower_bound"] <= 1e-3 * d["upper_bound"]
    assert POMDPPolicy.load(out).upper == pytest.approx(d["upper_bound"])
