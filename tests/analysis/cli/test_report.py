"""``cbm report``: the pump example end to end, its files, and the refusals (exit 2, one line, no output).

One real run of the pump (2,000 Monte Carlo cycles, a 20 s solver limit; seconds) serves the file
checks; a second run reuses its policy.json (no solve) with ``--baseline tbr:tau=3`` on a copy of the
first output, which also checks that a previous ``cbm report`` output is replaced.
"""

from __future__ import annotations

import json
import re
import shutil

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.case import example_text
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.policies.belief_policy import POMDPPolicy
from cbm_pomdp.policies.heuristics import TBR

from ._cli import one_line_error as _one_line_error

runner = CliRunner()
FAST = ["--mc-cycles", "2000", "--time-limit", "20", "--no-progress"]
#: the later runs leave out the explanation (seconds each); the first run has it
NO_EXPLAIN = [*FAST, "--explain-depth", "0"]
TABLES = ("recommendation", "states", "labels", "policies", "bounds", "excess", "curves", "timings", "settings",
          "explain_decision_table", "explain_depths", "explain_rule")
FIGURES = ("policy_costs", "excess", "cost_vs_tau", "cost_vs_eta", "explain_belief_space")
#: the fast lane's run: no explanation and a 1 % gap (the full run, in the slow lane, has both)
QUICK = [*NO_EXPLAIN, "--rel-gap", "1e-2"]


@pytest.fixture(scope="module")
def pump_toml(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "pump.toml"
    p.write_text(example_text("pump"))
    return p


@pytest.fixture(scope="module")
def run(pump_toml, tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "pump-report"
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--out", str(out), "--format", "json", *FAST])
    assert res.exit_code == 0, res.output
    return {"out": out, "json": json.loads(res.stdout)}


@pytest.fixture(scope="module")
def quick(pump_toml, tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "pump-report"
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--out", str(out), "--format", "json", *QUICK])
    assert res.exit_code == 0, res.output
    return {"out": out, "json": json.loads(res.stdout)}


def test_help_documents_the_options():
    res = runner.invoke(app, ["report", "--help"])
    assert res.exit_code == 0
    for opt in ("--config", "--bank", "--baseline", "--horizon", "--policy-file", "--solver", "--time-limit",
                "--rel-gap", "--mc-cycles", "--seed", "--out", "--no-progress", "report.html", "policy.json"):
        assert opt in res.stdout, opt


@pytest.mark.slow
def test_every_file_is_written(run):
    out = run["out"]
    for name in ("report.html", "report.md", "summary.json", "policy.json"):
        assert (out / name).stat().st_size > 0, name
    for name in TABLES:
        csv = pd.read_csv(out / "tables" / f"{name}.csv")
        pq = pd.read_parquet(out / "tables" / f"{name}.parquet")
        assert len(csv) > 0 and len(pq) == len(csv), name
    for name in FIGURES:
        assert (out / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "summary.json").read_text()) == run["json"]
    assert run["json"]["kind"] == "cbm-pomdp policy report"


def test_html_is_self_contained_and_speaks_the_pump(quick):
    html = (quick["out"] / "report.html").read_text()
    md = (quick["out"] / "report.md").read_text()
    srcs = re.findall(r'src="([^"]*)"', html)
    assert len(srcs) == len(FIGURES) - 1 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r"<link\b|https?://", html)
    for text in (html, md):
        for name in ("worn", "severe", "ok", "warning", "alarm"):
            assert name in text, name
        assert "Table 3" not in text and "paper" not in text.lower()
    assert "Recommendation" in html and html.index("Recommendation") < html.index("Every policy")


def test_summary_recommendation_is_consistent(quick, pump_toml):
    s = quick["json"]
    rec, pols = s["recommendation"], s["policies"]
    base = pols[rec["baseline"]]
    assert base["baseline"] and base["kind"] in ("TBR", "TBI")
    chosen = pols[rec["policy"]]
    assert rec["saving_per_step"] == pytest.approx(base["cost_per_step"] - chosen["cost_per_step"], rel=1e-12)
    assert rec["saving_per_year"] == pytest.approx(rec["saving_per_step"] * 365.25 / 7, rel=1e-12)
    lo, hi = rec["saving_per_step_certified"]
    assert lo <= rec["saving_per_step"] <= hi
    assert s["pomdp"]["lower"] <= s["pomdp"]["upper"]
    for name, p in pols.items():
        if p["kind"] not in ("POMDP", "Oracle", "RTF"):
            assert s["pomdp"]["upper"] <= p["cost_per_step"] + 1e-12, name
    # the saved policy is the solved one and loads for `cbm evaluate -p pomdp:file=...`
    pol = POMDPPolicy.load(quick["out"] / "policy.json")
    assert pol.upper == pytest.approx(s["pomdp"]["upper"], rel=1e-15)
    assert list(pol.problem.alive) == ["new", "worn", "severe"]


@pytest.mark.slow
def test_baseline_spec_with_the_saved_policy_replaces_a_previous_report(run, pump_toml, tmp_path):
    prev = tmp_path / "again"
    shutil.copytree(run["out"], prev)
    saved = tmp_path / "policy.json"
    shutil.copyfile(run["out"] / "policy.json", saved)
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--baseline", "tbr:tau=3", "--policy-file",
                              str(saved), "--horizon", "10", "--out", str(prev), "--format", "json", *NO_EXPLAIN])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert json.loads((prev / "summary.json").read_text()) == s
    rec = s["recommendation"]
    assert rec["baseline"] == "TBR(tau=3)" and s["policies"]["TBR(tau=3)"]["baseline"]
    from cbm_pomdp.case import load_case

    case = load_case(pump_toml)
    base = evaluate_exact(case.problem, TBR(3), case.bank).cost_rate
    assert rec["baseline_cost_per_step"] == pytest.approx(base, rel=1e-12)
    assert rec["horizon_steps"] == 10
    assert rec["saving_horizon"] == pytest.approx(10 * rec["saving_per_step"], rel=1e-12)
    # --explain-depth 0 leaves the explanation out, and the replaced report keeps none of its files
    assert "The optimal policy, explained" in (run["out"] / "report.md").read_text()
    assert "The optimal policy, explained" not in (prev / "report.md").read_text()
    assert not list((prev / "tables").glob("explain_*")) and not list((prev / "figures").glob("explain_*"))
    assert s["pomdp"]["upper"] == run["json"]["pomdp"]["upper"]
    assert s["settings"]["solver"] == "policy file"


