"""``cbm fit``: the fitted config, the report, and the bad-input contract (exit 2, one line, nothing written)."""

from __future__ import annotations

import base64
import json
import re
import tomllib
from importlib import resources

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.case import example, example_text, load_case
from cbm_pomdp.observe.fit import fit_logs
from cbm_pomdp.observe.logs import read_logs, simulate_logs, write_logs
from cbm_pomdp.solvers.registry import make_solver

from ._cli import one_line_error

runner = CliRunner()
PUMP = example("pump")
OBS = PUMP.source.observation_model()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fit")
    (d / "pump.toml").write_text(example_text("pump"))
    write_logs(simulate_logs(PUMP.problem, OBS, 40, 60, inspect_every=4, seed=7), d / "logs.csv")
    return d


def run(*args: str):
    return runner.invoke(app, ["fit", *args])


@pytest.mark.slow
def test_fit_writes_a_config_that_loads_and_solves(files, tmp_path):
    out, rep = tmp_path / "fitted.toml", tmp_path / "rep"
    res = run("--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
              "--bootstrap", "20", "--starts", "3", "--report", str(rep), "--format", "json", "--no-progress")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    # the same numbers as the library call
    log = read_logs(files / "logs.csv", PUMP.problem, OBS)
    lib = fit_logs(log, PUMP, n_starts=3, bootstrap=20, seed=0, progress=False)
    assert summary["log_likelihood"] == pytest.approx(lib.log_likelihood, rel=1e-12)
    case = load_case(out)
    np.testing.assert_allclose(case.problem.transition, lib.transition, atol=1e-12)
    # everything but the transition is the structure's
    assert case.problem.to_dict()["costs"] == PUMP.problem.to_dict()["costs"]
    np.testing.assert_array_equal(case.problem.detection, PUMP.problem.detection)
    np.testing.assert_array_equal(case.source.matrix, PUMP.source.matrix)
    fit = tomllib.loads(out.read_text())["fit"]
    for key in ("transition_counts", "transition_lo", "transition_hi"):
        assert np.array(fit[key]).shape == (4, 4), key
    np.testing.assert_allclose(fit["transition_lo"], lib.lo, atol=1e-12)
    for key, value in (("level", 0.9), ("n_assets", 40), ("n_cycles", log.n_cycles), ("n_steps", 2400),
                       ("starts", 3), ("bootstrap", 20), ("seed", 0), ("logs", "logs.csv")):
        assert fit[key] == value, key
    assert "confusion_counts" not in fit
    sol = make_solver("pbvi", case.pomdp, rel_gap=1e-2, time_limit=30).solve(case.pomdp)
    assert sol.success and sol.lower <= sol.upper
    # the report: every figure decodes as a PNG, the tables are not empty
    html = (rep / "report.html").read_text()
    uris = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert uris and all(base64.b64decode(u).startswith(b"\x89PNG") for u in uris)
    for name in ("fit_transition", "fit_summary", "robustness_regret", "robustness_summary"):
        frame = pd.read_parquet(rep / "tables" / f"{name}.parquet")
        assert len(frame) > 0, name
        pd.testing.assert_frame_equal(frame, pd.read_csv(rep / "tables" / f"{name}.csv"), check_dtype=False)
    regret = pd.read_parquet(rep / "tables" / "robustness_regret.parquet")
    assert np.all(regret["regret"] >= 0) and np.all(regret["cost"] >= regret["optimum"] - 1e-12)
    assert summary["robustness"]["resamples"] == len(regret)
    # a second run replaces its own report
    again = run("--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
                "--bootstrap", "0", "--report", str(rep), "--no-progress")
    assert again.exit_code == 0, again.output
    assert "No bootstrap resamples" in (rep / "report.md").read_text()


@pytest.mark.slow
def test_fit_confusion_writes_the_fitted_matrix(files, tmp_path):
    out, rep = tmp_path / "f.toml", tmp_path / "rep"
    res = run("--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
              "--bootstrap", "5", "--starts", "1", "--fit-confusion", "--no-progress", "--report", str(rep),
              "--format", "csv")
    assert res.exit_code == 0, res.output
    # csv: the transition estimates, as the report's table
    from io import StringIO

    pd.testing.assert_frame_equal(pd.read_csv(StringIO(res.stdout)),
                                  pd.read_csv(rep / "tables" / "fit_transition.csv"))
    conf = pd.read_parquet(rep / "tables" / "fit_confusion.parquet")
    assert len(conf) == 9 and set(conf["label"]) == {"ok", "warning", "alarm"}
    assert np.all(conf["lo"] <= conf["hi"])
    case = load_case(out)
    lib = fit_logs(read_logs(files / "logs.csv", PUMP.problem, OBS), PUMP, n_starts=1, bootstrap=5,
                   fit_confusion=True, progress=False)
    np.testing.assert_allclose(case.source.matrix, lib.emission, atol=1e-12)
    assert not np.allclose(case.source.matrix, PUMP.source.matrix, atol=1e-6)  # it moved
    fit = tomllib.loads(out.read_text())["fit"]
    np.testing.assert_allclose(fit["confusion_counts"], lib.em.emission_counts, atol=1e-9)
    np.testing.assert_allclose(fit["confusion_lo"], lib.emission_lo, atol=1e-12)
    np.testing.assert_allclose(fit["confusion_hi"], lib.emission_hi, atol=1e-12)


