"""Sensitivity of the maintenance decision: one-at-a-time tornado data, winner maps, value of information.

All three read the rows that :func:`analysis.sweeps.grid.evaluate_point` produces (one row per problem:
the optimised cost rate ``g_<policy>`` of every policy, ``g_pomdp`` with its bounds, ``g_oracle`` and
``g_no_diag``), so they work on a sweep store as well as on the points computed here.

Tornado (one-at-a-time)
    Every parameter of the problem (:func:`~analysis.sweeps.grid.parameter_names`: the paper's
    :data:`~analysis.sweeps.grid.PARAMETERS`, or a general config's costs, ``P[from][to]`` entries, detection
    probabilities and discount) is moved to a low and a high value with all others at the base
    problem (costs by a factor ``1 -+ rel``; probabilities by the same factor, clipped so that each
    row of P stays valid), the point is re-optimised, and the metric's swing
    ``|g_high - g_low|`` ranks the parameters. The re-optimisation matters: the tornado shows how
    the *optimal* cost moves, not a fixed policy's.
Winner map
    Over two swept axes, the policy with the lowest optimised cost rate among the heuristics
    (``TBR*``, ``TBI*``, ``CBR0``, ``CBR1*``, ``CBR2*``) at every grid point; ties go to the earlier
    one in that order.
Value of information
    ``g_no_diag``: the optimum when the state is seen only through inspections (no diagnostics);
    ``g_pomdp``: the optimum with the CNN diagnostics (the POMDP policy's achievable cost, the upper
    bound); ``g_oracle``: perfect information. ``voi_diag = g_no_diag - g_pomdp`` is what the
    diagnostics are worth per step, ``evpi = g_no_diag - g_oracle`` what perfect information would be
    worth, and ``voi_share = voi_diag / evpi`` the part of it the diagnostics capture.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.render import ReportSection
from analysis.sweeps.figures import plot_tornado, plot_voi, plot_winner_map
from analysis.sweeps.grid import (
    HEURISTICS,
    PARAMETERS,
    ROW_COLUMNS,
    _entry,
    apply_params,
    check_parameter,
    param_values,
    parameter_names,
    sweep_points,
)
from cbm_common import InputError
from cbm_pomdp import CBMProblem, PosteriorBank

__all__ = [
    "HEURISTICS",
    "run_tornado",
    "sweep_section",
    "tornado",
    "tornado_points",
    "TIE",
    "value_of_information",
    "winner_map",
]


def tornado_points(
    problem: CBMProblem, rel: float = 0.5, parameters: Sequence[str] | None = None
) -> pd.DataFrame:
    """The points of a one-at-a-time design: the base, then a low and a high point per parameter.

    ``parameters`` (default: :func:`~analysis.sweeps.grid.parameter_names` of ``problem``) are moved by ``-rel`` and
    ``+rel`` of their base value; a parameter whose low and high values coincide (a base value of 0,
    or a probability clipped at its bound on both sides) has no range and gets no points.

    Returns
    -------
    DataFrame
        Columns ``point_id``, ``parameter`` (``"base"`` for the base), ``side`` (``base``, ``low``,
        ``high``), ``value`` (the parameter's value there) and one column per parameter.
    """

    if not 0 < rel < 1:
        raise InputError("rel", rel, "must lie in (0, 1)")
    defaults = parameter_names(problem)
    names = list(parameters or defaults)
    for n in names:
        if n not in defaults:
            check_parameter(problem, n)
    base = param_values(problem, list(dict.fromkeys([*defaults, *names])))
    rows: list[dict[str, Any]] = [{"parameter": "base", "side": "base", "value": np.nan, **base}]
    for n in names:
        values = {side: base[n] * factor for side, factor in (("low", 1 - rel), ("high", 1 + rel))}
        values = {side: _clip(problem, n, v) for side, v in values.items()}
        if values["low"] == values["high"]:  # a base value of 0 (or a clipped probability) has no range: no bar
            continue
        for side, v in values.items():
            apply_params(problem, {n: v})  # validates
            rows.append({"parameter": n, "side": side, "value": v, **{**base, n: v}})
    frame = pd.DataFrame(rows)
    frame.insert(0, "point_id", np.arange(len(frame), dtype=np.int64))
    return frame


def _clip(problem: CBMProblem, name: str, v: float) -> float:
    """Keep a moved parameter valid: costs as they are; a transition entry inside its row (the
    paper's onsets leave p_HH >= 0.01, its failures stay in [1e-3, 0.99]; a general entry leaves its
    self-loop >= 0.01); detection and false-alarm probabilities in [0, 1]; a discount below 0.999."""

    if name in ("p_HO", "p_HI", "p_HB", "p_OF", "p_IF", "p_BF") and problem.is_paper_layout:
        base = param_values(problem, PARAMETERS)
        if name in ("p_HO", "p_HI", "p_HB"):
            others = sum(base[k] for k in ("p_HO", "p_HI", "p_HB") if k != name)
            return float(np.clip(v, 1e-4, 0.99 - others))
        return float(np.clip(v, 1e-3, 0.99))
    ij = _entry(problem, name)
    if ij is not None:
        i, j = ij
        others = float(np.delete(problem.transition[i], [i, j]).sum())
        return float(np.clip(v, 1e-4, 0.99 - others))
    if name == "false_alarm" or name.startswith("detection"):
        return float(np.clip(v, 0.0, 1.0))
    if name == "discount":
        return float(np.clip(v, 1e-3, 0.999))
    return float(v)


def tornado(points: pd.DataFrame, results: pd.DataFrame, metric: str = "auto") -> pd.DataFrame:
    """Tornado data: one row per parameter, sorted by swing (largest first).

    Parameters
    ----------
    points:
        From :func:`tornado_points`.
    results:
        The rows of :func:`analysis.sweeps.grid.evaluate_point` for those points (joined on ``point_id``).
    metric:
        The column whose change is shown; ``"auto"``: the POMDP optimum's achievable cost rate
        ``g_pomdp`` when every point has one, otherwise the best heuristic's ``g_best_heuristic``.

    Returns
    -------
    DataFrame
        ``parameter, low, high, base_value, g_low, g_high, g_base, swing, winner_low, winner_high``.
    """
    if metric == "auto":
        ok = "g_pomdp" in results.columns and bool(results["g_pomdp"].notna().all())
        metric = "g_pomdp" if ok else "g_best_heuristic"
    if metric not in results.columns:
        raise InputError("metric", metric, f"not a result column (have {', '.join(map(str, results.columns))})")
    merged = points[["point_id", "parameter", "side", "value"]].merge(
        results[["point_id", metric, "best_heuristic"]], on="point_id", how="inner"
    )
    base = merged[merged["side"] == "base"]
    if base.empty:
        raise InputError("points", "base", "the base point has no result")
    g_base = float(base[metric].iloc[0])

    rows = []
    for name, grp in merged[merged["side"] != "base"].groupby("parameter", sort=False):
        lo, hi = grp[grp["side"] == "low"].iloc[0], grp[grp["side"] == "high"].iloc[0]
        rows.append({
            "parameter": name, "low": float(lo["value"]), "high": float(hi["value"]),
            "g_low": float(lo[metric]), "g_high": float(hi[metric]), "g_base": g_base,
            "swing": abs(float(hi[metric]) - float(lo[metric])),
            "winner_low": lo["best_heuristic"], "winner_high": hi["best_heuristic"], "metric": metric,
        })
    frame = pd.DataFrame(rows)
    order = {n: i for i, n in enumerate(points["parameter"].drop_duplicates())}  # the points' order
    frame["_o"] = frame["parameter"].map(order)
    frame = frame.sort_values(["swing", "_o"], ascending=[False, True], kind="stable").drop(columns="_o")
    return frame.reset_index(drop=True)


#: Cell label of a grid point whose best heuristic lies inside the POMDP solver's certified bracket.
TIE = "tie"


def winner_map(frame: pd.DataFrame, x: str, y: str, candidates: Sequence[str] = HEURISTICS
               ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The winner at every ``(y, x)`` grid point, the POMDP optimum included, and its margin.

    Per point, ``h`` is the cheapest heuristic (exact cost rate ``g_h``) and the POMDP has an
    achievable cost ``g_pomdp`` and a certified lower bound ``pomdp_lower`` on every policy's cost:

    * ``g_pomdp < g_h``: the POMDP policy wins (its cost is achieved), margin ``(g_h - g_pomdp) / g_h``;
    * ``g_h <= pomdp_lower``: ``h`` is certified optimal (nothing can be cheaper), margin to the next
      cheapest heuristic or the POMDP;
    * otherwise ``h``'s cost lies inside the solver's bracket: neither is certified better, the cell is a
      :data:`TIE` (margin ``nan``);
    * without a POMDP result, ``h`` wins with the margin to the next heuristic.

    Other swept parameters must be constant in ``frame`` (filter the sweep first). Returns
    ``(labels, margins)``, both indexed by ``y`` with columns ``x``.
    """
    for axis in (x, y):
        if axis not in frame.columns:
            raise InputError("axis", axis, "not a column of the sweep")
    cols = [f"g_{c}" for c in candidates]
    missing = [c for c in cols if c not in frame.columns]
    if missing:
        raise InputError("candidates", missing, "no such result columns")
    if frame.duplicated([x, y]).any():
        raise InputError("frame", f"{x}, {y}", "more than one row per grid point: fix the other parameters first")
    g = np.where(np.isnan(frame[cols].to_numpy(dtype=float)), np.inf, frame[cols].to_numpy(dtype=float))
    order = np.argsort(g, axis=1, kind="stable")
    rows = np.arange(len(frame))
    g_h, g_next = g[rows, order[:, 0]], (g[rows, order[:, 1]] if g.shape[1] > 1 else np.full(len(g), np.inf))
    names = np.asarray(candidates, dtype=object)[order[:, 0]]
    nan = np.full(len(frame), np.nan)
    g_p = frame["g_pomdp"].to_numpy(dtype=float) if "g_pomdp" in frame.columns else nan
    lo_p = frame["pomdp_lower"].to_numpy(dtype=float) if "pomdp_lower" in frame.columns else nan
    has_p = np.isfinite(g_p)
    pomdp_wins = has_p & (g_p < g_h)
    certified_h = ~has_p | (np.isfinite(lo_p) & (g_h <= lo_p))
    labels = np.where(pomdp_wins, "POMDP", np.where(certified_h, names, TIE))
    with np.errstate(divide="ignore", invalid="ignore"):
        runner_up = np.where(has_p, np.minimum(g_next, np.where(has_p, g_p, np.inf)), g_next)
        margin = np.where(pomdp_wins, (g_h - g_p) / g_h,
                          np.where(certified_h, (runner_up - g_h) / g_h, np.nan))
    margin = np.where(np.isfinite(margin), margin, np.nan)
    tab = pd.DataFrame({x: frame[x].to_numpy(), y: frame[y].to_numpy(), "winner": labels, "margin": margin})
    return (tab.pivot(index=y, columns=x, values="winner").sort_index().sort_index(axis=1),
            tab.pivot(index=y, columns=x, values="margin").sort_index().sort_index(axis=1))


def value_of_information(frame: pd.DataFrame) -> pd.DataFrame:
    """Per row: ``g_no_diag``, ``g_pomdp``, ``g_oracle``, ``voi_diag``, ``evpi`` and ``voi_share``.

    The parameter columns of ``frame`` (those before the result columns) are kept.
    """

    need = ["g_no_diag", "g_pomdp", "g_oracle"]
    missing = [c for c in need if c not in frame.columns]
    if missing:
        raise InputError("frame", missing, "missing value-of-information columns")
    results = set(ROW_COLUMNS) - set(PARAMETERS)
    keep = [c for c in frame.columns if c not in results and c not in ("parameter", "side", "value")]
    out = frame[keep + need].copy()
    out["voi_diag"] = out["g_no_diag"] - out["g_pomdp"]
    out["evpi"] = out["g_no_diag"] - out["g_oracle"]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["voi_share"] = np.where(out["evpi"] > 1e-12, out["voi_diag"] / out["evpi"], np.nan)
    return out


def run_tornado(
    problem: CBMProblem,
    bank: PosteriorBank,
    rel: float = 0.5,
    parameters: Sequence[str] | None = None,
    metric: str = "auto",
    store: str | Path | None = None,
    **run_options: Any,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Compute a tornado around ``problem``: ``(tornado frame, the raw point rows)``.

    ``run_options`` go to :func:`analysis.sweeps.grid.sweep_points` (settings, workers, scheduler,
    progress, ...); with ``store`` the points are kept resumably like any sweep.
    """

    points = tornado_points(problem, rel, parameters)
    res = sweep_points(points, problem=problem, bank=bank, store=store, label="tornado", **run_options)
    return tornado(points, res.frame, metric), res.frame



def sweep_section(
    frame: pd.DataFrame,
    axes: Sequence[str],
    fig_dir: str | Path,
    tornado_frame: pd.DataFrame | None = None,
    settings: Any = None,
    bank: PosteriorBank | None = None,
    base: dict[str, float] | None = None,
):
    """A report section (:class:`analysis.output.render.ReportSection`) for a sweep: winner map, VOI, tornado.

    ``axes`` are the swept parameter names in grid order; the heatmap uses the first two with more
    than one value and the VOI plot the first. The other axes are held at the grid value closest to
    ``base`` (the base problem's parameters, :func:`analysis.sweeps.grid.param_values`), or at their
    middle value without ``base``.
    """

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    varying = [a for a in axes if frame[a].nunique() > 1]
    figures, tables, text = {}, {"sweep": frame}, []
    shown = [c for c in (*axes, "winner", "best_heuristic", "g_best_heuristic", "g_pomdp", "pomdp_lower",
                         "pomdp_rel_gap", "g_oracle", "g_no_diag") if c in frame.columns]
    display = {"sweep": frame[shown]}  # the full table (every policy's parameter and cost) is in the files
    captions = {"sweep": "Every grid point: the winner, the best heuristic, the POMDP optimum with its certified "
                         "lower bound, the oracle and no-diagnostics costs (tables/sweep.csv and .parquet also hold "
                         "each heuristic's optimised parameter param_<policy> and cost rate g_<policy>)"}
    n = len(frame)
    counts = frame["winner"].value_counts()
    text.append(f"{n} grid points over {', '.join(axes) or 'no axis'}. Winner counts (POMDP included): "
                + ", ".join(f"{k} {v}" for k, v in counts.items()) + ".")
    if bank is not None:
        text.append(f"Posterior bank: {bank.source or 'given'}" + (" (**synthetic**)." if bank.synthetic else "."))
    if settings is not None:
        text.append(f"POMDP per point: point-based solver stopped at a relative gap of {settings.rel_gap:g} or "
                    f"{settings.time_limit:g} s (a sweep-sized setting; `g_pomdp` is the achievable "
                    "upper bound and `pomdp_lower` the certified lower bound of each point).")
    if len(varying) >= 2:
        x, y = varying[0], varying[1]
        sub = _fix_others(frame, axes, (x, y), base)
        win, margin = winner_map(sub, x, y)
        figures["sweep_winner_map"] = plot_winner_map(win, fig_dir / "sweep_winner_map.png", margin)
        tables["sweep_winner_map"] = _winner_table(win)
        captions["sweep_winner_map"] = f"Winning policy (the POMDP optimum included) at each grid point of {x} and {y}"
        fixed = ", ".join(f"{a} = {sub[a].iloc[0]:g}" for a in axes if a not in (x, y))
        n_tie = int((win.to_numpy() == TIE).sum())
        text.append(f"The heatmap shows the winning policy over {x} and {y}"
                    + (f" ({fixed})" if fixed else "") + ", the POMDP optimum included; the cell text is the winner's "
                    "margin over the next best policy in percent. A cell marked 'tie' has its best heuristic inside "
                    "the POMDP solver's certified bracket: neither is certified cheaper"
                    + (f" ({n_tie} such cells)." if n_tie else "."))
    if varying:
        x = varying[0]
        sub = _fix_others(frame, axes, (x,), base)
        voi = value_of_information(sub)
        tables["sweep_voi"] = voi
        captions["sweep_voi"] = (f"Value of information along {x}: voi_diag = g_no_diag - g_pomdp, "
                                 "evpi = g_no_diag - g_oracle, voi_share = voi_diag / evpi")
        if voi[["g_no_diag", "g_pomdp"]].notna().all(axis=None):
            seen = "a synthetic posterior bank" if bank is not None and bank.synthetic else "the diagnostics"
            figures["sweep_voi"] = plot_voi(voi, x, fig_dir / "sweep_voi.png", observations=seen)
            share = voi["voi_share"]
            fixed = ", ".join(f"{a} = {sub[a].iloc[0]:g}" for a in axes if a != x)
            where = f"{x} ({fixed})" if fixed else x
            lo, hi = round(100 * share.min()), round(100 * share.max())
            text.append(f"Value of information along {where}: the diagnostics capture "
                        f"{lo if lo == hi else f'{lo}-{hi}'} % of what perfect information would be worth.")
    if tornado_frame is not None and len(tornado_frame):
        label = {"g_pomdp": "POMDP optimum", "g_best_heuristic": "best heuristic"}.get(
            str(tornado_frame["metric"].iloc[0]), "cost rate")
        figures["sweep_tornado"] = plot_tornado(tornado_frame, fig_dir / "sweep_tornado.png", f"{label} cost rate")
        tables["sweep_tornado"] = tornado_frame
        captions["sweep_tornado"] = (f"One-at-a-time sensitivity of the {label} cost rate: each parameter at its low "
                                     "and high value, all others at the base problem")
        top = tornado_frame.iloc[0]
        text.append(f"Tornado (one at a time, re-optimised): {top['parameter']} moves the optimum most "
                    f"({top['g_low']:.3f} to {top['g_high']:.3f}).")
    return ReportSection(title="Cost sensitivity sweep", markdown="\n\n".join(text), tables=tables, figures=figures,
                         display=display, captions=captions)


def _winner_table(win: pd.DataFrame) -> pd.DataFrame:
    """The winner map as a flat table: first column the row axis, then one ``<x>=<value>`` column per x."""
    x, y = win.columns.name, win.index.name
    flat = win.rename(columns=lambda v: f"{x}={v:g}").reset_index()
    flat.columns.name = None
    return flat.rename(columns={y: str(y)})


def _fix_others(frame: pd.DataFrame, axes: Sequence[str], keep: Sequence[str], base: dict | None) -> pd.DataFrame:
    sub = frame
    for a in axes:
        if a not in keep:
            values = np.sort(sub[a].unique())
            # closest to the base value, ties to the larger one
            if base and a in base:
                v = values[np.argmin(np.abs(values - base[a]) - 1e-9 * values)]
            else:
                v = values[len(values) // 2]
            sub = sub[sub[a] == v]
    return sub

