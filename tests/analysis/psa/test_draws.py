"""Probabilistic sensitivity (analysis.psa): the [psa] reader, the draws' laws and seeds, EVPI, P(optimal), CEAC."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pandas as pd
import pytest

from analysis.psa.draws import FAMILIES, BaseCase, CostDistribution, PSASettings, draw_case, parse_psa, run_psa
from analysis.psa.summary import (
    ceac,
    evpi,
    p_optimal,
    p_optimal_fixed,
    parse_wtp,
    summarize,
    winners,
)
from cbm_common import InputError
from cbm_pomdp.case import example, example_text, load_case
from cbm_pomdp.evaluation.exact import evaluate_exact
from cbm_pomdp.policies import heuristics as H

FAST = PSASettings(pomdp=False)

PAPER = """
[costs]
inspection = 2.0
preventive = 10.0
corrective = 50.0
"""
PAPER_PSA = PAPER + """
[psa]
transition = { concentration = 300 }
[psa.costs]
inspection = { dist = "lognormal", median = 2.0, sdlog = 0.3 }
corrective = { dist = "uniform", low = 40, high = 60 }
"""


def _case(tmp_path, text: str, name: str = "c"):
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return load_case(p), tomllib.loads(text)


def _stable(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=["seconds"]).reset_index(drop=True)


# ---------------------------------------------------------------------- the config
def test_load_case_ignores_the_psa_and_fit_sections(tmp_path):
    extra = '\n[fit]\ntransition_counts = [[1, 2], [0, 5]]\nlogs = "x.csv"\n'
    plain, _ = _case(tmp_path, PAPER, "plain")
    with_psa, _ = _case(tmp_path, PAPER_PSA + extra, "psa")
    assert with_psa.problem.to_dict() == plain.problem.to_dict()
    assert with_psa.source.kind == plain.source.kind


def test_degenerate_draw_is_the_base_case(tmp_path):
    text = PAPER + """
[psa]
transition = { concentration = inf }
[psa.costs]
inspection = { dist = "lognormal", median = 2.0, sdlog = 0 }
corrective = { dist = "uniform", low = 50, high = 50 }
preventive = { dist = "gamma", mean = 10, sd = 0 }
"""
    case, data = _case(tmp_path, text)
    spec = parse_psa(data, case)
    for i in (0, 7):
        prob, src, values = draw_case(case, spec, 3, i)
        np.testing.assert_array_equal(prob.transition, case.problem.transition)
        assert (prob.c_i, prob.c_c) == (2.0, 50.0)
        np.testing.assert_array_equal(prob.c_p, [10.0] * 4)
        assert values == {"inspection": 2.0, "corrective": 50.0, "preventive": 10.0}
    res = run_psa(case, spec, 3, settings=FAST, progress=False)
    summary, _ = summarize(res)
    assert summary["evpi"]["per_step"] == 0.0 and summary["evpi_fixed"]["per_step"] == 0.0
    # every draw is the base case: each fixed policy costs exactly what it costs there
    for fam in FAMILIES:
        assert (res.frame[f"f_{fam}"] == res.base.row[f"g_{fam}"]).all()
        assert (res.frame[f"g_{fam}"] == res.base.row[f"g_{fam}"]).all()


# ---------------------------------------------------------------------- the laws of the draws
@pytest.mark.slow
def test_dirichlet_rows_mean_variance_and_zero_pattern():
    case = example("pump")
    text = example_text("pump") + "\n[psa]\ntransition = { concentration = 50 }\nobservation = { concentration = 30 }\n"
    spec = parse_psa(tomllib.loads(text), case)
    n = 1500
    P0, Z0 = case.problem.transition, case.source.matrix
    Ps, Zs = [], []
    for i in range(n):
        prob, src, _ = draw_case(case, spec, 11, i)
        Ps.append(prob.transition)
        Zs.append(src.matrix)
    for draws, base, c in ((np.array(Ps), P0, 50.0), (np.array(Zs), Z0, 30.0)):
        assert np.all((draws > 0) == (base > 0)[None]), "the zero pattern is kept"
        np.testing.assert_allclose(draws.sum(axis=2), 1.0, atol=1e-12)
        var = base * (1 - base) / (c + 1)  # Dirichlet(c p): Var p_ij = p_ij (1 - p_ij) / (c + 1)
        assert np.all(np.abs(draws.mean(axis=0) - base) <= 4.5 * np.sqrt(var / n) + 1e-15)
        pos = (base > 0) & (base < 1)
        rel = draws.var(axis=0, ddof=1)[pos] / var[pos]
        assert np.all(np.abs(rel - 1) < 0.2)  # sample variance: relative sd about sqrt(2 / n) = 0.04
    # failed rows stay absorbing
    assert np.all(np.array(Ps)[:, -1, -1] == 1.0)


@pytest.mark.slow
def test_fit_counts_give_the_concentrations_in_the_users_state_order(tmp_path):
    # states listed failed-first: the counts follow the user's order, not the canonical one
    text = """