@pytest.mark.slow
def test_fit_detect_writes_the_fitted_inspection_quality(files, tmp_path):
    out, rep = tmp_path / "d.toml", tmp_path / "rep"
    res = run("--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
              "--bootstrap", "8", "--starts", "2", "--fit-detect", "--no-progress", "--report", str(rep))
    assert res.exit_code == 0, res.output
    assert "false alarm (new)" in res.stdout and "detection (severe)" in res.stdout
    lib = fit_logs(read_logs(files / "logs.csv", PUMP.problem, OBS), PUMP, n_starts=2, bootstrap=8, fit_detect=True,
                   progress=False)
    case = load_case(out)
    np.testing.assert_allclose(case.problem.detection, lib.em.detect, atol=1e-12)
    np.testing.assert_allclose(case.problem.transition, lib.transition, atol=1e-12)
    assert not np.allclose(case.problem.detection, PUMP.problem.detection, atol=1e-6)  # it moved
    data = tomllib.loads(out.read_text())
    assert set(data["inspection"]["detection"]) == {"worn", "severe"} and "false_alarm" in data["inspection"]
    fit = data["fit"]
    for i, state in enumerate(("new", "worn", "severe")):
        assert fit["detection_lo"][state] == pytest.approx(lib.detect_lo[i], abs=1e-12)
        assert fit["detection_hi"][state] == pytest.approx(lib.detect_hi[i], abs=1e-12)
        assert fit["detection_lo"][state] <= fit["detection_hi"][state]
        assert sum(fit["inspection_counts"][state]) == pytest.approx(lib.em.detect_counts[i].sum(), rel=1e-9)
    insp = pd.read_csv(rep / "tables" / "fit_inspection.csv")
    assert list(insp["state"]) == ["new", "worn", "severe"]
    np.testing.assert_allclose(insp["estimate"], lib.em.detect, atol=1e-12)
    # every inspection outcome counted once: the expected inspections add up to the log's inspections
    frame = pd.read_csv(files / "logs.csv", keep_default_na=False)
    assert insp["expected_inspections"].sum() == pytest.approx((frame["inspection"] != "").sum(), rel=1e-9)
    assert insp["expected_defect_reports"].sum() == pytest.approx((frame["inspection"] == "defect").sum(), rel=1e-9)


def test_fit_detect_needs_inspection_outcomes(files, tmp_path):
    path, out = tmp_path / "noinsp.csv", tmp_path / "o.toml"
    write_logs(simulate_logs(PUMP.problem, OBS, 20, 40, inspect_every=None, seed=3), path)  # labels and failures
    res = run("--logs", str(path), "--config", str(files / "pump.toml"), "--out", str(out), "--fit-detect",
              "--bootstrap", "2", "--no-progress")
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --fit-detect: ") and "no inspection outcome" in lines[0]
    assert not out.exists()


def _bad(files, tmp_path, edit):
    frame = pd.read_csv(files / "logs.csv", dtype=str, keep_default_na=False)
    edit(frame)
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    out, rep = tmp_path / "fitted.toml", tmp_path / "rep"
    res = run("--logs", str(path), "--config", str(files / "pump.toml"), "--out", str(out), "--report", str(rep),
              "--bootstrap", "3", "--no-progress")
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert not out.exists() and not rep.exists()
    assert not list(tmp_path.glob(".fitted.toml*"))
    return lines[0]


def test_a_bad_log_row_names_row_and_column_and_writes_nothing(files, tmp_path):
    def unknown_label(f):
        f.loc[6, "label"] = "alrm"

    msg = _bad(files, tmp_path, unknown_label)
    assert "bad.csv row 8 (header = row 1), column 'label': unknown label (labels: ok, warning, alarm)" in msg

    def not_a_number(f):
        f.loc[10, "step"] = "ten"

    assert ("row 12 (header = row 1), column 'step': must be an integer in [1, 2,147,483,647]"
            in _bad(files, tmp_path, not_a_number))

    def corrective_with_label(f):
        i = int(np.flatnonzero(f["replacement"] == "corrective")[0])
        f.loc[i, "label"] = "ok"
        f.attrs["row"] = i + 2

    frame = pd.read_csv(files / "logs.csv", dtype=str, keep_default_na=False)
    row = int(np.flatnonzero(frame["replacement"] == "corrective")[0]) + 2
    assert f"row {row} (header = row 1), column 'label': a corrective row" in _bad(files, tmp_path,
                                                                                 corrective_with_label)


