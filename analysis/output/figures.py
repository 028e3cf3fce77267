"""Figures of the studies (matplotlib, Agg backend; every function writes one PNG and returns its path).

* :func:`plot_confusion`: the diagnostic confusion matrix (the paper's Fig. 6);
* :func:`plot_posterior_bars`: per-sample posteriors as stacked bars (the paper's Fig. 7);
* :func:`plot_eta_curves`: exact cost rate against the threshold eta for CBR1 and CBR2;
* :func:`plot_tau_curves`: exact cost rate against the period tau for TBR and TBI;
* :func:`plot_policy_costs`: every policy's cost rate (exact, Monte Carlo with 95 % CI) against the
  oracle and POMDP bounds;
* :func:`plot_excess`: where each heuristic loses money: its excess cost rate over the POMDP optimum,
  split into inspection, preventive and corrective cost per step.

The confusion matrix and posterior bars are drawn by :mod:`diagnostics.plots` (one drawing for the
``cbm diagnose`` PNGs and the report); this module only adapts the arguments.
Figures are created with the object-oriented API (``Figure``), so nothing touches pyplot's global
state and plotting is safe from any thread.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cbm_common import atomic_output
from diagnostics import plots as diagnostics_plots

__all__ = [
    "new_figure",
    "plot_confusion",
    "plot_eta_curves",
    "plot_excess",
    "plot_policy_costs",
    "plot_posterior_bars",
    "plot_tau_curves",
    "save_png",
]

_COST_COLORS = {"inspection": "#6c8ebf", "preventive": "#82b366", "corrective": "#d6604d", "operating": "#c9a227"}
_DPI = 110


def new_figure(width: float, height: float) -> Figure:
    """A figure of ``width`` x ``height`` inches on the Agg canvas (no pyplot state: safe in workers)."""
    fig = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (nothing half-written on failure); return the path."""
    p = Path(path)
    with atomic_output(p) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI)
    return p


