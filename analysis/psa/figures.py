"""Figures and the report section of a probabilistic sensitivity analysis (:mod:`analysis.psa.draws`).

* :func:`plot_p_optimal`: P(policy is cost-optimal) per re-optimised policy, binomial 95 % bars;
* :func:`plot_ceac`: the cost-effectiveness acceptability curve, P(monitoring is optimal) against
  the willingness to pay per step for the monitoring service;
* :func:`plot_expected_loss`: the expected-loss curves of both strategies and the frontier (EVPI);
* :func:`plot_costs`: the distribution over the draws of each fixed strategy's cost;
* :func:`plot_convergence`: the running EVPI and P(optimal) against the number of draws.

:func:`psa_section` assembles them with the tables into one :class:`~analysis.output.render.ReportSection`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.figures import new_figure, save_png
from analysis.output.render import ReportSection, format_value
from analysis.sweeps.figures import POLICY_COLORS

__all__ = ["plot_ceac", "plot_convergence", "plot_costs", "plot_expected_loss", "plot_p_optimal", "psa_section"]

_COLORS = {**POLICY_COLORS, "RTF": "#444444"}


def plot_p_optimal(table: pd.DataFrame, path: str | Path) -> Path:
    """Bar chart of ``p_optimal`` per policy (:func:`analysis.psa.summary.p_optimal`), with 1.96 se bars."""
    fig = new_figure(6.0, 3.4)
    ax = fig.add_subplot()
    x = np.arange(len(table))
    ax.bar(x, table["p_optimal"], yerr=1.96 * table["se"], capsize=3,
           color=[_COLORS.get(p, "#777777") for p in table["policy"]])
    ax.set_xticks(x, [f"{p}*" if p not in ("CBR0", "RTF") else p for p in table["policy"]])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("P(cost-optimal)")
    ax.set_title("Probability that each policy is optimal (re-optimised per draw)", fontsize=10)
    return save_png(fig, path)


def plot_ceac(curve: pd.DataFrame, path: str | Path,
              names: tuple[str, str] = ("condition-based", "time-based")) -> Path:
    """P(monitoring is optimal) and P(no monitoring) against the willingness to pay; frontier marked.

    ``names``: the policies of the two strategies (monitoring, no monitoring), shown in the legend.
    """
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    w = curve["wtp"].to_numpy(float)
    ax.plot(w, curve["p_monitoring"], color=_COLORS["POMDP"], label=f"monitoring: {names[0]}")
    ax.plot(w, 1 - curve["p_monitoring"], color=_COLORS["TBI"], label=f"no monitoring: {names[1]}")
    front = curve["frontier"].to_numpy() == "monitoring"
    ax.plot(w[front], curve["p_monitoring"][front], "o", ms=3, color=_COLORS["POMDP"], label="frontier")
    ax.plot(w[~front], 1 - curve["p_monitoring"][~front], "o", ms=3, color=_COLORS["TBI"])
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("willingness to pay for monitoring (price per step)")
    ax.set_ylabel("P(strategy is cost-optimal)")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title("Cost-effectiveness acceptability curve", fontsize=10)
    return save_png(fig, path)


def plot_expected_loss(curve: pd.DataFrame, path: str | Path, unit: str = "per step") -> Path:
    """Expected loss of each strategy against the willingness to pay, the frontier's loss (EVPI) shaded."""
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    w = curve["wtp"].to_numpy(float)
    ax.plot(w, curve["loss_monitoring"], color=_COLORS["POMDP"], label="monitoring")
    ax.plot(w, curve["loss_no_monitoring"], color=_COLORS["TBI"], label="no monitoring")
    ax.fill_between(w, 0, curve["evpi"], color="#999999", alpha=0.3, label="frontier (EVPI)")
    ax.set_xlabel("willingness to pay for monitoring (price per step)")
    ax.set_ylabel(f"expected loss ({unit})")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title("Expected loss curves", fontsize=10)
    return save_png(fig, path)


def plot_costs(costs: pd.DataFrame, path: str | Path, unit: str = "cost per step") -> Path:
    """Box plot of each fixed strategy's cost over the draws (columns of ``costs``)."""
    fig = new_figure(6.8, 3.8)
    ax = fig.add_subplot()
    ax.boxplot([costs[c].to_numpy(float) for c in costs.columns], orientation="horizontal", showfliers=False)
    ax.set_yticks(np.arange(1, len(costs.columns) + 1), list(costs.columns), fontsize=8)
    ax.set_xlabel(unit)
    ax.set_title("Cost of each base-case policy over the draws", fontsize=10)
    return save_png(fig, path)