@pytest.mark.slow
def test_table_output_names_the_recommendation(run, pump_toml, tmp_path):
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--policy-file", str(run["out"] / "policy.json"),
                              "--out", str(tmp_path / "r"), *NO_EXPLAIN])
    assert res.exit_code == 0, res.output
    assert "recommended: " in res.stdout and "saving per year (52.18 steps)" in res.stdout


@pytest.mark.parametrize("spec, needle", [("tbr:tau=0", "tau"), ("nonsense", "unknown policy kind"),
                                          ("pomdp", "exact cost"), ("cbr1:eta=7", "eta"),
                                          ("oracle", "not a practice")])
def test_bad_baseline(spec, needle, pump_toml, tmp_path):
    out = tmp_path / "r"
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--baseline", spec, "--out", str(out), *NO_EXPLAIN])
    _one_line_error(res, "--baseline", needle)
    assert list(tmp_path.iterdir()) == []


def test_bad_config(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(example_text("pump").replace("[0.92, 0.08, 0.00, 0.00]", "[0.92, 0.18, 0.00, 0.00]"))
    out = tmp_path / "r"
    res = runner.invoke(app, ["report", "--config", str(bad), "--out", str(out), *NO_EXPLAIN])
    _one_line_error(res, "transition")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_discounted_config_is_refused(tmp_path):
    cfg = tmp_path / "disc.toml"
    cfg.write_text(example_text("pump") + '\n[objective]\nkind = "discounted"\ndiscount = 0.95\n')
    res = runner.invoke(app, ["report", "--config", str(cfg), "--out", str(tmp_path / "r"), *NO_EXPLAIN])
    _one_line_error(res, "objective.kind", "discounted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["disc.toml"]


def test_policy_file_of_another_problem(quick, tmp_path):
    cfg = tmp_path / "competing.toml"
    cfg.write_text(example_text("competing"))
    res = runner.invoke(app, ["report", "--config", str(cfg), "--policy-file", str(quick["out"] / "policy.json"),
                              "--out", str(tmp_path / "r"), *NO_EXPLAIN])
    _one_line_error(res, "--policy-file", "another problem")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["competing.toml"]


def test_foreign_out_dir_is_refused(pump_toml, tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("keep")
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--out", str(d), *NO_EXPLAIN])
    _one_line_error(res, "--out", "not a previous cbm report output")
    assert [p.name for p in d.iterdir()] == ["thesis.tex"]
    # nor is a cbm reproduce output: the two commands do not replace each other's directories
    (d / "thesis.tex").unlink()
    (d / "summary.json").write_text(json.dumps({"kind": "cbm-pomdp reproduce"}))
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--out", str(d), *NO_EXPLAIN])
    _one_line_error(res, "--out", "not a previous cbm report output")


def test_bad_numbers(pump_toml, tmp_path):
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--time-limit", "0", "--out", str(tmp_path / "r"),
                              *NO_EXPLAIN[:2]])
    _one_line_error(res, "--time-limit")
    res = runner.invoke(app, ["report", "--config", str(pump_toml), "--solver", "grid-lp",
                              "--out", str(tmp_path / "r"), *NO_EXPLAIN])
    _one_line_error(res, "--solver")
    assert list(tmp_path.iterdir()) == []