# ---------------------------------------------------------------------- diagnostics figures
def plot_confusion(states: np.ndarray, probs: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Confusion matrix of the test set (rows true state, columns argmax), the paper's Fig. 6.

    Drawn by :func:`diagnostics.plots.plot_confusion`, the same figure as ``cbm diagnose`` writes.

    Parameters
    ----------
    states:
        ``(N,)`` true state indices 0..3 (H, O, I, B).
    probs:
        ``(N, 4)`` posteriors.
    """
    return Path(diagnostics_plots.plot_confusion(np.asarray(states), np.asarray(probs), path, title=title))


def plot_posterior_bars(probs: np.ndarray, states: np.ndarray, path: str | Path, title: str = "") -> Path:
    """Per-sample posteriors as stacked bars, grouped by true state (the paper's Fig. 7).

    Drawn by :func:`diagnostics.plots.plot_posteriors`, the same figure as ``cbm diagnose`` writes.
    """
    return Path(diagnostics_plots.plot_posteriors(np.asarray(probs), np.asarray(states), path, title=title))


# ---------------------------------------------------------------------- policy figures
def _bound_lines(ax, bounds: Mapping[str, float]) -> None:
    styles = ("--", ":", "-.", (0, (5, 1, 1, 1)))
    for k, (name, value) in enumerate(bounds.items()):
        if value is not None and np.isfinite(value):
            ax.axhline(value, color="0.35", ls=styles[k % len(styles)], lw=1.0, label=f"{name} ({value:.3f})")


def plot_eta_curves(
    curves: pd.DataFrame,
    path: str | Path,
    bounds: Mapping[str, float] | None = None,
    paper_eta: float | None = None,
) -> Path:
    """Exact cost rate against eta, one line per policy (CBR1, CBR2), the optimum of each marked.

    Parameters
    ----------
    curves:
        Long frame with columns ``policy``, ``eta`` and ``cost_rate`` (cost per step), optionally
        ``eta_lo``/``eta_hi``: the piece of eta on which that cost holds (drawn as a step function).
    bounds:
        Horizontal reference lines, ``label -> cost rate`` (e.g. the POMDP optimum, the oracle).
    paper_eta:
        The paper's eta (``cbm reproduce`` passes 0.4), drawn as a vertical line; ``None`` (the default)
        omits it.
    """
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    for k, (name, grp) in enumerate(curves.groupby("policy", sort=False)):
        grp = grp.sort_values("eta")
        color = f"C{k}"
        if {"eta_lo", "eta_hi"} <= set(grp.columns):  # exact pieces: constant on [eta_lo, eta_hi)
            x = np.r_[grp["eta_lo"].to_numpy(float), grp["eta_hi"].to_numpy(float)[-1]]
            y = np.r_[grp["cost_rate"].to_numpy(float), grp["cost_rate"].to_numpy(float)[-1]]
        else:
            x, y = grp["eta"].to_numpy(float), grp["cost_rate"].to_numpy(float)
        best = grp.loc[grp["cost_rate"].idxmin()]
        # the optimum goes into the legend: a text box on the axes hid pieces of the other curve
        ax.step(x, y, where="post", color=color, lw=1.5,
                label=f"{name} (min {best['cost_rate']:.3f} at eta = {best['eta']:.3g})")
        ax.plot([best["eta"]], [best["cost_rate"]], "o", color=color, ms=6)
    if paper_eta is not None:
        ax.axvline(paper_eta, color="0.6", lw=0.8, ls=":", label=f"paper's eta = {paper_eta:g}")
    ax.set_xlim(0.0, 1.0)
    return _finish_curves(fig, ax, path, bounds, "threshold eta", "Cost rate against the posterior threshold")


def plot_tau_curves(
    curves: pd.DataFrame, path: str | Path, bounds: Mapping[str, float] | None = None
) -> Path:
    """Exact cost rate against the period tau, one line per policy (TBR, TBI), the optimum marked.

    Parameters
    ----------
    curves:
        Long frame with columns ``policy``, ``tau`` (steps, integer) and ``cost_rate``.
    """
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    for k, (name, grp) in enumerate(curves.groupby("policy", sort=False)):
        grp = grp.sort_values("tau")
        color = f"C{k + 2}"
        ax.plot(grp["tau"], grp["cost_rate"], "-o", ms=3.5, color=color, lw=1.4, label=str(name))
        best = grp.loc[grp["cost_rate"].idxmin()]
        ax.plot([best["tau"]], [best["cost_rate"]], "o", ms=9, mfc="none", mec=color, mew=1.6)
        ax.annotate(f"tau*={int(best['tau'])}: {best['cost_rate']:.3f}", (best["tau"], best["cost_rate"]),
                    textcoords="offset points", xytext=(6, -14), fontsize=7.5, color=color)
    return _finish_curves(fig, ax, path, bounds, "period tau (steps)",
                          "Cost rate against the period of time-based policies")


def _finish_curves(fig: Figure, ax, path: str | Path, bounds: Mapping[str, float] | None, xlabel: str,
                   title: str) -> Path:
    """Bound lines, labels, legend and grid of a cost-rate-against-parameter figure; then save it."""
    _bound_lines(ax, bounds or {})
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cost rate g (exact, per step)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return save_png(fig, path)


def plot_policy_costs(
    table: pd.DataFrame, path: str | Path, bounds: Mapping[str, float] | None = None
) -> Path:
    """Every policy's cost rate: exact (bar), Monte Carlo mean with its 95 % CI (error bar).

    Parameters
    ----------
    table:
        Columns ``policy``, ``exact`` (may be NaN where there is no exact value), ``mc``,
        ``mc_lo``, ``mc_hi``.
    bounds:
        Vertical reference lines, ``label -> cost rate``.
    """
    n = len(table)
    fig = new_figure(6.8, 0.42 * n + 2.1)
    ax = fig.add_subplot()
    y = np.arange(n)[::-1]
    exact = table["exact"].to_numpy(dtype=float)
    mc = table["mc"].to_numpy(dtype=float)
    shown = np.where(np.isfinite(exact), exact, mc)
    ax.barh(y, shown, height=0.6, color="#b7c9e2", label="exact (MC where no exact value)")
    err = np.vstack([mc - table["mc_lo"].to_numpy(dtype=float), table["mc_hi"].to_numpy(dtype=float) - mc])
    ax.errorbar(mc, y, xerr=err, fmt="o", color="#1f3a68", ms=3.5, capsize=3, label="Monte Carlo, 95 % CI")
    for yi, v in zip(y, shown, strict=True):
        if np.isfinite(v):
            ax.text(v, yi + 0.32, f" {v:.3f}", va="center", fontsize=7.5)
    styles = ("--", ":", "-.")
    for k, (name, value) in enumerate((bounds or {}).items()):
        if value is not None and np.isfinite(value):
            ax.axvline(value, color="0.3", ls=styles[k % 3], lw=1.0, label=f"{name} ({value:.3f})")
    ax.set_yticks(y, table["policy"].astype(str).tolist(), fontsize=8.5)
    ax.set_xlabel("cost rate g (per step)")
    ax.set_xlim(0, np.nanmax(np.concatenate([shown, table["mc_hi"].to_numpy(dtype=float)])) * 1.12)
    ax.set_title("Long-run cost rate of every policy", fontsize=10)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=2, frameon=False)
    ax.grid(axis="x", alpha=0.3)
    return save_png(fig, path)


def plot_excess(decomposition: pd.DataFrame, path: str | Path, reference: str = "POMDP optimum") -> Path:
    """Excess cost rate over ``reference`` per policy, split by cost type (stacked, signed bars).

    Parameters
    ----------
    decomposition:
        Columns ``policy``, ``inspection``, ``preventive``, ``corrective`` and, if the problem has
        operating costs, ``operating`` (excess cost per step of each kind; negative where the policy
        spends less on that kind than the reference) and ``excess`` (their sum).
    """
    n = len(decomposition)
    fig = new_figure(6.8, 0.42 * n + 2.1)
    ax = fig.add_subplot()
    y = np.arange(n)[::-1]
    pos = np.zeros(n)
    neg = np.zeros(n)
    kinds = {k: c for k, c in _COST_COLORS.items() if k in decomposition.columns}
    for kind, color in kinds.items():
        v = decomposition[kind].to_numpy(dtype=float)
        left = np.where(v >= 0, pos, neg)
        ax.barh(y, v, left=left, height=0.6, color=color, label=kind)
        pos += np.where(v >= 0, v, 0)
        neg += np.where(v < 0, v, 0)
    total = decomposition["excess"].to_numpy(dtype=float)
    ax.plot(total, y, "D", color="black", ms=4, label="net excess")
    ax.set_xlim(min(neg.min(), 0) * 1.1 - 0.05, max(pos.max(), 0) * 1.25 + 0.1)
    for yi, v, end in zip(y, total, pos, strict=True):
        ax.text(end, yi, f" net {v:+.3f}", va="center", fontsize=7.5)
    ax.axvline(0, color="black", lw=0.8)
    ax.set_yticks(y, decomposition["policy"].astype(str).tolist(), fontsize=8.5)
    ax.set_xlabel(f"cost per step above the {reference}")
    ax.set_title(f"Where each heuristic loses money (vs the {reference})", fontsize=10)
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=len(kinds) + 1,
              frameon=False)
    ax.grid(axis="x", alpha=0.3)
    return save_png(fig, path)