def plot_convergence(table: pd.DataFrame, path: str | Path, unit: str = "per step") -> Path:
    """Running EVPI (with 1.96 se) and running P(optimal) of each policy that wins a draw, against n."""
    fig = new_figure(7.2, 3.4)
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    n = table["n"].to_numpy(float)
    ev, se = table["evpi"].to_numpy(float), np.nan_to_num(table["se"].to_numpy(float))
    left.plot(n, ev, color="#444444")
    left.fill_between(n, ev - 1.96 * se, ev + 1.96 * se, color="#999999", alpha=0.3)
    left.set_xlabel("draws")
    left.set_ylabel(f"EVPI ({unit})")
    left.set_title("Running EVPI (95 % band)", fontsize=10)
    for col in [c for c in table.columns if c.startswith("p_") and table[c].max() > 0]:
        k = col.removeprefix("p_")
        right.plot(n, table[col], label=k, color=_COLORS.get(k, "#777777"))
    right.set_ylim(-0.02, 1.02)
    right.set_xlabel("draws")
    right.set_ylabel("P(cost-optimal)")
    right.legend(fontsize=8, frameon=False)
    right.set_title("Running P(optimal)", fontsize=10)
    return save_png(fig, path)


def _fmt(x: Any) -> str:
    return "n/a" if x is None else format_value(x)


def psa_section(summary: Mapping[str, Any], tables: Mapping[str, pd.DataFrame], costs: pd.DataFrame,
                figure_dir: Path, discounted: bool = False) -> ReportSection:
    """The PSA report section: reading notes, P(optimal), EVPI, the CEAC and expected loss, costs."""
    figure_dir.mkdir(parents=True, exist_ok=True)
    unit = "expected discounted cost" if discounted else "per step"
    figs = {
        "psa_p_optimal": plot_p_optimal(tables["psa_p_optimal"], figure_dir / "psa_p_optimal.png"),
        "psa_ceac": plot_ceac(tables["psa_ceac"], figure_dir / "psa_ceac.png",
                              (summary["monitoring"]["monitoring"], summary["monitoring"]["no_monitoring"])),
        "psa_expected_loss": plot_expected_loss(tables["psa_ceac"], figure_dir / "psa_expected_loss.png", unit),
        "psa_costs": plot_costs(costs, figure_dir / "psa_costs.png", unit),
        "psa_convergence": plot_convergence(tables["psa_convergence"], figure_dir / "psa_convergence.png", unit),
    }
    e, ef, mon = summary["evpi"], summary["evpi_fixed"], summary["monitoring"]
    best = max(summary["p_optimal"].items(), key=lambda kv: kv[1])
    fixed_best = max(summary["p_optimal_fixed"].items(), key=lambda kv: kv[1])
    year = "" if e["per_year"] is None else f" ({_fmt(e['per_year'])} per year)"
    text = (
        f"{summary['n_draws']} draws of the uncertain inputs (seed {summary['seed']}). "
        f"**{best[0]}** is the cost-optimal policy in {100 * best[1]:.1f} % of the draws "
        f"(ties within the POMDP's certified gap: {100 * summary['p_tie']:.1f} %).\n\n"
        f"Among the policies fixed on the base case, **{fixed_best[0]}** is the cheapest in "
        f"{100 * fixed_best[1]:.1f} % of the draws.\n\n"
        f"Deciding now, the best choice is **{e['decision']}** (least expected cost). Learning the inputs "
        f"exactly and re-optimising would save on average **{_fmt(e['per_step'])} ± {_fmt(1.96 * e['se'])}** "
        f"{unit}{year}: the expected value of perfect information (EVPI; 95 % Monte Carlo interval). "
        f"Among the fixed base-case policies only, it is {_fmt(ef['per_step'])} ± {_fmt(1.96 * ef['se'])}.\n\n"
        f"Monitoring: the best base-case condition-based policy ({mon['monitoring']}) against the best "
        f"time-based one ({mon['no_monitoring']}). It is cheaper in "
        f"{100 * mon['p_cheaper_at_zero_price']:.1f} % of the draws when monitoring is free, and worth a "
        f"price of {_fmt(mon['mean_saving_per_step'])} per step on average, at most "
        f"{_fmt(mon['max_saving_per_step'])}; "
        "the acceptability curve gives the probability that it stays optimal when the monitoring "
        "service costs the willingness to pay on the x-axis. The base POMDP policy is evaluated under "
        "each draw by Monte Carlo (its half-width is in the draws table), the other fixed policies exactly."
    )
    draws = tables["psa_draws"]
    narrow = [c for c in draws.columns if c == "draw" or c.startswith(("draw.", "f_")) or c == "g_pomdp"]
    return ReportSection("Probabilistic sensitivity", text, tables=dict(tables), figures=figs,
                         display={"psa_draws": draws[narrow].head(20)},
                         captions={"psa_draws": "the first 20 draws: drawn costs and the fixed policies' costs "
                                                "(every column of every draw in tables/psa_draws.csv)",
                                   "psa_p_optimal_fixed": "P(cheapest) among the base-case policies "
                                                          "evaluated under each draw (the EVPI's decision set)",
                                   "psa_ceac": "acceptability and expected loss over the willingness to pay",
                                   "psa_evpi": "EVPI against the decision fixed now; per year when the step is "
                                               "stated"})
