"""`cbm solve --solver lp-mdp|grid-lp|all` (CBM and --pomdp): JSON contract, bounds, exit codes."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp import CBMProblem, MaintenanceCase, solve

runner = CliRunner()


@pytest.fixture(scope="module")
def bank_file(tmp_path_factory):
    from cbm_pomdp.observe.bank import synthetic_bank

    p = tmp_path_factory.mktemp("bank") / "bank.csv"
    synthetic_bank(n_defects=5, rows_per_defect=10, n_healthy=80, seed=1).write(p)
    return p


def _json(res):
    assert res.exit_code == 0, res.stderr
    return json.loads(res.stdout)


def test_lp_mdp_json_is_the_information_bracket():
    d = _json(runner.invoke(app, ["solve", "--solver", "lp-mdp", "--format", "json"]))
    assert d["status"] == "optimal" and d["method"] == "lp-mdp"
    assert abs(d["value"] - 2.5) < 1e-6 and abs(d["lower_bound"] - 2.5) < 1e-6
    assert abs(d["upper_bound"] - 4.5) < 1e-6  # inspection-only optimum (TBI tau=1)
    assert d["rel_gap"] == pytest.approx((4.5 - 2.5) / 4.5, abs=1e-6)
    assert [m["method"] for m in d["methods"]] == ["lp-mdp", "inspection-only"]


def test_grid_lp_json_equals_the_library_call(bank_file):
    d = _json(runner.invoke(app, ["solve", "--solver", "grid-lp", "--bank", str(bank_file), "--resolution", "6",
                                  "--format", "json"]))
    from cbm_pomdp.observe.bank import PosteriorBank

    case = MaintenanceCase.from_problem(CBMProblem.paper(), PosteriorBank.read(bank_file))
    lib = solve(case, "grid-lp", resolution=6)
    assert d["lower_bound"] == pytest.approx(lib.lower, abs=1e-12)
    assert d["resolution"] == 6 and d["methods"][0]["resolution"] == 6
    assert d["upper_bound"] is None and d["rel_gap"] is None


def test_all_reports_a_certified_gap_from_two_methods(bank_file):
    d = _json(runner.invoke(app, ["solve", "--solver", "all", "--bank", str(bank_file), "--resolution", "6",
                                  "--rel-gap", "0.02", "--time-limit", "30", "--format", "json"]))
    assert d["method"] == "all"
    roles = {m["role"]: m for m in d["methods"]}
    assert roles["upper"]["method"] == "pbvi" and roles["lower"]["method"] == "grid-lp"
    assert roles["lower"]["resolution"] == 6 and roles["lower"]["seconds"] > 0 and roles["upper"]["seconds"] > 0
    # the tightest certified bounds of the two methods: the better lower bound, PBVI's policy cost
    assert d["lower_bound"] == max(roles["lower"]["lower_bound"], d["pbvi_lower_bound"])
    assert d["upper_bound"] == roles["upper"]["upper_bound"] == d["cost_rate"]
    assert d["lower_bound"] <= d["upper_bound"]
    assert d["rel_gap"] == pytest.approx((d["upper_bound"] - d["lower_bound"]) / d["upper_bound"])
    assert d["rel_gap"] < 0.05


def test_table_output_and_bad_input(tmp_path):
    res = runner.invoke(app, ["solve", "--solver", "lp-mdp"])
    assert res.exit_code == 0 and "lower_bound" in res.stdout
    res = runner.invoke(app, ["solve", "--solver", "grid-lp", "--resolution", "100000"])
    assert res.exit_code == 2 and "--resolution" in res.stderr and "GiB" in res.stderr
    assert "Traceback" not in res.stderr
    res = runner.invoke(app, ["solve", "--solver", "grid-lp", "--persistent"])
    assert res.exit_code == 2 and "--persistent" in res.stderr


def test_non_optimal_lp_status_exits_2(monkeypatch):
    import cbm_pomdp.solvers.grid_lp as gb

    monkeypatch.setattr(gb, "GRID_SOLVER_OPTS", {"max_iter": 1})
    res = runner.invoke(app, ["solve", "--solver", "grid-lp", "--resolution", "4", "--format", "json"])
    assert res.exit_code == 2 and "solver status" in res.stderr
    d = json.loads(res.stdout)  # the status is reported, and nothing is read as a bound
    assert d["status"] == "inaccurate" and not d["success"]
    assert d["value"] is None and d["lower_bound"] is None and d["upper_bound"] is None


def test_pomdp_all_certified_gap_on_tiger(benchmarks_dir):
    d = _json(runner.invoke(app, ["solve", "--pomdp", str(benchmarks_dir / "tiger.95.POMDP"), "--solver", "all",
                                  "--format", "json"]))
    # REFERENCE_VALUES.md part A: V*(b0) = 19.37137 (LB = UB to 5 d.p.)
    assert d["lower_bound"] <= 19.37137 + 1e-4 and d["upper_bound"] >= 19.37137 - 1e-4
    assert d["upper_bound"] - d["lower_bound"] < 1e-3
    assert {m["method"] for m in d["methods"]} == {"pbvi", "grid-lp"}
    res = runner.invoke(app, ["solve", "--pomdp", str(benchmarks_dir / "tiger.95.POMDP"), "--solver", "grid-lp",
                              "--format", "json"])
    assert json.loads(res.stdout)["upper_bound"] == pytest.approx(d["upper_bound"], abs=1e-9)
