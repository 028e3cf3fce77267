"""``cbm optimize``: the CLI contract and its bad-input paths."""

from __future__ import annotations

import json

import pytest
import tomli_w
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import CBR2

runner = CliRunner()
KEYS = ["cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective"]


def run(*args: str):
    return runner.invoke(app, ["optimize", *args])


@pytest.mark.parametrize("kind,tau,rate", [("tbr", 4, 5.6653), ("tbi", 1, 4.5)])
def test_json_tau(kind, tau, rate):
    res = run("--policy", kind, "--format", "json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["params"] == {"tau": tau}
    assert d["policy"] == f"{kind.upper()}(tau={tau})"
    assert set(KEYS) <= set(d) and d["cost_rate"] == pytest.approx(rate, abs=1e-4)
    assert "tau_max" not in d["search"]  # the stopping rule, not the cap, ended the search


def test_json_says_when_tau_max_cut_the_search():
    d = json.loads(run("--policy", "tbr", "--tau-max", "2", "--format", "json").stdout)
    assert d["params"] == {"tau": 2} and "reached tau_max=2" in d["search"]


def test_json_eta_on_a_bank_file(tmp_path):
    bank = synthetic_bank(n_defects=3, rows_per_defect=5, n_healthy=20, seed=4)
    path = bank.write(tmp_path / "b.csv")
    res = run("--policy", "cbr2", "--bank", str(path), "--format", "json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert list(d["params"]) == ["eta"]
    eta = d["params"]["eta"]
    assert 0 < eta <= 1
    assert d["cost_rate"] == pytest.approx(evaluate_exact(CBMProblem.paper(), CBR2(eta), bank).cost_rate, rel=1e-12)


def test_table_and_curve():
    res = run("--policy", "tbr", "--curve")
    assert res.exit_code == 0, res.output
    assert "best tau = 4" in res.stdout and "TBR(tau=4)" in res.stdout
    csv = run("--policy", "tbi", "--curve", "--format", "csv")
    assert csv.stdout.splitlines()[0].startswith("tau,cost_rate")


def test_bad_input(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(tomli_w.dumps({"costs": {"corrective": -5.0}}))
    for args, needle in (
        (["--policy", "cbr0"], "--policy"),
        (["--policy", "tbr", "--config", str(cfg)], "costs.corrective"),
        (["--policy", "cbr1", "--bank", str(tmp_path / "none.parquet")], "--bank"),
        (["--policy", "tbr", "--tau-max", "0"], "--tau-max"),
    ):
        res = run(*args)
        assert res.exit_code == 2, res.output
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in res.output


def test_the_tau_search_asks_for_a_progress_bar(monkeypatch):
    from ._cli import spy_progress

    asked = spy_progress(monkeypatch)
    res = runner.invoke(app, ["optimize", "--policy", "tbi", "--format", "json"])
    assert res.exit_code == 0, res.output
    assert asked == [("optimising TBI tau", True)]
