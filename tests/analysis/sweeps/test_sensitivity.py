"""Tornado design and data, winner maps and the value of information."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.sweeps.grid import (
    PARAMETERS,
    ROW_COLUMNS,
    SweepSettings,
    apply_params,
    evaluate_point,
    param_values,
    point_seed,
)
from analysis.sweeps.sensitivity import HEURISTICS, tornado, tornado_points, value_of_information, winner_map
from cbm_common import InputError
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import synthetic_bank
from cbm_pomdp.policies.heuristics import perfect_bank

PAPER = CBMProblem.paper()


def test_apply_params_keeps_eq14_and_moves_only_the_named_entries():
    prob = apply_params(PAPER, {"p_HO": 0.2, "p_BF": 0.5, "C_I": 3.0})
    P = prob.transition
    assert P[0, 1] == 0.2 and P[0, 0] == pytest.approx(0.65) and P[3, 4] == 0.5 and P[3, 3] == pytest.approx(0.5)
    np.testing.assert_array_equal(P[1:3], PAPER.transition[1:3])
    assert (prob.c_i, prob.c_c) == (3.0, 50.0)
    np.testing.assert_array_equal(prob.c_p, [10.0] * 4)
    assert param_values(prob)["p_HO"] == 0.2
    with pytest.raises(InputError, match="--grid"):
        apply_params(PAPER, {"p_HO": 0.9})  # p_HH would be negative
    with pytest.raises(InputError, match="unknown parameter"):
        apply_params(PAPER, {"C_X": 1.0})


def test_tornado_points_are_one_at_a_time_and_valid():
    pts = tornado_points(PAPER, rel=0.5)
    assert len(pts) == 1 + 2 * len(PARAMETERS)
    base = param_values(PAPER)
    for rec in pts.to_dict("records"):
        changed = [n for n in PARAMETERS if rec[n] != base[n]]
        assert changed == ([] if rec["side"] == "base" else [rec["parameter"]])
        apply_params(PAPER, {n: rec[n] for n in PARAMETERS})  # every point is a valid problem
    c_i = pts[pts["parameter"] == "C_I"].set_index("side")["value"]
    assert (c_i["low"], c_i["high"]) == (1.0, 3.0)
    with pytest.raises(InputError):
        tornado_points(PAPER, rel=1.5)


def test_tornado_ranks_by_swing_of_a_known_function():
    pts = tornado_points(PAPER, rel=0.5, parameters=("C_I", "C_P", "C_C"))
    # a metric with known sensitivities: 3*C_I + 0.1*C_P + 0.01*C_C
    res = pts[["point_id"]].assign(g_x=3 * pts["C_I"] + 0.1 * pts["C_P"] + 0.01 * pts["C_C"], best_heuristic="TBR")
    frame = tornado(pts, res, metric="g_x")
    assert frame["parameter"].tolist() == ["C_I", "C_P", "C_C"]
    np.testing.assert_allclose(frame["swing"], [3 * 2.0, 0.1 * 10.0, 0.01 * 50.0])
    np.testing.assert_allclose(frame["g_base"], 6 + 1 + 0.5)
    with pytest.raises(InputError, match="metric"):
        tornado(pts, res, metric="nope")


def test_winner_map_is_the_argmin_per_cell():
    rng = np.random.default_rng(0)
    x, y = np.meshgrid([1.0, 2.0, 3.0], [10.0, 20.0])
    frame = pd.DataFrame({"C_I": x.ravel(), "C_C": y.ravel()})
    g = rng.random((len(frame), len(HEURISTICS)))
    for j, h in enumerate(HEURISTICS):
        frame[f"g_{h}"] = g[:, j]
    win, margin = winner_map(frame, "C_I", "C_C")  # no POMDP column: the cheapest heuristic
    assert win.shape == margin.shape == (2, 3)
    for i, rec in frame.iterrows():
        best, second = np.sort(g[i])[:2]
        assert win.loc[rec["C_C"], rec["C_I"]] == HEURISTICS[int(np.argmin(g[i]))]
        assert margin.loc[rec["C_C"], rec["C_I"]] == pytest.approx((second - best) / best)
    with pytest.raises(InputError, match="more than one row"):
        winner_map(pd.concat([frame, frame]), "C_I", "C_C")


def test_winner_map_counts_the_pomdp_and_marks_ties_inside_its_bracket():
    """POMDP wins when its achieved cost is lower; a heuristic below the certified lower bound wins; a
    heuristic inside the bracket [pomdp_lower, g_pomdp] is a tie (it was shown as that heuristic's win)."""
    frame = pd.DataFrame({"C_I": [1.0, 2.0, 3.0], "C_C": [10.0, 10.0, 10.0]})
    for h in HEURISTICS:
        frame[f"g_{h}"] = [5.0, 5.0, 5.0]
    frame["g_TBI"] = [4.0, 4.0, 4.0]
    frame["g_pomdp"] = [3.0, 4.02, 4.5]
    frame["pomdp_lower"] = [2.9, 3.99, 4.0]
    win, margin = winner_map(frame, "C_I", "C_C")
    assert list(win.iloc[0]) == ["POMDP", "tie", "TBI"]
    assert margin.iloc[0, 0] == pytest.approx((4.0 - 3.0) / 4.0)
    assert np.isnan(margin.iloc[0, 1])
    assert margin.iloc[0, 2] == pytest.approx((4.5 - 4.0) / 4.0)  # to the POMDP's achieved cost


def test_value_of_information_arithmetic():
    frame = pd.DataFrame({"C_I": [1.0, 2.0], "g_no_diag": [5.0, 4.0], "g_pomdp": [3.0, 4.0], "g_oracle": [2.0, 2.0]})
    voi = value_of_information(frame)
    np.testing.assert_allclose(voi["voi_diag"], [2.0, 0.0])
    np.testing.assert_allclose(voi["evpi"], [3.0, 2.0])
    np.testing.assert_allclose(voi["voi_share"], [2 / 3, 0.0])


def test_perfect_diagnostics_make_cbr0_the_oracle():
    settings = SweepSettings(pomdp=False)
    row = evaluate_point(PAPER, perfect_bank(), {}, settings, point_seed(0, 0))
    # decision-model.md: the oracle (replace at the first fault) costs 2.5 on the paper's case
    # the full-information LP is solved to ~1e-8 (1e-6 is asked of it)
    assert row["g_oracle"] == pytest.approx(2.5, abs=1e-6)
    assert row["g_CBR0"] == pytest.approx(2.5, abs=1e-9)
    # with perfect information the inspection-only optimum is still TBI*=4.5 (no diagnostics used)
    assert row["g_no_diag"] == pytest.approx(4.5, abs=1e-6)
    assert row["best_heuristic"] in ("CBR0", "CBR1", "CBR2") and row["g_best_heuristic"] == pytest.approx(2.5)


def test_paper_point_reproduces_the_reference_numbers():
    row = evaluate_point(PAPER, synthetic_bank(seed=0), {}, SweepSettings(pomdp=False), point_seed(0, 0))
    # decision-model.md: TBR* tau=4 (5.6653), TBI* tau=1 (4.5); they do not depend on the bank
    assert row["param_TBR"] == 4 and row["g_TBR"] == pytest.approx(5.6653, abs=5e-5)
    assert row["param_TBI"] == 1 and row["g_TBI"] == pytest.approx(4.5, abs=1e-9)
    assert row["g_best_heuristic"] == min(row[f"g_{h}"] for h in HEURISTICS)
    assert tuple(row) == ROW_COLUMNS  # the documented row schema, in order


def test_a_parameter_without_a_range_gets_no_tornado_bar():
    """A base value of 0 moved by +-50 % stays 0: no points (it was a degenerate, zero-width bar)."""
    free = PAPER.replace(c_i=0.0)
    pts = tornado_points(free, rel=0.5)
    assert "C_I" not in set(pts["parameter"])
    assert {"C_P", "C_C"} <= set(pts["parameter"])
    only = tornado_points(PAPER, rel=0.5, parameters=["C_C"])
    assert set(only["parameter"]) == {"base", "C_C"} and len(only) == 3
