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


def test_the_time_limit_is_the_commands_the_solver_gets_what_start_up_left(tmp_path, monkeypatch):
    """--time-limit 3 after 1.5 s of start-up: the solver is given 3 - 1.5 - 0.3 (the reserve, a tenth) s, and
    the message names the command's limit and the solver's share."""
    import time

    import cbm_pomdp
    from analysis.cli.commands import solve as solve_cmd

    given, real = {}, cbm_pomdp.solve

    def spy(model, method, **kw):
        given.update(kw)
        return real(model, method, **kw)

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cbm_pomdp, "solve", spy)
    monkeypatch.setattr(solve_cmd, "command_started", lambda now: now - 1.5)
    t = time.perf_counter()
    res = runner.invoke(app, ["solve", "--solver", "pbvi", "--rel-gap", "0", "--time-limit", "3", "--format",
                              "json"])
    elapsed = time.perf_counter() - t
    assert res.exit_code == 1, res.output  # not converged at a gap of 0
    d = json.loads(res.stdout)
    assert 1.2 - elapsed <= given["time_limit"] <= 1.2
    assert d["status"] == "time_limit" and d["message"].startswith("time limit 3 s reached (the solver had 1.")
    # start-up longer than the limit: the solver still runs (at least one round), with the least budget
    monkeypatch.setattr(solve_cmd, "command_started", lambda now: now - 10.0)
    res = runner.invoke(app, ["solve", "--solver", "pbvi", "--rel-gap", "0", "--time-limit", "3"])
    assert res.exit_code == 1 and given["time_limit"] == solve_cmd.MIN_SOLVER_S, res.output


def test_a_console_script_counts_from_its_process_start():
    import subprocess
    import sys

    code = ("import time; time.sleep(0.5); from analysis.cli.options import _process_start; "
            "print(time.perf_counter() - _process_start())")
    age = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    assert 0.5 <= age < 10