def test_bad_options_and_structures(files, tmp_path):
    base = ["--logs", str(files / "logs.csv"), "--out", str(tmp_path / "o.toml"), "--no-progress"]
    res = run(*base, "--config", str(files / "pump.toml"), "--level", "1.5")
    assert res.exit_code == 2 and "--level" in res.stderr
    paper = tmp_path / "paper.toml"
    paper.write_text(example_text("paper"))
    res = run(*base, "--config", str(paper), "--fit-confusion")
    assert res.exit_code == 2 and 'error: --fit-confusion: needs [observation] kind = "confusion"' in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    res = run(*base, "--config", str(files / "pump.toml"), "--out", str(files / "logs.csv"))
    assert res.exit_code == 2 and "must not overwrite" in res.stderr
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "chapter.tex").write_text("mine")
    res = run(*base, "--config", str(files / "pump.toml"), "--report", str(foreign))
    assert res.exit_code == 2 and "not a previous cbm fit report" in res.stderr
    assert (foreign / "chapter.tex").read_text() == "mine"
    assert not (tmp_path / "o.toml").exists()


def test_the_shipped_example_log_is_what_its_docs_say():
    """docs/fitting.md: the example log is simulate_logs(pump, 20 assets, 40 weeks, inspect every 4 weeks,
    replace on "alarm", seed 2026)."""
    ref = resources.files("cbm_pomdp") / "data" / "examples" / "pump_logs.csv"
    with resources.as_file(ref) as path:
        shipped = pd.read_csv(path, dtype=str, keep_default_na=False)
    again = simulate_logs(PUMP.problem, OBS, 20, 40, inspect_every=4, replace_labels=("alarm",), seed=2026)
    again = again.fillna("").astype(str)
    pd.testing.assert_frame_equal(shipped, again)


def test_a_state_rarely_inspected_is_flagged_when_detection_is_fitted(tmp_path):
    # the shipped log replaces on the first alarm, so the severe state is inspected about twice in all
    ref = resources.files("cbm_pomdp") / "data" / "examples" / "pump_logs.csv"
    (tmp_path / "pump.toml").write_text(example_text("pump"))
    with resources.as_file(ref) as path:
        res = run("--logs", str(path), "--config", str(tmp_path / "pump.toml"), "--out", str(tmp_path / "f.toml"),
                  "--fit-detect", "--bootstrap", "3", "--no-progress", "--format", "json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    counts = summary["fit"]["inspection_counts"]
    assert set(summary["poorly_inspected"]) == {s for s, c in counts.items() if sum(c) < 10} == {"severe"}
    assert summary["poorly_inspected"]["severe"] == pytest.approx(sum(counts["severe"]))


@pytest.mark.slow
def test_pomdp_robustness_respects_the_solver_bounds(files, tmp_path):
    out, rep = tmp_path / "f.toml", tmp_path / "rep"
    base = ["--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
            "--bootstrap", "3", "--starts", "1", "--no-progress"]
    res = run(*base, "--pomdp-draws", "2")
    assert res.exit_code == 2 and "--pomdp-draws" in res.stderr and "needs --report" in res.stderr
    res = run(*base, "--pomdp-draws", "2", "--report", str(rep), "--format", "json")
    assert res.exit_code == 0, res.output
    frame = pd.read_parquet(rep / "tables" / "robustness_pomdp.parquet")
    assert frame["resample"].tolist() == [0, 1]
    # no policy beats a resample's optimum: the Monte Carlo cost stays above its lower bound (within 4 half-widths)
    assert np.all(frame["optimum_lower"] <= frame["optimum_upper"])
    assert np.all(frame["cost"] + 4 * frame["cost_half_width"] >= frame["optimum_lower"])
    assert json.loads(res.stdout)["robustness_pomdp"]["resamples"] == 2


@pytest.mark.slow
def test_robustness_is_the_same_for_any_number_of_workers(files):
    from analysis.reports.fit import robustness

    log = read_logs(files / "logs.csv", PUMP.problem, OBS)
    fit = fit_logs(log, PUMP, n_starts=1, bootstrap=6, seed=2, progress=False)
    one, two = robustness(fit, PUMP, progress=False), robustness(fit, PUMP, progress=False, workers=2)
    pd.testing.assert_frame_equal(one[1], two[1])
    assert one[0] == two[0]
    # the deployed policy is one of the families' optima, so no resample's best is beaten
    assert np.all(one[1]["cost"] >= one[1]["optimum"] - 1e-12)


@pytest.mark.parametrize("option,limit", [("--bootstrap", "100,000"), ("--starts", "1,000")])
def test_unbounded_counts_are_refused_with_their_limit_before_any_work(files, tmp_path, option, limit):
    import time

    out = tmp_path / "o.toml"
    t0 = time.perf_counter()
    res = run("--logs", str(files / "logs.csv"), "--config", str(files / "pump.toml"), "--out", str(out),
              option, "1000000000", "--no-progress")
    assert time.perf_counter() - t0 < 30  # refused, not started: one EM run of this log takes seconds
    line = one_line_error(res, option, limit, "1000000000")
    assert "must be an integer in" in line and not out.exists()
