"""Studies beyond the paper, at --quick-like sizes: shapes, identities and the report extension point."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.output.render import ReportSection
from analysis.studies.correlation import run_correlation
from analysis.studies.unknown_p import run_unknown_p
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import TBI, TBR

PAPER = CBMProblem.paper()


@pytest.fixture(scope="module")
def bank():
    return synthetic_bank(seed=0)


@pytest.mark.slow
def test_correlation_study(tmp_path, bank):
    res = run_correlation(tmp_path, PAPER, bank, cycles=20_000, rel_gap=0.05, seed=1)
    frame = res.tables["correlation"]
    assert frame["policy"].tolist() == ["POMDP", "TBR*", "TBI*", "CBR0", "CBR1*", "CBR2*"]
    # time-based policies ignore the observations: both modes give the same exact cost (4.5, 5.6653)
    tb = frame.set_index("policy").loc[["TBR*", "TBI*"]]
    np.testing.assert_allclose(tb["g_iid"], tb["g_persistent"], rtol=0, atol=1e-12)
    assert tb.loc["TBI*", "g_iid"] == pytest.approx(4.5)
    # the i.i.d. Monte Carlo cost of the POMDP policy agrees with the solver's bounds (within its CI)
    p = frame.iloc[0]
    assert p["pomdp_lower"] - 1e-9 <= p["pomdp_upper"]
    assert p["g_iid"] - p["hw_iid"] <= p["pomdp_upper"] + 1e-6
    assert p["g_iid"] + p["hw_iid"] >= p["pomdp_lower"] - 1e-6
    section = res.section()
    assert isinstance(section, ReportSection) and res.figures["correlation"].is_file()


@pytest.mark.slow
def test_unknown_p_study(tmp_path, bank):
    res = run_unknown_p(tmp_path, PAPER, bank, sizes=(40, 400), cycles=20_000, rel_gap=0.05, seed=2)
    frame, est = res.tables["unknown_p"], res.tables["unknown_p_estimates"]
    assert frame["n_cycles"].tolist() == [40, 400] and len(est) == 3
    # the POMDP policy under the estimated P can never beat the true optimum by more than the MC error
    # plus the solver's gap
    lo = frame["g_pomdp_hat"] + frame["hw_pomdp_hat"]
    assert np.all(lo >= 0.95 * frame["g_pomdp_true"] - frame["hw_pomdp_true"])
    # with 400 cycles the estimate of the onset probabilities is close to the truth
    big = est[est["n_cycles"] == "400"].iloc[0]
    assert abs(big["p_HO"] - 0.1) < 0.04 and abs(big["p_HI"] - 0.1) < 0.04
    assert isinstance(res.section(), ReportSection)


def test_policy_costs_match_exact_reference():
    from analysis.studies.common import policy_costs

    g = policy_costs(PAPER, synthetic_bank(seed=0))
    assert g["TBR"] == pytest.approx(evaluate_exact(PAPER, TBR(4)).cost_rate)
    assert g["TBI"] == pytest.approx(evaluate_exact(PAPER, TBI(1)).cost_rate)


def _uninformative_bank(rows_per_state: int = 30, seed: int = 0):
    """The same posterior rows for every state: the diagnostics carry no information at all."""
    from cbm_pomdp.observe.bank import PosteriorBank

    probs = np.random.default_rng(seed).dirichlet(np.ones(4), size=rows_per_state)
    return PosteriorBank(np.repeat(np.arange(4), rows_per_state), np.tile(probs, (4, 1)),
                         np.concatenate([np.full(rows_per_state, -1), np.arange(3 * rows_per_state)]),
                         source="uninformative", synthetic=True)


def test_sensor_study_limits_perfect_and_useless_diagnostics(tmp_path):
    from analysis.studies.sensor import run_sensor
    from cbm_pomdp.policies.heuristics import perfect_bank

    res = run_sensor(tmp_path, banks={0.0: perfect_bank(), 1e9: _uninformative_bank()}, pomdp=False)
    f = res.tables["sensor"].set_index("noise_std")
    # the bank-free columns are the decision-model reference numbers at every level
    np.testing.assert_allclose(f["g_TBR"], 5.6653, atol=5e-5)
    np.testing.assert_allclose(f["g_TBI"], 4.5, atol=1e-9)
    np.testing.assert_allclose(f["g_oracle"], 2.5, atol=1e-6)
    np.testing.assert_allclose(f["g_no_diag"], 4.5, atol=1e-6)
    # perfect diagnostics: the point estimate is the oracle, nothing left for uncertainty-awareness
    assert f.loc[0.0, "g_CBR0"] == pytest.approx(2.5, abs=1e-9) and f.loc[0.0, "uq_gain"] == pytest.approx(0, abs=1e-9)
    # useless diagnostics: no threshold policy beats the no-diagnostics optimum, so the claim reverses
    useless = f.loc[1e9]
    assert min(useless["g_CBR0"], useless["g_CBR1"], useless["g_CBR2"]) >= useless["g_no_diag"] - 1e-6
    assert useless["cbr0_minus_time_based"] > 0
    assert res.figures["sensor"].is_file() and "reverses" in res.markdown


def test_uq_study_table_from_given_banks(tmp_path):
    from analysis.studies.uq import run_uq

    banks = {"sharp": synthetic_bank(concentration=30.0, seed=1), "vague": synthetic_bank(concentration=2.0, seed=1)}
    res = run_uq(tmp_path, banks=banks, pomdp=False)
    f = res.tables["uq"].set_index("method")
    assert list(f.index) == ["sharp", "vague"]
    assert np.all((f["ece"] >= 0) & (f["ece"] <= 1)) and np.all(f["accuracy"] <= 1)
    # CBR2 with eta below every max posterior never inspects, which is CBR0: so CBR2* <= CBR0 exactly
    assert np.all(f["g_CBR2"] <= f["g_CBR0"] + 1e-9)
    assert res.figures["uq"].is_file()


@pytest.mark.slow
def test_studies_plug_into_reproduce_as_extra_studies(tmp_path, bank):
    from analysis.studies.reproduce import ReproduceConfig, StudyContext, named_study

    ctx = StudyContext(problem=PAPER, bank=bank, test_bank=None, model=None, seed=0, config=ReproduceConfig.tiny(),
                       tables={}, work_dir=tmp_path, progress=False)
    section = named_study("correlation")(ctx)
    assert isinstance(section, ReportSection) and "correlation" in section.tables
    assert section.figures["correlation"].is_file()


def test_study_cli_bad_input_exit_2(tmp_path):
    from typer.testing import CliRunner

    from analysis.cli.app import app
    from cbm_pomdp.observe.bank import PosteriorBank

    runner = CliRunner()
    res = runner.invoke(app, ["study", "nonsense", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and not (tmp_path / "r").exists()
    b = synthetic_bank(seed=0)
    no_ids = tmp_path / "bank.csv"
    PosteriorBank(b.states, b.probs, None, source="x").write(no_ids)
    res = runner.invoke(app, ["study", "correlation", "--out", str(tmp_path / "r"), "--bank", str(no_ids), "--quick"])
    assert res.exit_code == 2 and "defect ids" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_study_out_must_be_missing_empty_or_a_previous_report(tmp_path):
    """A file or a foreign non-empty directory is refused before any work; nothing is written into it."""
    from typer.testing import CliRunner

    from analysis.cli.app import app

    runner = CliRunner()
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("mine")
    for out, problem in ((a_file, "not a directory"), (foreign, "not a previous cbm study report")):
        res = runner.invoke(app, ["study", "correlation", "--out", str(out), "--quick"])
        assert res.exit_code == 2, res.output
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0] and problem in lines[0] and "Traceback" not in res.output
    assert a_file.read_text() == "mine" and sorted(p.name for p in foreign.iterdir()) == ["thesis.tex"]


@pytest.mark.slow
def test_unknown_p_study_on_the_pump_estimates_every_allowed_transition(tmp_path):
    """A general chain: EM starts from the pump's zero pattern, so the estimates name its transitions,
    keep its zeros, and the policy solved on the estimate is evaluated under the true chain."""
    from cbm_pomdp.case import example

    case = example("pump")
    res = run_unknown_p(tmp_path, case.problem, case.bank, sizes=(400,), cycles=20_000, rel_gap=0.05, seed=1,
                        obs=case.source.observation_model())
    est = res.tables["unknown_p_estimates"]
    assert list(est.columns) == ["n_cycles", "P[new][worn]", "P[worn][severe]", "P[worn][failed]",
                                 "P[severe][failed]"]
    true = est[est["n_cycles"] == "true"].iloc[0]
    assert true["P[worn][severe]"] == 0.12
    frame = res.tables["unknown_p"]
    assert np.all(frame["g_pomdp_hat"] + frame["hw_pomdp_hat"] >= 0.95 * frame["g_pomdp_true"] - frame["hw_pomdp_true"])
