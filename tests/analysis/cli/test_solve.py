"""`cbm solve --pomdp`: JSON equals the library call, .alpha output, exit codes 0/1/2, no partial files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp import solve
from cbm_pomdp.finite.pomdp_io import parse_pomdp, read_alpha

runner = CliRunner()

TIGER = """discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: tiger-left tiger-right
start: uniform
T: listen identity
T: open-left uniform
T: open-right uniform
O: listen
0.85 0.15
0.15 0.85
O: open-left uniform
O: open-right uniform
R: listen : * : * : * -1
R: open-left : tiger-left : * : * -100
R: open-left : tiger-right : * : * 10
R: open-right : tiger-left : * : * 10
R: open-right : tiger-right : * : * -100
"""


@pytest.fixture()
def tiger_file(tmp_path):
    p = tmp_path / "tiger.pomdp"
    p.write_text(TIGER)
    return p


def test_json_matches_library_and_writes_alpha(tiger_file, tmp_path):
    out = tmp_path / "tiger.alpha"
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--solver", "pbvi", "--abs-gap", "1e-3", "--out",
                              str(out), "--format", "json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert {"value", "lower_bound", "upper_bound", "iterations", "seconds", "n_alpha", "n_beliefs",
            "status"} <= set(d)
    lib = solve(parse_pomdp(TIGER), "pbvi", abs_gap=1e-3).to_dict()
    for k in ("value", "lower_bound", "upper_bound", "iterations", "n_alpha", "n_beliefs", "status"):
        assert d[k] == lib[k], k
    assert d["status"] == "converged" and d["upper_bound"] - d["lower_bound"] <= 1e-3
    alphas, actions = read_alpha(out, n_states=2)
    assert alphas.shape == (d["n_alpha"], 2) and set(actions) <= {0, 1, 2}
    assert max(alphas @ [0.5, 0.5]) == pytest.approx(d["value"])


def test_default_method_is_auto(tiger_file):
    """Without --solver the file goes to auto (heuristic search first) and is certified at the absolute gap."""
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--abs-gap", "1e-3", "--format", "json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["method"].startswith("hsvi") and d["status"] == "converged"
    assert d["lower_bound"] <= 19.37137 + 1e-5 <= d["upper_bound"] + 2e-5 and d["abs_gap"] <= 1e-3


def test_table_output(tiger_file):
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file)])
    assert res.exit_code == 0, res.output
    assert "lower_bound" in res.stdout and "converged" in res.stdout


def test_malformed_file_exit_2_with_line_and_column(tmp_path):
    bad = tmp_path / "bad.pomdp"
    bad.write_text(TIGER.replace("0.85 0.15", "0.85 x"))
    out = tmp_path / "p.alpha"
    res = runner.invoke(app, ["solve", "--pomdp", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert res.stderr.strip() == "error: bad.pomdp:11:6: expected a probability, got 'x'"
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_time_limit_exit_1_keeps_bounds(tiger_file):
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--abs-gap", "0", "--time-limit", "0.2",
                              "--format", "json"])
    assert res.exit_code == 1
    d = json.loads(res.stdout)
    assert d["status"] == "time_limit" and d["success"] is False
    assert d["lower_bound"] <= 19.37137 + 1e-5 and d["upper_bound"] >= 19.37137 - 1e-5  # V*(b0), 5 d.p.


def test_bad_arguments_exit_2(tiger_file, tmp_path):
    res = runner.invoke(app, ["solve", "--pomdp", str(tmp_path / "missing.pomdp")])
    assert res.exit_code == 2 and "missing.pomdp" in res.stderr
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--out", str(tmp_path / "no" / "p.alpha")])
    assert res.exit_code == 2 and "--out" in res.stderr


def test_lp_mdp_on_a_file_is_the_fully_observed_bound(tiger_file):
    """The MDP value at b0 lies above every bound PBVI certifies on the reward (QMDP >= FIB >= V*)."""
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--solver", "lp-mdp", "--format", "json"])
    assert res.exit_code == 0, res.output
    mdp = json.loads(res.stdout)
    pb = json.loads(runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--format", "json"]).stdout)
    assert mdp["method"] == "lp-mdp" and mdp["lower_bound"] is None
    assert mdp["upper_bound"] >= pb["upper_bound"] - 1e-6 >= pb["lower_bound"] - 1e-6


@pytest.mark.parametrize("args,needle", [
    (["--solver", "lp-mdp", "--resolution", "5"], "--resolution"),
    (["--solver", "pbvi", "--resolution", "5"], "--resolution"),
    (["--solver", "grid-lp", "--out", "g.json"], "--out"),
    (["--solver", "lp-mdp", "--discount", "0.9"], "--discount"),
    (["--pomdp", "TIGER", "--persistent"], "--persistent"),
])
def test_options_the_path_would_ignore_are_refused(args, needle, tiger_file, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    res = runner.invoke(app, ["solve", *[str(tiger_file) if a == "TIGER" else a for a in args]])
    assert res.exit_code == 2 and res.stderr.startswith(f"error: {needle}") and len(res.stderr.splitlines()) == 1
    assert res.stdout == "" and list(work.iterdir()) == []  # nothing solved, nothing written


def test_gap_flags_name_their_kind(tiger_file):
    """--abs-gap belongs to a file (absolute at b0), --rel-gap to the CBM problem; mixing is refused."""
    res = runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--rel-gap", "0.01"])
    assert res.exit_code == 2 and "--rel-gap" in res.stderr
    res = runner.invoke(app, ["solve", "--abs-gap", "0.01"])
    assert res.exit_code == 2 and "--abs-gap" in res.stderr
    res = runner.invoke(app, ["solve", "--gap", "0.01", "--rel-gap", "0.01"])
    assert res.exit_code == 2 and "--gap" in res.stderr
    d = json.loads(runner.invoke(app, ["solve", "--pomdp", str(tiger_file), "--abs-gap", "0.5", "--format",
                                       "json"]).stdout)
    assert d["abs_gap_target"] == 0.5 and d["abs_gap"] <= 0.5 and d["status"] == "converged"


DATA = Path(__file__).resolve().parents[2] / "data" / "pomdp"


@pytest.mark.parametrize("solver", ["hsvi", "sarsop", "auto"])
def test_heuristic_search_solvers_bracket_the_reference(solver):
    """tiger.95's published V*(b0) = 19.37137 (REFERENCE_VALUES) lies in the certified bracket of each solver."""
    res = runner.invoke(app, ["solve", "--pomdp", str(DATA / "tiger.95.POMDP"), "--solver", solver, "--abs-gap",
                              "1e-3", "--format", "json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["status"] in ("converged", "optimal") and d["abs_gap"] <= 1e-3
    assert d["lower_bound"] <= 19.37137 <= d["upper_bound"]


def test_discount_one_files_say_why_and_take_a_horizon():
    from cbm_pomdp.finite.finite_horizon import finite_horizon_value
    from cbm_pomdp.finite.pomdp_io import read_pomdp

    path = DATA / "cheng.D3-1.POMDP"
    res = runner.invoke(app, ["solve", "--pomdp", str(path)])
    assert res.exit_code == 2 and "ill-posed" in res.stderr and "--horizon" in res.stderr
    res = runner.invoke(app, ["solve", "--pomdp", str(path), "--solver", "auto", "--horizon", "3", "--format",
                              "json"])
    assert res.exit_code == 0, res.output
    lib = finite_horizon_value(read_pomdp(path), 3)
    assert json.loads(res.stdout)["value"] == pytest.approx(lib.value)
    res = runner.invoke(app, ["solve", "--pomdp", str(path), "--horizon", "3"])     # auto is the default
    assert res.exit_code == 0 and json.loads(runner.invoke(app, ["solve", "--pomdp", str(path), "--horizon", "3",
                                                                 "--format", "json"]).stdout)["value"] == \
        pytest.approx(lib.value)
    res = runner.invoke(app, ["solve", "--pomdp", str(path), "--solver", "hsvi", "--horizon", "3"])
    assert res.exit_code == 2 and "--horizon" in res.stderr  # only with --solver auto


def test_a_small_file_is_solved_without_loading_the_heavy_libraries(tiger_file):
    """``cbm solve --pomdp`` on a small file starts in a fraction of a second: from the command line to
    the certified answer, neither numba, scipy, pandas nor torch is imported (a fresh interpreter)."""
    import subprocess
    import sys

    code = ("import sys\nfrom analysis.cli.app import main\n"
            f"sys.argv = ['cbm', 'solve', '--pomdp', {str(tiger_file)!r}, '--format', 'json']\n"
            "try:\n    main()\nexcept SystemExit as exc:\n    assert exc.code in (0, None), exc.code\n"
            "print(sorted(m for m in ('numba', 'scipy', 'pandas', 'torch') if m in sys.modules), file=sys.stderr)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["status"] == "converged"
    assert out.stderr.strip().splitlines()[-1] == "[]", out.stderr