[model]
states = ["failed", "new", "worn"]
new = "new"
failed = ["failed"]
transition = [[1.0, 0.0, 0.0], [0.0, 0.9, 0.1], [0.2, 0.0, 0.8]]
[costs]
inspection = 1.0
preventive = 5.0
corrective = 40.0
[observation]
kind = "none"
[fit]
transition_counts = [[0, 0, 0], [0, 180, 20], [8, 0, 32]]
[psa]
transition = "fit"
"""
    case, data = _case(tmp_path, text)
    spec = parse_psa(data, case)
    assert spec.source["transition"] == "fit"
    n = 1500
    draws = np.array([draw_case(case, spec, 5, i)[0].transition for i in range(n)])
    st = case.problem.states
    new, worn = st.index("new"), st.index("worn")
    for i, (counts, total) in {new: ((180, 20), 200), worn: ((32, 8), 40)}.items():
        for j, c in zip((i, {new: worn, worn: st.index("failed")}[i]), counts, strict=True):
            p = c / total
            sd = math.sqrt(p * (1 - p) / (total + 1) / n)
            assert abs(draws[:, i, j].mean() - p) < 4.5 * sd
    bad = text.replace("[0, 180, 20]", "[0, 180, 0]")
    case2, data2 = _case(tmp_path, bad, "bad")
    with pytest.raises(InputError) as err:
        parse_psa(data2, case2)
    assert err.value.field == "fit.transition_counts[new][worn]"
    missing = text.replace("transition_counts = [[0, 0, 0], [0, 180, 20], [8, 0, 32]]", 'logs = "x.csv"')
    case3, data3 = _case(tmp_path, missing, "missing")
    with pytest.raises(InputError) as err:
        parse_psa(data3, case3)
    assert err.value.field == "psa.transition"
    misspelt = text.replace("transition_counts", "transition_count")
    case4, data4 = _case(tmp_path, misspelt, "misspelt")
    with pytest.raises(InputError, match="did you mean transition_counts") as err:
        parse_psa(data4, case4)
    assert err.value.field == "fit.transition_count"


@pytest.mark.parametrize("dist", [CostDistribution("inspection", "lognormal", 2.0, 0.3),
                                  CostDistribution("corrective", "uniform", 40.0, 60.0),
                                  CostDistribution("preventive", "gamma", 10.0, 2.5)])
def test_cost_laws(dist):
    rng = np.random.default_rng(1)
    x = np.array([dist.sample(rng) for _ in range(20000)])
    n = len(x)
    if dist.dist == "lognormal":
        assert abs(np.median(np.log(x)) - math.log(dist.a)) < 5 * dist.b * 1.25 / math.sqrt(n)
        assert abs(np.log(x).std() - dist.b) < 0.01
    elif dist.dist == "uniform":
        assert x.min() >= dist.a and x.max() <= dist.b
        assert abs(x.mean() - 50.0) < 5 * (20 / math.sqrt(12)) / math.sqrt(n)
    else:
        assert abs(x.mean() - dist.a) < 5 * dist.b / math.sqrt(n)
        assert abs(x.std() - dist.b) < 0.1
    assert abs(x.mean() - dist.mean) < 5 * x.std() / math.sqrt(n)


BAD = [
    ('transition = { concentration = 0 }', "psa.transition.concentration"),
    ('transition = { concentration = "big" }', "psa.transition.concentration"),
    ('transition = { conc = 3 }', "psa.transition.conc"),
    ('transition = 3', "psa.transition"),
    ('observation = { concentration = 5 }', "psa.observation"),
    ('colour = 1', "psa.colour"),
    ('[psa.costs]\ncorrective = { dist = "uniform", low = 90, high = 50 }', "psa.costs.corrective.high"),
    ('[psa.costs]\ncorrective = { dist = "uniform", low = 0, high = 50 }', "psa.costs.corrective.low"),
    ('[psa.costs]\ninspection = { dist = "normal", mean = 1, sd = 2 }', "psa.costs.inspection.dist"),
    ('[psa.costs]\ninspection = { dist = "lognormal", median = 2 }', "psa.costs.inspection.sdlog"),
    ('[psa.costs]\ninspection = { dist = "lognormal", median = -2, sdlog = 1 }', "psa.costs.inspection.median"),
    ('[psa.costs]\ninspection = { dist = "gamma", mean = 2, sd = -1 }', "psa.costs.inspection.sd"),
    ('[psa.costs]\ninspection = { dist = "gamma", mean = 2, sd = 1, shape = 3 }', "psa.costs.inspection.shape"),
    ('[psa.costs]\nlabour = { dist = "gamma", mean = 2, sd = 1 }', "psa.costs.labour"),
    ('[psa.costs]\noperating = { dist = "gamma", mean = 2, sd = 1 }', "psa.costs.operating"),
    ('transition = "fit"', "psa.transition"),
    ('', "psa"),
]


@pytest.mark.parametrize(("body", "field"), BAD)
def test_bad_psa_entries_name_their_field(tmp_path, body, field):
    case, data = _case(tmp_path, PAPER + "\n[psa]\n" + body + "\n")
    with pytest.raises(InputError) as err:
        parse_psa(data, case)
    assert err.value.field == field


def test_no_psa_section(tmp_path):
    case, data = _case(tmp_path, PAPER)
    with pytest.raises(InputError) as err:
        parse_psa(data, case)
    assert err.value.field == "psa"


# ---------------------------------------------------------------------- seeds, workers, store
@pytest.mark.slow
def test_draws_reproducible_for_any_count_workers_and_resumed_store(tmp_path):
    case, data = _case(tmp_path, PAPER_PSA)
    spec = parse_psa(data, case)
    a = run_psa(case, spec, 3, tmp_path / "store", FAST, workers=1, progress=False)
    base = a.base
    b = run_psa(case, spec, 5, tmp_path / "store", FAST, workers=2, progress=False, base=base)
    assert (a.n_computed, b.n_computed, b.n_reused) == (3, 2, 3)
    fresh = run_psa(case, spec, 5, None, FAST, workers=2, progress=False, base=base)
    pd.testing.assert_frame_equal(_stable(b.frame), _stable(fresh.frame))
    pd.testing.assert_frame_equal(_stable(a.frame), _stable(fresh.frame.iloc[:3]))
    # the drawn parameters depend only on (seed, i): draw 4 alone gives the row's values
    prob, _, values = draw_case(case, spec, 0, 4)
    row = fresh.frame.iloc[4]
    assert row["draw.inspection"] == values["inspection"] and row["C_C"] == prob.c_c
    assert row["f_TBR"] == pytest.approx(evaluate_exact(prob, base.policies["TBR"], case.bank).cost_rate, rel=1e-12)
    assert row["p_HO"] == prob.transition[0, 1]
    # another seed draws other values
    other = run_psa(case, spec, 2, None, PSASettings(pomdp=False, seed=1), progress=False)
    assert not np.allclose(other.frame["C_C"], fresh.frame["C_C"].iloc[:2])
    # a store of another PSA is refused
    with pytest.raises(InputError):
        run_psa(case, spec, 2, tmp_path / "store", PSASettings(pomdp=False, seed=1), progress=False)


@pytest.mark.slow
def test_pomdp_draws_and_the_fixed_pomdp_policy(tmp_path):
    case, data = _case(tmp_path, PAPER_PSA)
    spec = parse_psa(data, case)
    st = PSASettings(pomdp=True, rel_gap=0.02, mc_cycles=4000)
    res = run_psa(case, spec, 2, None, st, progress=False)
    f = res.frame
    assert np.all(f["pomdp_lower"] <= f["g_pomdp"])
    assert np.all(f["f_POMDP_hw"] > 0) and np.all(np.isfinite(f["f_POMDP"]))
    # the re-optimised POMDP is no worse than the base POMDP policy under the draw (within MC error and gap)
    assert np.all(f["g_pomdp"] <= f["f_POMDP"] + 3 * f["f_POMDP_hw"])
    summary, tables = summarize(res)
    assert tables["psa_p_optimal"]["p_optimal"].sum() == pytest.approx(1.0)
    assert "POMDP (base-case policy)" in summary["base_policies"].values()
    assert summary["evpi"]["per_step"] >= 0


# ---------------------------------------------------------------------- EVPI, P(optimal), CEAC
def test_evpi_hand_computed_two_strategies():
    costs = pd.DataFrame({"A": [1.0, 3.0, 2.0], "B": [2.0, 1.0, 2.5]})
    e = evpi(costs)  # means 2 and 11/6: decide B; losses B - min = 1, 0, 0.5
    assert e["decision"] == "B"
    assert e["evpi"] == pytest.approx(0.5)
    assert e["se"] == pytest.approx(0.5 / math.sqrt(3))
    assert e["expected_cost_perfect"] == pytest.approx(4.0 / 3.0)
    # a perfect-information cost below the strategies' minimum replaces it
    e2 = evpi(costs, perfect=[0.5, 1.0, 9.0])
    assert e2["evpi"] == pytest.approx(((2 - 0.5) + 0 + 0.5) / 3)


def test_evpi_is_never_negative():
    rng = np.random.default_rng(0)
    for _ in range(50):
        c = pd.DataFrame(rng.gamma(2.0, size=(rng.integers(1, 20), rng.integers(1, 5))))
        assert evpi(c)["evpi"] >= 0


def test_p_optimal_tie_rule_and_sum():
    rows = []
    for g_cbr2, lower, upper in ((3.0, 2.9, 2.95), (3.0, 2.9, 3.05), (3.0, 3.1, 3.2)):
        row = {f"g_{k}": 10.0 for k in FAMILIES}
        row.update(draw=len(rows), g_CBR2=g_cbr2, pomdp_lower=lower, g_pomdp=upper)
        rows.append(row)
    frame = pd.DataFrame(rows)
    w = winners(frame)
    # POMDP cheaper; POMDP within its gap of the cheaper heuristic (a tie, credited to the POMDP);
    # the heuristic below the POMDP's certified lower bound
    assert w["winner"].tolist() == ["POMDP", "POMDP", "CBR2"]
    assert w["tie"].tolist() == [False, True, False]
    t = p_optimal(frame)
    assert t["p_optimal"].sum() == pytest.approx(1.0)
    assert dict(zip(t["policy"], t["n_optimal"], strict=True))["POMDP"] == 2
    assert t["n_tie"].sum() == 1
    assert winners(frame, pomdp=False)["winner"].tolist() == ["CBR2"] * 3


def test_ceac_closed_form():
    no_mon = np.array([5.0, 4.0, 6.0, 3.0])
    mon = np.array([3.0, 3.5, 3.0, 3.5])  # saving delta = 2, 0.5, 3, -0.5
    delta = no_mon - mon
    w = np.linspace(0.0, 4.0, 41)
    c = ceac(no_mon, mon, w)
    assert c["p_monitoring"].iloc[0] == np.mean(delta > 0)
    assert np.all(np.diff(c["p_monitoring"]) <= 0)
    assert np.all(c.loc[c["wtp"] >= delta.max(), "p_monitoring"] == 0)
    k = int(np.flatnonzero(np.isclose(w, 1.0))[0])
    assert c["p_monitoring"].iloc[k] == 0.5
    assert c["loss_monitoring"].iloc[k] == pytest.approx((0 + 0.5 + 0 + 1.5) / 4)
    assert c["loss_no_monitoring"].iloc[k] == pytest.approx((1 + 0 + 2 + 0) / 4)
    # the frontier switches at the mean saving (1.25)
    assert (c["frontier"] == "monitoring").tolist() == (w < delta.mean()).tolist()
    assert np.allclose(c["evpi"], np.minimum(c["loss_monitoring"], c["loss_no_monitoring"]))


def test_ceac_of_a_run(tmp_path):
    case, data = _case(tmp_path, PAPER_PSA)
    res = run_psa(case, parse_psa(data, case), 4, None, FAST, progress=False)
    summary, tables = summarize(res)
    c = tables["psa_ceac"]
    m = summary["monitoring"]
    assert c["p_monitoring"].iloc[0] == m["p_cheaper_at_zero_price"]
    assert np.all(np.diff(c["p_monitoring"]) <= 0) and c["p_monitoring"].iloc[-1] == 0
    # the base-case choices: CBR2 (cheapest condition-based) against TBI (cheapest time-based)
    assert m["monitoring"].startswith("CBR2") and m["no_monitoring"].startswith("TBI")
    fixed = res.frame
    assert c["p_monitoring"].iloc[0] == np.mean(fixed["f_TBI"] - fixed["f_CBR2"] > 0)
    assert isinstance(res.base, BaseCase)


def test_wtp_grid():
    np.testing.assert_array_equal(parse_wtp("0:50:26"), np.linspace(0, 50, 26))
    for bad in ("0:50", "5:1:3", "-1:2:3", "0:1:1", "a:b:3"):
        with pytest.raises(InputError) as err:
            parse_wtp(bad)
        assert err.value.field == "--wtp"


def test_pump_observation_draws_feed_the_policies(tmp_path):
    """A drawn confusion matrix changes CBR0's exact cost as the closed form over the drawn bank says."""
    case = example("pump")
    text = example_text("pump") + "\n[psa]\nobservation = { concentration = 20 }\n"
    spec = parse_psa(tomllib.loads(text), case)
    prob, src, _ = draw_case(case, spec, 2, 0)
    assert not np.allclose(src.matrix, case.source.matrix)
    assert evaluate_exact(prob, H.CBR0(), src.bank).cost_rate != evaluate_exact(prob, H.CBR0(), case.bank).cost_rate


