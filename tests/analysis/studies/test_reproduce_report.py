"""The reproduce report's own pieces: Table 3 as shown beside the paper's numbers, and the ranking text."""

from __future__ import annotations

import math

import pandas as pd

from analysis.studies import reproduce_report as rp

FIELDS = ("cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective")


def _row(policy, kind, role, g, paper=math.nan):
    r = {"policy": policy, "kind": kind, "role": role, "mc_half_width": 0.01}
    for f in FIELDS:
        r[f"exact_{f}"] = g if f == "cost_rate" else 1.0
        r[f"mc_{f}"] = g if f == "cost_rate" else 1.5
        r[f"paper_{f}"] = paper if f == "cost_rate" else (2.0 if not math.isnan(paper) else math.nan)
    return r


def test_ranking_joins_equal_costs_and_orders_the_rest():
    rows = pd.DataFrame([_row("A", "CBR0", "no parameter", 3.5), _row("B", "TBI", "optimised", 4.5),
                         _row("C", "CBR1", "optimised", 3.5 + 1e-12), _row("D", "TBR", "optimised", 5.6)])
    assert rp._ranking(rows, "exact_cost_rate") == "CBR0 = CBR1 < TBI < TBR"


def test_table3_display_marks_optimised_rows_the_pomdp_and_the_papers_numbers():
    t3 = pd.DataFrame([_row("TBR(tau=4)", "TBR", "optimised", 5.6653, paper=5.71),
                       _row("POMDP optimum", "POMDP", "optimum", 3.2389)])
    shown = rp.table3_display(t3)
    assert list(shown["policy"]) == ["TBR(tau=4) *", "POMDP optimum"]
    assert shown.loc[0, "g exact"] == "5.6653" and shown.loc[0, "g paper"] == "5.71"
    assert shown.loc[0, "ECC"] == "1.000 (2)"  # ours exact, the paper's in brackets
    assert shown.loc[1, "g exact"].endswith("†") and shown.loc[1, "ECC"] == "1.500"  # the POMDP's figures: Monte Carlo
