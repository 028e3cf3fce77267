"""Figures of sweeps and studies (matplotlib Agg, object-oriented API; each function writes one PNG).

* :func:`plot_winner_map`: the winning heuristic over two cost axes (a categorical heatmap), with
  the POMDP optimum's saving over it as contour labels when available;
* :func:`plot_tornado`: one-at-a-time sensitivity bars around the base cost rate;
* :func:`plot_voi`: cost with no diagnostics, with the CNN diagnostics (POMDP) and with perfect
  information along one axis, the shaded gaps being the value of information;
* :func:`plot_lines`: a generic "cost rate of each policy against x" figure used by the studies.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Patch

from analysis.output.figures import new_figure, save_png

__all__ = ["POLICY_COLORS", "plot_lines", "plot_tornado", "plot_voi", "plot_winner_map"]

#: One colour per policy in every sweep figure.
POLICY_COLORS: Mapping[str, str] = {
    "TBR": "#8c8c8c", "TBI": "#6c8ebf", "CBR0": "#d6604d", "CBR1": "#e0a13a", "CBR2": "#4c9a5b",
    "POMDP": "#7b4ea3", "oracle": "#222222", "no diagnostics": "#b07aa1",
}

#: Colour of a cell where no policy is certified cheaper (analysis.sweeps.sensitivity.TIE).
TIE_COLOR = "#dddddd"


def plot_winner_map(
    winners: pd.DataFrame, path: str | Path, margin: pd.DataFrame | None = None, title: str | None = None
) -> Path:
    """Heatmap of the winning policy; ``winners`` and ``margin`` come from
    :func:`analysis.sweeps.sensitivity.winner_map`.

    ``margin`` (same index and columns, optional) is the winner's relative margin over the next best
    policy, printed in each cell in percent; a ``tie`` cell (no policy certified cheaper) is grey and
    says "tie". The ticks sit on the grid values.
    """
    present = set(np.ravel(winners.to_numpy()))
    names = [n for n in POLICY_COLORS if n in present] + (["tie"] if "tie" in present else [])
    colors = {**POLICY_COLORS, "tie": TIE_COLOR}
    code = {n: i for i, n in enumerate(names)}
    z = np.vectorize(lambda v: code.get(v, -1))(winners.to_numpy())
    cmap = ListedColormap([colors[n] for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, len(names))
    xs, ys = winners.columns.to_numpy(dtype=float), winners.index.to_numpy(dtype=float)
    fig = new_figure(6.4, 4.6)
    ax = fig.add_subplot()
    ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_less(z, 0), cmap=cmap, norm=norm, shading="flat")
    if winners.size <= 400:
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                w = winners.iloc[i, j]
                v = margin.iloc[i, j] if margin is not None else np.nan
                label = "tie" if w == "tie" else (f"{100 * v:.2g}" if np.isfinite(v) else "")
                ax.text(x, y, label, ha="center", va="center", fontsize=7,
                        color="black" if w == "tie" else "white")
    for axis, values in ((ax.xaxis, xs), (ax.yaxis, ys)):
        step = max(1, int(np.ceil(len(values) / 10)))  # at most about ten labelled ticks, on grid values
        axis.set_ticks(values[::step], [f"{v:g}" for v in values[::step]])
    ax.set_xlabel(str(winners.columns.name))
    ax.set_ylabel(str(winners.index.name))
    ax.set_title(title or "Winning policy, POMDP included (cell: margin over the next best, %)", fontsize=10)
    handles = [Patch(color=colors[n], label="tie (within the certified gap)" if n == "tie" else n) for n in names]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    return save_png(fig, path)


def _edges(v: np.ndarray) -> np.ndarray:
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def plot_tornado(frame: pd.DataFrame, path: str | Path, metric_label: str = "optimal cost rate") -> Path:
    """Tornado bars from :func:`analysis.sweeps.sensitivity.tornado` (largest swing on top)."""
    fig = new_figure(6.4, 0.45 * len(frame) + 1.4)
    ax = fig.add_subplot()
    base = float(frame["g_base"].iloc[0]) if len(frame) else 0.0
    y = np.arange(len(frame))[::-1]
    for yi, rec in zip(y, frame.itertuples(), strict=True):
        ax.barh(yi, rec.g_low - base, left=base, color="#6c8ebf", height=0.6)
        ax.barh(yi, rec.g_high - base, left=base, color="#d6604d", height=0.6)
    ax.axvline(base, color="black", lw=0.8)
    ax.set_yticks(y, [f"{p} ({lo:.3g} / {hi:.3g})" for p, lo, hi in frame[["parameter", "low", "high"]].itertuples(
        index=False)], fontsize=8)
    ax.set_xlabel(f"{metric_label} (base {base:.3f})")
    ax.legend(handles=[Patch(color="#6c8ebf", label="low value"), Patch(color="#d6604d", label="high value")],
              fontsize=8, frameon=False, loc="lower right")
    ax.set_title("One-at-a-time sensitivity (re-optimised at each point)", fontsize=10)
    return save_png(fig, path)


def plot_voi(frame: pd.DataFrame, x: str, path: str | Path, observations: str = "the diagnostics") -> Path:
    """Cost rate without diagnostics, with the given observations and with perfect information against ``x``.

    ``observations`` names what the POMDP observes (``"the diagnostics"``, ``"the vendor's matrix"``).

    ``frame``: :func:`analysis.sweeps.sensitivity.value_of_information` rows with one row per ``x`` value.
    """
    f = frame.sort_values(x)
    xs = f[x].to_numpy(dtype=float)
    fig = new_figure(6.4, 4.0)
    ax = fig.add_subplot()
    curves = (("g_no_diag", "no diagnostics (inspections only)", "no diagnostics"),
              ("g_pomdp", f"with {observations} (POMDP optimum)", "POMDP"),
              ("g_oracle", "perfect information", "oracle"))
    for col, label, key in curves:
        ax.plot(xs, f[col], marker="o", ms=3, label=label, color=POLICY_COLORS[key])
    ax.fill_between(xs, f["g_pomdp"], f["g_no_diag"], color=POLICY_COLORS["POMDP"], alpha=0.15,
                    label=f"value of {observations}")
    ax.fill_between(xs, f["g_oracle"], f["g_pomdp"], color="#999999", alpha=0.15, label="left to gain")
    ax.set_xlabel(x)
    ax.set_ylabel("cost rate per step")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title("Value of information", fontsize=10)
    return save_png(fig, path)


def plot_lines(
    frame: pd.DataFrame, x: str, columns: Sequence[str], path: str | Path, labels: Sequence[str] | None = None,
    err: Mapping[str, str] | None = None, xlabel: str | None = None, ylabel: str = "cost rate per step",
    title: str = "", logx: bool = False,
) -> Path:
    """Lines of ``columns`` against ``x``; ``err[col]`` names a half-width column drawn as error bars."""
    f = frame.sort_values(x)
    fig = new_figure(6.4, 4.0)
    ax = fig.add_subplot()
    for i, col in enumerate(columns):
        label = labels[i] if labels else col
        key = next((k for k in POLICY_COLORS if label.startswith(k)), None)
        color = POLICY_COLORS.get(key) if key else None
        yerr = f[err[col]] if err and col in err else None
        ax.errorbar(f[x], f[col], yerr=yerr, marker="o", ms=3, capsize=2, label=label, color=color)
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel or x)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8, frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    return save_png(fig, path)
