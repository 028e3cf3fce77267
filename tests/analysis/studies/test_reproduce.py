"""``analysis.studies.reproduce.reproduce``: the whole pipeline on a tiny configuration, and its failure policy.

The end-to-end run uses :meth:`ReproduceConfig.tiny` (seconds; its diagnostics are not meaningful),
so the checks are the ones that hold for any bank: the paper's closed-form numbers for the policies
that ignore the diagnostics (decision-model.md), the ordering oracle <= grid lower bound <= POMDP
optimum <= every heuristic, exact against Monte Carlo, the cost decomposition identity, and the files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.output.render import ReportSection
from analysis.output.staging import check_output_dir
from analysis.studies.reproduce import PAPER_TABLE3, REPRODUCE_OUTPUT, ReproduceConfig, StudyContext, reproduce
from cbm_common import InputError

# z of a two-sided 99.99 % interval: exact vs Monte Carlo may differ by this many standard errors
Z_AGREE = 3.9


def _extra_section() -> ReportSection:
    return ReportSection("Extra static", "A section handed in ready-made.",
                         tables={"extra_static": pd.DataFrame({"a": [1, 2]})})


def _extra_study(ctx: StudyContext) -> ReportSection:
    assert isinstance(ctx.work_dir, Path) and ctx.work_dir.is_dir()
    t3 = ctx.tables["table3"]
    frame = pd.DataFrame({"policy": t3["policy"], "double_cost": 2 * t3["exact_cost_rate"]})
    return ReportSection("Extra computed", f"Bank of {ctx.bank.n} rows, seed {ctx.seed}.",
                         tables={"extra_computed": frame})


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "report"
    return reproduce(out, seed=3, progress=False, config=ReproduceConfig.tiny(),
                     extra_studies=(_extra_section(), _extra_study))


def _row(t3: pd.DataFrame, kind: str, role: str | None = None) -> pd.Series:
    sel = t3["kind"] == kind
    if role is not None:
        sel &= t3["role"] == role
    assert sel.sum() >= 1, (kind, role)
    return t3.loc[sel].iloc[0]


@pytest.mark.slow
def test_policies_that_ignore_diagnostics_match_the_closed_form(result):
    t3 = result.table3
    # decision-model.md: tau_R* = 4 (5.6653, ECL 3.7585), tau_I* = 1 (4.5), oracle 2.5, RTF 6.3830
    tbr, tbi = _row(t3, "TBR", "optimised"), _row(t3, "TBI", "optimised")
    assert tbr["policy"] == "TBR(tau=4)" and tbi["policy"] == "TBI(tau=1)"
    assert tbr["exact_cost_rate"] == pytest.approx(5.6653, abs=1e-4)
    assert tbr["exact_ecl"] == pytest.approx(3.7585, abs=1e-4)
    assert tbi["exact_cost_rate"] == pytest.approx(4.5, abs=1e-9)
    assert _row(t3, "Oracle")["exact_cost_rate"] == pytest.approx(2.5, abs=1e-9)
    assert _row(t3, "RTF")["exact_cost_rate"] == pytest.approx(6.3830, abs=1e-4)
    # the paper's own numbers sit on the rows with the paper's parameters
    assert tbr["paper_cost_rate"] == PAPER_TABLE3["TBR"]["cost_rate"]
    assert _row(t3, "CBR0")["paper_cost_rate"] == 5.63
    for kind in ("CBR1", "CBR2"):
        rows = t3.loc[t3["kind"] == kind]
        paper = rows.loc[np.isclose(rows["policy"].str.extract(r"=([\d.]+)")[0].astype(float), 0.4)]
        assert len(paper) == 1 and paper.iloc[0]["paper_cost_rate"] == PAPER_TABLE3[kind]["cost_rate"]
    assert np.isnan(_row(t3, "POMDP")["paper_cost_rate"])


def test_exact_and_monte_carlo_agree(result):
    t3 = result.table3.loc[result.table3["kind"] != "POMDP"]
    se = t3["mc_half_width"] / 1.959964
    assert (se > 0).all()
    assert ((t3["exact_cost_rate"] - t3["mc_cost_rate"]).abs() <= Z_AGREE * se + 1e-12).all()
    assert ((t3["mc_ci95_lo"] < t3["mc_cost_rate"]) & (t3["mc_cost_rate"] < t3["mc_ci95_hi"])).all()
    assert (t3["mc_cycles"] == ReproduceConfig.tiny().mc_cycles).all()


def test_bounds_are_ordered(result):
    b = result.bounds.set_index("quantity")
    oracle = b.loc["oracle (perfect information)", "value"]
    pomdp = b.loc["POMDP optimum (point-based)"]
    grid = b.loc["belief-grid LP lower bound"]
    heur = result.table3.loc[~result.table3["kind"].isin(["POMDP", "Oracle"]), "exact_cost_rate"]
    tol = 1e-6
    assert oracle <= grid["lower"] + tol
    assert grid["lower"] <= pomdp["upper"] + tol
    assert pomdp["lower"] <= pomdp["value"] + tol <= pomdp["upper"] + 2 * tol
    # every Table-3 policy is a policy of the POMDP (its eta are bin edges), so g* <= its cost
    assert (pomdp["lower"] <= heur + tol).all() and (grid["lower"] <= heur + tol).all()
    assert pomdp["upper"] <= b.loc["no diagnostics (inspections only, optimal)", "value"] + tol


def test_pomdp_policy_simulates_at_its_computed_cost(result):
    """The solver's value is the exact cost of its plan under the bank's law; Monte Carlo must agree."""
    row = _row(result.table3, "POMDP")
    se = row["mc_half_width"] / 1.959964
    assert abs(row["exact_cost_rate"] - row["mc_cost_rate"]) <= Z_AGREE * se


def test_excess_decomposition_adds_up(result):
    ex, t3 = result.excess, result.table3
    assert len(ex) == (~t3["kind"].isin(["POMDP", "Oracle", "RTF"])).sum()
    parts = ex[["inspection", "preventive", "corrective"]].sum(axis=1)
    np.testing.assert_allclose(parts, ex["excess"], rtol=0, atol=1e-12)
    pomdp_mc = _row(t3, "POMDP")["mc_cost_rate"]
    exact = t3.set_index("policy").loc[ex["policy"], "exact_cost_rate"].to_numpy()
    # components are C_I*insp/ECL, C_P*PM/ECL, C_C*CM/ECL, so they sum to ECC/ECL = g
    np.testing.assert_allclose(ex["excess"], exact - pomdp_mc, rtol=1e-9, atol=1e-9)


def test_curves_contain_the_optima(result):
    tau, eta, t3 = result.tau_curves, result.eta_curves, result.table3
    assert set(tau["policy"]) == {"TBR", "TBI"} and set(eta["policy"]) == {"CBR1", "CBR2"}
    assert tau.groupby("policy")["tau"].max().min() >= ReproduceConfig.tiny().tau_max
    for kind in ("TBR", "TBI"):
        assert tau.loc[tau["policy"] == kind, "cost_rate"].min() == pytest.approx(
            _row(t3, kind, "optimised")["exact_cost_rate"], abs=1e-12)
    for kind in ("CBR1", "CBR2"):
        assert eta.loc[eta["policy"] == kind, "cost_rate"].min() == pytest.approx(
            _row(t3, kind, "optimised")["exact_cost_rate"], abs=1e-12)


def test_files_and_tables_on_disk(result):
    out = result.out_dir
    for name in ("report.html", "report.md", "summary.json", "data/bank.parquet", "data/test_bank.parquet"):
        assert (out / name).is_file(), name
    for fig in ("confusion", "posteriors", "cost_vs_eta", "cost_vs_tau", "policy_costs", "excess"):
        assert (out / "figures" / f"{fig}.png").is_file(), fig
    for name, frame in (("table3", result.table3), ("bounds", result.bounds), ("excess", result.excess)):
        pd.testing.assert_frame_equal(pd.read_parquet(out / "tables" / f"{name}.parquet"), frame)
        back = pd.read_csv(out / "tables" / f"{name}.csv")
        np.testing.assert_allclose(back.select_dtypes("number"), frame.select_dtypes("number"), rtol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary == json.loads(json.dumps(result.summary))
    assert summary["kind"] == "cbm-pomdp reproduce" and summary["seed"] == 3
    assert summary["policies"]["TBI(tau=1)"]["exact"] == pytest.approx(4.5)
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 6
    assert not list(out.parent.glob(".report.*")), "no staging directory left behind"
    assert all(p.exists() for p in result.files.values())


def test_the_recommendation_is_cbm_reports_on_table_3s_figures(result):
    """reproduce is an instance of ``cbm report``: its recommendation (analysis.reports.policy) is computed
    from this run's bank, POMDP policy and Monte Carlo seed, so it restates Table 3's figures."""
    rec, t3 = result.summary["recommendation"], result.table3
    pomdp = _row(t3, "POMDP")
    time_based = t3.loc[t3["kind"].isin(["TBR", "TBI"]) & (t3["role"] == "optimised")]
    base = time_based.loc[time_based["exact_cost_rate"].idxmin()]
    assert rec["baseline"] == base["policy"] and rec["baseline_cost_per_step"] == base["exact_cost_rate"]
    assert rec["cost_per_step"] == pytest.approx(result.summary["pomdp"]["upper"], rel=1e-12)
    assert rec["saving_per_step"] == pytest.approx(base["exact_cost_rate"] - pomdp["exact_cost_rate"], rel=1e-12)
    lo, hi = rec["saving_per_step_mc95"]  # the baseline's exact cost minus Table 3's simulated POMDP CI
    assert (lo, hi) == pytest.approx((base["exact_cost_rate"] - pomdp["mc_ci95_hi"],
                                      base["exact_cost_rate"] - pomdp["mc_ci95_lo"]), rel=1e-12)
    md = (result.out_dir / "report.md").read_text()
    assert md.index("## Recommendation") < md.index("## Table 3 rebuilt")


def test_extra_studies_land_in_the_report(result):
    out = result.out_dir
    html = (out / "report.html").read_text()
    md = (out / "report.md").read_text()
    for title in ("Extra static", "Extra computed"):
        assert title in html and f"## {title}" in md
    computed = pd.read_csv(out / "tables" / "extra_computed.csv")
    np.testing.assert_allclose(computed["double_cost"], 2 * result.table3["exact_cost_rate"].to_numpy(),
                               equal_nan=True)
    assert (out / "tables" / "extra_static.parquet").is_file()
    assert {"Extra static", "_extra_study"} <= set(result.timings["stage"])


@pytest.mark.slow
def test_a_failing_run_leaves_the_previous_report_intact(result, tmp_path):
    def broken(ctx: StudyContext):
        return "not a section"

    with pytest.raises(InputError, match="ReportSection"):
        reproduce(result.out_dir, seed=3, progress=False, config=_tinier(), extra_studies=(broken,))
    assert json.loads((result.out_dir / "summary.json").read_text())["seed"] == 3
    assert not list(result.out_dir.parent.glob(".report.*"))
    fresh = tmp_path / "fresh"
    with pytest.raises(InputError):
        reproduce(fresh, progress=False, config=_tinier(), extra_studies=(broken,))
    assert not fresh.exists() and list(tmp_path.iterdir()) == []


def _tinier() -> ReproduceConfig:
    from dataclasses import replace

    return replace(ReproduceConfig.tiny(), n_train=40, n_test=12, n_bank=24, duration_s=0.2, max_epochs=2,
                   mc_cycles=2_000)


def test_check_out_dir(tmp_path):
    assert check_output_dir(tmp_path / "new", REPRODUCE_OUTPUT) == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    check_output_dir(tmp_path / "empty", REPRODUCE_OUTPUT)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="not a directory"):
        check_output_dir(tmp_path / "file", REPRODUCE_OUTPUT)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not a previous cbm reproduce output"):
        check_output_dir(tmp_path / "other", REPRODUCE_OUTPUT)
    with pytest.raises(InputError, match="does not exist"):
        check_output_dir(tmp_path / "missing" / "out", REPRODUCE_OUTPUT)
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / "summary.json").write_text(json.dumps({"kind": "cbm-pomdp reproduce"}))
    check_output_dir(prev, REPRODUCE_OUTPUT)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seed(tmp_path, seed):
    with pytest.raises(InputError, match="--seed"):
        reproduce(tmp_path / "x", seed=seed, progress=False, config=ReproduceConfig.tiny())
    assert not (tmp_path / "x").exists()


def test_presets_are_ordered():
    d, q, t = ReproduceConfig.default(), ReproduceConfig.quick(), ReproduceConfig.tiny()
    for f in ("n_bank", "mc_cycles", "max_epochs", "mc_passes", "grid_resolution"):
        assert getattr(d, f) >= getattr(q, f) >= getattr(t, f), f
    assert d.n_train is None and d.n_test is None, "the default runs the paper's protocols"
