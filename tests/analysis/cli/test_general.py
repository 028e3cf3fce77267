"""The command line on general configs: examples, checked configs, named output, bad input.

End-to-end runs on a non-paper config need the general evaluators and solvers; until those land they
are marked xfail (non-strict). Everything before the first evaluation (validation, headers, grids)
is tested here for real.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.case import EXAMPLES, example, example_text, load_case

from ._cli import one_line_error as _one_line_error

runner = CliRunner()
PUMP = example_text("pump")


# ---------------------------------------------------------------------- cbm config show
@pytest.mark.parametrize("name", EXAMPLES)
def test_config_show_example_prints_the_shipped_file_verbatim(name):
    res = runner.invoke(app, ["config", "show", "--example", name])
    assert res.exit_code == 0, res.output
    assert res.stdout == example_text(name)


def test_config_show_unknown_example_is_one_line_exit_2():
    line = _one_line_error(runner.invoke(app, ["config", "show", "--example", "turbine"]))
    assert "--example" in line and "turbine" in line and "pump" in line


@pytest.mark.parametrize("name", EXAMPLES)
def test_config_show_checked_copy_reads_back_as_the_same_case(tmp_path, name):
    src = tmp_path / f"{name}.toml"
    src.write_text(example_text(name))
    res = runner.invoke(app, ["config", "show", "--config", str(src)])
    assert res.exit_code == 0, res.output
    again = tmp_path / "again.toml"
    again.write_text(res.stdout)
    a, b = load_case(again), example(name)
    assert a.problem.to_dict() == b.problem.to_dict()
    assert a.source.kind == b.source.kind and a.bank.labels == b.bank.labels
    np.testing.assert_array_equal(a.bank.label_states, b.bank.label_states)
    if b.source.kind == "confusion":
        np.testing.assert_array_equal(a.source.matrix, b.source.matrix)
        assert "[observation]" in res.stdout and "matrix" in res.stdout


# ---------------------------------------------------------------------- bad input, one case per error
BANK_CSV = "state,p_ok,p_bad\nnew,0.9,0.1\nworn,0.3,0.7\nsevere,0.1,0.9\n"
BAD = {
    "row-sum": (("[0.00, 0.85, 0.12, 0.03]", "[0.00, 0.85, 0.12, 0.04]"), "model.transition[worn]", "0.04"),
    "failed-not-absorbing": (("[0.00, 0.00, 0.00, 1.00]", "[0.10, 0.00, 0.00, 0.90]"),
                             "model.transition[failed][failed]", "0.9"),
    "no-path-to-failure": (("[0.00, 0.00, 0.75, 0.25]", "[0.00, 0.00, 1.00, 0.00]"), "model.transition[severe]",
                           "1.0"),
    "unknown-bank-label": (('kind = "confusion"', 'kind = "bank"\nbank = "bank.csv"\n#'), "observation.labels",
                           "bad"),
    "label-maps-to-no-state": (('alarm = "severe"', 'alarm = "broken"'), "observation.map.alarm", "broken"),
    "confusion-row-sum": (("[0.90, 0.08, 0.02]", "[0.90, 0.08, 0.03]"), "observation.matrix[new]", "0.03"),
    "detection-outside": (("worn = 0.80", "worn = 1.20"), "inspection.detection.worn", "1.2"),
    "false-alarm-outside": (("false_alarm = 0.02", "false_alarm = -0.1"), "inspection.false_alarm", "-0.1"),
    "discount-outside": (("[costs]", '[objective]\nkind = "discounted"\ndiscount = 1.0\n\n[costs]'),
                         "objective.discount", "1.0"),
}


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    assert old in PUMP, old
    text = PUMP.replace(old, new, 1)
    if "bank.csv" in text:  # a bank over labels ok/bad, while the config names only ok
        (tmp_path / "bank.csv").write_text(BANK_CSV)
        text = re.sub(r"matrix = \[.*?\n\]\n", "", text, flags=re.S)
        text = text.replace('labels = ["ok", "warning", "alarm"]', 'labels = ["ok"]')
        text = text.replace('map = {ok = "new", warning = "worn", alarm = "severe"}', "")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_error_of_a_general_config_is_one_line_naming_field_and_value(tmp_path, case):
    (old, new), field, value = BAD[case]
    cfg = _variant(tmp_path, old, new)
    before = sorted(p.name for p in tmp_path.iterdir())
    line = _one_line_error(runner.invoke(app, ["evaluate", "--config", str(cfg)]))
    assert field in line, line
    assert value in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no partial output


def test_the_bad_input_cases_differ_from_the_good_config_only_where_meant(tmp_path):
    """The good pump config passes validation (the errors above are the edits', not the file's)."""
    path = tmp_path / "pump.toml"
    path.write_text(PUMP)
    case = load_case(path)
    assert case.problem.alive == ("new", "worn", "severe")


# ---------------------------------------------------------------------- named output
def _stub_rows(discounted: bool):
    def fake(case, policies=None, method="exact", **settings):
        import pandas as pd

        out = []
        for k, p in enumerate(policies):
            d = {"policy": p.name, "method": "exact", "cost_rate": 1.0 + k, "ecc": 10.0, "ecl": 10.0 / (1.0 + k),
                 "inspections": 0.0, "preventive": 0.5, "corrective": 0.5, "operating": 0.25}
            if discounted:
                d.update(objective="discounted", value=20.0 + k)
            out.append(d)
        return pd.DataFrame(out)
    return fake


@pytest.mark.parametrize("discounted", [False, True])
def test_evaluate_header_names_states_costs_inspection_labels_and_objective(tmp_path, monkeypatch, discounted):
    """The rendering of a general config (the figures are a stand-in: the evaluators are tested elsewhere)."""
    import cbm_pomdp.api as api

    monkeypatch.setattr(api, "evaluate", _stub_rows(discounted))
    text = PUMP
    if discounted:
        text = text.replace("[costs]", '[objective]\nkind = "discounted"\ndiscount = 0.95\n\n[costs]', 1)
    cfg = tmp_path / "pump.toml"
    cfg.write_text(text)
    res = runner.invoke(app, ["evaluate", "--config", str(cfg), "-p", "tbr:tau=3", "-p", "rtf"])
    assert res.exit_code == 0, res.output
    head = res.stdout.splitlines()[:3]
    assert "new (new), worn, severe, failed (failed)" in head[0]
    assert "C_P={new: 15, worn: 15, severe: 25}" in head[0] and "operating={new: 0, worn: 0, severe: 2}" in head[0]
    assert "false alarm 0.02" in head[0] and "worn: 0.8" in head[0] and "severe: 0.95" in head[0]
    assert "confusion matrix" in head[1] and "ok -> new" in head[1] and "alarm -> severe" in head[1]
    assert "OP/cycle" in res.stdout
    table = res.stdout.split("\n\n")[1].splitlines()
    if discounted:
        assert "discount 0.95" in head[0]
        assert table[0].split()[1:3] == ["disc.", "cost"] and "expected discounted cost" in res.stdout
        assert table[2].split()[1] == "20.0000" and table[3].split()[1] == "21.0000"
    else:
        assert table[0].split()[1:3] == ["cost", "rate"] and "discount" not in head[0]
        assert table[2].split()[1] == "1.0000"


def test_evaluate_paper_header_is_unchanged():
    res = runner.invoke(app, ["evaluate", "-p", "rtf"])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0] == "problem: paper (C_I=2, C_P=10, C_C=50)"
    assert res.stdout.splitlines()[1].startswith("bank: embedded default bank")


# ---------------------------------------------------------------------- sweeps and studies on general configs
@pytest.mark.parametrize(("spec", "needle"), [
    ("P[worn][worn]=0.1:0.2:2", "self-loop"),
    ("P[failed][new]=0.1:0.2:2", "failed state"),
    ("C_P.failed=1:2:2", "failed"),
    ("detection.new=0.1:0.2:2", "degraded"),
    ("discount=0.9:0.95:2", "average"),
    ("p_HO=0.1:0.2:2", "unknown parameter"),
    ("P[worn][severe]=0.1:0.99:2", "outside [0, 1]"),
])
def test_sweep_refuses_bad_general_parameters_before_any_work(tmp_path, spec, needle):
    cfg = tmp_path / "pump.toml"
    cfg.write_text(PUMP)
    out = tmp_path / "s"
    line = _one_line_error(runner.invoke(app, ["sweep", "--config", str(cfg), "--grid", spec, "--out", str(out),
                                               "--no-progress"]))
    assert line.startswith("error: --grid") and needle in line, line
    assert not out.exists()


@pytest.mark.parametrize("study", ["sensor", "uq"])
def test_paper_only_studies_refuse_a_general_config(tmp_path, study):
    cfg = tmp_path / "pump.toml"
    cfg.write_text(PUMP)
    out = tmp_path / "r"
    line = _one_line_error(runner.invoke(app, ["study", study, "--out", str(out), "--config", str(cfg)]))
    assert "--config" in line and "new, worn, severe, failed" in line
    assert not out.exists()


@pytest.mark.parametrize("name", ["pump", "competing"])
def test_evaluate_default_set_on_a_general_example(tmp_path, name):
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text(example_text(name))
    res = runner.invoke(app, ["evaluate", "--config", str(cfg), "--format", "json"])
    assert res.exit_code == 0, res.output
    import json

    rows = json.loads(res.stdout)
    names = [r["policy"] for r in rows]
    assert names[0].startswith("TBR") and names[1].startswith("TBI") and "CBR0" in names and "Oracle" in names
    g = {r["policy"]: r["cost_rate"] for r in rows}
    assert all(math.isfinite(v) for v in g.values())
    assert g["Oracle"] <= min(g.values()) + 1e-9  # the full-information optimum bounds every policy


@pytest.mark.slow
def test_sweep_on_the_pump_names_its_states(tmp_path):
    cfg = tmp_path / "pump.toml"
    cfg.write_text(PUMP)
    out = tmp_path / "s"
    res = runner.invoke(app, ["sweep", "--config", str(cfg), "--grid", "C_P.severe=20:30:2", "--grid",
                              "P[worn][severe]=0.1:0.14:2", "--out", str(out), "--no-pomdp", "--tornado", "0",
                              "--workers", "1", "--no-progress", "--format", "csv"])
    assert res.exit_code == 0, res.output
    head = res.stdout.splitlines()[0].split(",")
    assert "C_P.severe" in head and "P[worn][severe]" in head and "detection.worn" in head


def test_an_error_in_the_bank_a_config_names_is_not_blamed_on_the_bank_flag(tmp_path):
    """``[observation] bank = "b.csv"`` with a bad row: the error names ``bank.…`` (the config's bank),
    not ``--bank``, which the user did not give; given as ``--bank`` it names the flag."""
    bank = tmp_path / "b.csv"
    bank.write_text("state,p_ok,p_alarm\nnew,0.9,0.3\nworn,0.3,0.7\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[model]\nstates = ["new", "worn", "failed"]\ntransition = [[0.9, 0.1, 0], [0, 0.8, 0.2], '
                   '[0, 0, 1]]\n[observation]\nbank = "b.csv"\nmap = {ok = "new", alarm = "worn"}\n')
    msg = _one_line_error(runner.invoke(app, ["evaluate", "--config", str(cfg), "-p", "cbr0"]))
    assert msg.startswith("error: bank.p[row 0]:"), msg
    msg = _one_line_error(runner.invoke(app, ["evaluate", "--config", str(cfg), "--bank", str(bank), "-p", "cbr0"]))
    assert msg.startswith("error: --bank.p[row 0]:"), msg


def test_solve_a_discounted_config_routes_to_its_flat_pomdp(tmp_path):
    """``[objective] kind = "discounted"``: ``cbm solve`` (default solver) solves the expected discounted
    cost from a new component with certified bounds, between the oracle's and CBR0's exact values."""
    import json

    from cbm_pomdp.evaluation.exact import evaluate_exact
    from cbm_pomdp.policies.heuristics import CBR0, Oracle

    text = example_text("competing").replace("[costs]", '[objective]\nkind = "discounted"\ndiscount = 0.95\n\n[costs]')
    cfg = tmp_path / "comp.toml"
    cfg.write_text(text)
    res = runner.invoke(app, ["solve", "--config", str(cfg), "--format", "json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["status"] == "converged" and d["objective"] == "discounted"
    case = load_case(cfg)
    lo = evaluate_exact(case.problem, Oracle(), case.bank).value
    hi = evaluate_exact(case.problem, CBR0(), case.bank).value
    assert lo - 1e-9 <= d["lower_bound"] <= d["upper_bound"] <= hi + 1e-9
    assert not (tmp_path / "cbm_pomdp_policy.json").exists()
