"""``cbm reproduce``: help, bad --out (exit 2, nothing written), and a run whose JSON is summary.json.

The successful run replaces the ``--quick`` preset by the tiny test configuration (in-process, via
monkeypatch), so it exercises the command's wiring in seconds; the real ``--quick`` and default
timings are measured outside the test suite.
"""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.studies.reproduce import ReproduceConfig

from ._cli import one_line_error as _one_line_error

runner = CliRunner()


def test_help_documents_the_options():
    res = runner.invoke(app, ["reproduce", "--help"])
    assert res.exit_code == 0
    for opt in ("--out", "--quick", "--seed", "--format", "report.html"):
        assert opt in res.stdout


def test_out_is_a_file(tmp_path):
    target = tmp_path / "report"
    target.write_text("precious")
    res = runner.invoke(app, ["reproduce", "--out", str(target), "--no-progress"])
    _one_line_error(res, "--out", "not a directory")
    assert target.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_out_parent_missing(tmp_path):
    res = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "no" / "such"), "--no-progress"])
    _one_line_error(res, "--out", "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_out_is_a_foreign_directory(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("keep")
    res = runner.invoke(app, ["reproduce", "--out", str(d), "--no-progress"])
    _one_line_error(res, "--out", "not a previous cbm reproduce output")
    assert [p.name for p in d.iterdir()] == ["thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_negative_seed(tmp_path):
    res = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), "--seed", "-1"])
    assert res.exit_code == 2 and not (tmp_path / "r").exists()


@pytest.fixture
def tiny_quick(monkeypatch):
    tiny = replace(ReproduceConfig.tiny(), n_train=40, n_test=12, n_bank=24, duration_s=0.2, max_epochs=2,
                   mc_cycles=2_000)
    monkeypatch.setattr(ReproduceConfig, "quick", classmethod(lambda cls: tiny))
    return tiny


@pytest.mark.slow
def test_quick_run_prints_the_summary(tmp_path, tiny_quick):
    out = tmp_path / "report"
    res = runner.invoke(app, ["reproduce", "--quick", "--out", str(out), "--seed", "2", "--format", "json"])
    assert res.exit_code == 0, res.output
    printed = json.loads(res.stdout)
    assert printed == json.loads((out / "summary.json").read_text())
    assert printed["seed"] == 2 and printed["config"]["name"] == "tiny"
    # progress went to stderr, stage by stage
    assert "[1/" in res.stderr and "report written to" in res.stderr
    t3 = pd.read_csv(out / "tables" / "table3.csv")
    for _, row in t3.iterrows():
        assert printed["policies"][row["policy"]]["exact"] == pytest.approx(row["exact_cost_rate"], nan_ok=True)
    # the same --out again: a previous report is replaced, not refused
    res2 = runner.invoke(app, ["reproduce", "--quick", "--out", str(out), "--seed", "2", "--no-progress"])
    assert res2.exit_code == 0, res2.output
    assert "TBR(tau=4)" in res2.stdout and "report.html" in res2.stdout
    assert json.loads((out / "summary.json").read_text())["policies"] == printed["policies"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_unknown_study_is_refused_before_any_work(tmp_path):
    res = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), "--study", "astrology", "--no-progress"])
    _one_line_error(res, "--study", "astrology", "unknown study")
    assert list(tmp_path.iterdir()) == []