def test_p_optimal_fixed_by_hand():
    costs = pd.DataFrame({"A": [1.0, 3.0, 2.0, 2.0], "B": [2.0, 1.0, 2.5, 2.0]})
    t = p_optimal_fixed(costs)  # winners A, B, A, A (the tie goes to the first column)
    assert t["p_optimal"].tolist() == [0.75, 0.25]
    assert t["se"].iloc[0] == pytest.approx(math.sqrt(0.75 * 0.25 / 4))


def test_preventive_and_operating_draws_scale_every_state_together():
    case = example("pump")
    text = example_text("pump") + """
[psa.costs]
preventive = { dist = "lognormal", median = 25, sdlog = 0.2 }
operating = { dist = "uniform", low = 1, high = 3 }
"""
    spec = parse_psa(tomllib.loads(text), case)
    base = case.problem
    for i in range(5):
        prob, _, values = draw_case(case, spec, 0, i)
        np.testing.assert_allclose(prob.c_p, base.c_p * values["preventive"] / 25.0, rtol=1e-12)
        np.testing.assert_allclose(prob.operating, base.operating * values["operating"] / 2.0, rtol=1e-12)
        assert max(prob.c_p) == pytest.approx(values["preventive"]) and 1 <= values["operating"] <= 3
        # the other inputs are not drawn: exactly the base case's
        np.testing.assert_array_equal(prob.transition, base.transition)
        assert (prob.c_i, prob.c_c) == (base.c_i, base.c_c)


def test_confusion_draws_in_the_rows(tmp_path):
    case = example("pump")
    text = example_text("pump") + "\n[psa]\nobservation = { concentration = 40 }\n"
    spec = parse_psa(tomllib.loads(text), case)
    res = run_psa(case, spec, 2, None, FAST, progress=False)
    for i in range(2):
        prob, src, _ = draw_case(case, spec, 0, i)
        row = res.frame.iloc[i]
        assert row["Z[worn][alarm]"] == src.matrix[prob.alive.index("worn"), src.labels.index("alarm")]
        assert row["f_CBR0"] == evaluate_exact(prob, H.CBR0(), src.bank).cost_rate
        assert row["f_TBI"] == res.base.row["g_TBI"]  # a time-based policy ignores the observations


@pytest.mark.slow
def test_degenerate_draws_with_the_pomdp_have_no_fixed_evpi(tmp_path):
    text = PAPER + "\n[psa]\ntransition = { concentration = inf }\n"
    case, data = _case(tmp_path, text)
    res = run_psa(case, parse_psa(data, case), 3, None, PSASettings(rel_gap=0.02, mc_cycles=3000), progress=False)
    f = res.frame
    # common random numbers: the base POMDP policy's estimate is the same in every (identical) draw
    assert f["f_POMDP"].nunique() == 1 and f["f_POMDP_hw"].iloc[0] > 0
    summary, _ = summarize(res)
    assert summary["evpi_fixed"]["per_step"] == 0.0
    # what is left: the estimate's error (within 3 half-widths of the policy's cost, itself between the
    # certified bounds) and the solver's bracket
    hw, bracket = f["f_POMDP_hw"].iloc[0], (f["g_pomdp"] - f["pomdp_lower"]).max()
    assert 0 <= summary["evpi"]["per_step"] <= bracket + 6 * hw


def test_convergence_ends_at_the_summary(tmp_path):
    case, data = _case(tmp_path, PAPER_PSA)
    res = run_psa(case, parse_psa(data, case), 5, None, FAST, progress=False)
    summary, tables = summarize(res)
    conv = tables["psa_convergence"]
    assert conv["n"].tolist() == [1, 2, 3, 4, 5]
    last = conv.iloc[-1]
    assert last["evpi"] == summary["evpi"]["per_step"] and last["se"] == summary["evpi"]["se"]
    for k, p in summary["p_optimal"].items():
        assert last[f"p_{k}"] == p
    # the first n draws' EVPI is the EVPI of a run of n draws (draw i does not depend on N)
    three = run_psa(case, parse_psa(data, case), 3, None, FAST, progress=False, base=res.base)
    assert conv.iloc[2]["evpi"] == summarize(three)[0]["evpi"]["per_step"]


def test_ceac_of_a_discounted_cost_prices_every_step():
    no_mon, mon = np.array([50.0, 40.0, 60.0]), np.array([30.0, 35.0, 30.0])  # savings 20, 5, 30
    w = np.array([0.0, 0.2, 0.5, 1.0, 2.0])
    c = ceac(no_mon, mon, w, per_step=20.0)  # a discount of 0.95: a price w every step costs 20 w
    assert c["wtp"].tolist() == w.tolist()
    assert c["p_monitoring"].tolist() == [1.0, 1.0, 2 / 3, 1 / 3, 0.0]  # P(delta > 20 w)
    assert c["loss_monitoring"].iloc[3] == pytest.approx((0 + 15 + 0) / 3)


def test_discounted_problem(tmp_path):
    text = PAPER_PSA + '\n[objective]\nkind = "discounted"\ndiscount = 0.95\n'
    case, data = _case(tmp_path, text)
    spec = parse_psa(data, case)
    with pytest.raises(InputError) as err:
        run_psa(case, spec, 2, None, PSASettings(), progress=False)
    assert err.value.field == "--pomdp"
    res = run_psa(case, spec, 3, None, FAST, progress=False)
    prob, src, _ = draw_case(case, spec, 0, 1)
    ev = evaluate_exact(prob, res.base.policies["TBI"], src.bank)  # the expected discounted cost
    assert res.frame["f_TBI"].iloc[1] == pytest.approx(ev.value, rel=1e-12) and ev.value > 10 * ev.cost_rate
    summary, tables = summarize(res)
    f = res.frame
    saving = (f["f_TBI"] - f["f_CBR2"]).to_numpy()  # the base case's best of each kind on the paper's case
    assert summary["monitoring"]["mean_saving_per_step"] == pytest.approx(saving.mean() * 0.05)
    c = tables["psa_ceac"]
    assert np.all(c.loc[c["wtp"] * 20 >= saving.max() * (1 + 1e-12), "p_monitoring"] == 0)
