"""The figures of a probabilistic sensitivity analysis's draws (:mod:`analysis.psa.draws`): P(optimal), EVPI, CEAC.

Every function reads the draws' table (one row per draw, the columns of
:func:`analysis.psa.draws.evaluate_draw`); ``docs/psa.md`` explains how to read each figure.

P(optimal)
    Per draw, the winner among the re-optimised policies (:func:`winners`): the cheapest exact cost,
    except that the POMDP wins whenever its certified lower bound is not above the cheapest heuristic.
EVPI
    ``min_d mean_i C[i, d] - mean_i best_i`` over the fixed base-case strategies (:func:`evpi`), with
    ``best_i`` the draw's own optimum (re-optimised) or the least fixed strategy.
CEAC
    Monitoring (the best base-case condition-based policy, plus a price ``w`` per step) against no
    monitoring (the best base-case time-based policy): ``P(N_i - M_i > w)`` and the expected losses
    (:func:`ceac`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from analysis.psa.draws import CONDITION_BASED, FAMILIES, TIME_BASED, TOL, BaseCase, PSAResult
from analysis.reports.policy import steps_per_year  # the per-year convention of every report
from cbm_common import InputError

__all__ = [
    "ceac", "convergence", "draw_optimum", "evpi", "monitoring_split", "p_optimal", "p_optimal_fixed",
    "parse_wtp", "strategy_costs", "summarize", "winners",
]


def p_optimal(frame: pd.DataFrame, pomdp: bool = True) -> pd.DataFrame:
    """P(policy is cost-optimal) over the draws, re-optimised policies (``TBR*``, ..., ``POMDP``).

    The winner of a draw is the cheapest family (exact costs ``g_<family>``; ties to the first of
    :data:`FAMILIES`), except that the POMDP wins whenever its certified lower bound is not above the
    cheapest heuristic (``pomdp_lower <= min g + tol``): no heuristic is then certifiably better than
    the POMDP optimum, which is optimal within its gap. ``tie`` counts the draws the POMDP wins only by
    its gap (the heuristic costs less than the POMDP's policy, ``pomdp_lower <= min g < g_pomdp``).
    Columns: ``policy``, ``n_optimal``, ``p_optimal``, ``se`` (binomial), ``n_tie``; rows sum to 1.
    """
    win = winners(frame, pomdp)
    n = len(win)
    names = [*FAMILIES, *(["POMDP"] if pomdp else [])]
    counts = win["winner"].value_counts()
    ties = win.loc[win["tie"], "winner"].value_counts()
    rows = []
    for k in names:
        c = int(counts.get(k, 0))
        p = c / n if n else math.nan
        rows.append({"policy": k, "n_optimal": c, "p_optimal": p,
                     "se": math.sqrt(p * (1 - p) / n) if n else math.nan, "n_tie": int(ties.get(k, 0))})
    return pd.DataFrame(rows)


def winners(frame: pd.DataFrame, pomdp: bool = True) -> pd.DataFrame:
    """Per draw: ``winner`` (:func:`p_optimal`'s rule) and ``tie``."""
    g = frame[[f"g_{k}" for k in FAMILIES]].to_numpy(dtype=float)
    best = np.argmin(g, axis=1)
    gmin = g[np.arange(len(g)), best]
    win = np.array(FAMILIES, dtype=object)[best]
    tie = np.zeros(len(g), dtype=bool)
    if pomdp and "pomdp_lower" in frame:
        lo, up = frame["pomdp_lower"].to_numpy(float), frame["g_pomdp"].to_numpy(float)
        ok = np.isfinite(lo) & (lo <= gmin + TOL * np.abs(gmin))
        win = np.where(ok, "POMDP", win)
        tie = ok & (gmin < up - TOL * np.abs(up))
    return pd.DataFrame({"draw": frame["draw"].to_numpy(), "winner": win, "tie": tie})


def p_optimal_fixed(costs: pd.DataFrame) -> pd.DataFrame:
    """P(strategy is the cheapest) among the fixed strategies (columns of ``costs``; ties to the first)."""
    C = costs.to_numpy(dtype=float)
    win = np.argmin(C, axis=1)
    n = len(C)
    p = np.bincount(win, minlength=C.shape[1]) / n
    return pd.DataFrame({"strategy": list(costs.columns), "p_optimal": p,
                         "se": np.sqrt(p * (1 - p) / n), "mean_cost": C.mean(axis=0)})


def evpi(costs: pd.DataFrame, perfect: Sequence[float] | np.ndarray | None = None) -> dict[str, Any]:
    """Expected value of perfect information of a cost table (one row per draw, one column per strategy).

    The decision without information is the strategy with the least mean cost, ``d* = argmin_d
    mean_i C[i, d]`` (ties to the first column); with perfect information the draw's best,
    ``min_d C[i, d]``, or ``perfect[i]`` when given (the cost of the draw's own optimum; it must not
    exceed the row's minimum, which it replaces when lower). ``EVPI = mean_i (C[i, d*] - best_i) >= 0``
    with the standard error ``sd(loss) / sqrt(N)`` (given ``d*``).
    """
    C = costs.to_numpy(dtype=float)
    if C.ndim != 2 or C.shape[0] < 1 or C.shape[1] < 1:
        raise InputError("costs", list(C.shape), "needs at least one draw and one strategy")
    if not np.all(np.isfinite(C)):
        raise InputError("costs", "non-finite", "every strategy needs a finite cost in every draw")
    mean = C.mean(axis=0)
    d = int(np.argmin(mean))
    best = C.min(axis=1)
    if perfect is not None:
        best = np.minimum(best, np.asarray(perfect, dtype=float))
    loss = C[:, d] - best
    n = len(loss)
    return {"evpi": float(loss.mean()), "se": float(loss.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
            "decision": str(costs.columns[d]), "expected_cost": float(mean[d]),
            "expected_cost_perfect": float(best.mean()), "n": n}


def parse_wtp(spec: str) -> np.ndarray:
    """``start:stop:count`` (inclusive linspace, ``start >= 0``) as the WTP grid; InputError on ``--wtp``."""
    m = re.fullmatch(r"\s*([^:]+):([^:]+):(\d{1,7})\s*", str(spec))
    try:
        a, b, n = float(m.group(1)), float(m.group(2)), int(m.group(3))
    except (AttributeError, ValueError):
        raise InputError("--wtp", spec, "expected start:stop:count, for example 0:50:26") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a < 0 or b < a:
        raise InputError("--wtp", spec, "needs 0 <= start <= stop, both finite")
    if n < 2 or (a == b):
        raise InputError("--wtp", spec, "needs count >= 2 and start < stop")
    return np.linspace(a, b, n)


def ceac(no_monitoring: np.ndarray, monitoring: np.ndarray, wtp: np.ndarray, per_step: float = 1.0) -> pd.DataFrame:
    """The cost-effectiveness acceptability curve and the expected-loss curves of buying monitoring.

    Net benefit view with the willingness to pay ``w`` as the price per step of the monitoring
    service: strategy *monitoring* costs ``monitoring[i] + w`` in draw ``i``, *no monitoring* costs
    ``no_monitoring[i]``. With ``delta = no_monitoring - monitoring`` (the saving of monitoring before
    its price), ``p_monitoring(w) = P(delta > w)`` (ties go to no monitoring), the expected losses are
    ``loss_monitoring = E[max(0, w - delta)]`` and ``loss_no_monitoring = E[max(0, delta - w)]``, the
    *frontier* strategy is the one of least expected cost (monitoring while ``w < E[delta]``) and its
    loss is the EVPI at ``w``. ``per_step``: what a price of 1 per step adds to a cost (1 for a cost
    per step; ``1 / (1 - discount)`` for an expected discounted cost, the price paid every step); the
    losses are in the costs' unit, ``wtp`` stays a price per step.
    """
    delta = np.asarray(no_monitoring, float) - np.asarray(monitoring, float)
    w = float(per_step) * np.asarray(wtp, float)[:, None]
    d = delta[None, :]
    lm = np.maximum(0.0, w - d).mean(axis=1)
    ln = np.maximum(0.0, d - w).mean(axis=1)
    frontier = np.where(w[:, 0] < delta.mean(), "monitoring", "no monitoring")
    return pd.DataFrame({"wtp": np.asarray(wtp, float), "p_monitoring": (d > w).mean(axis=1), "loss_monitoring": lm,
                         "loss_no_monitoring": ln, "frontier": frontier, "evpi": np.minimum(lm, ln)})


def strategy_costs(frame: pd.DataFrame, base: BaseCase) -> pd.DataFrame:
    """The fixed strategies' costs per draw (columns the fixed policies' names), the EVPI decision set."""
    cols = {base.names[k]: frame[f"f_{k}"].to_numpy(float) for k in base.policies}
    if base.pomdp is not None:
        cols[base.names["POMDP"]] = frame["f_POMDP"].to_numpy(float)
    return pd.DataFrame(cols)


def draw_optimum(frame: pd.DataFrame) -> np.ndarray:
    """Per draw, the cost of its own optimum: the least of every re-optimised family and the POMDP's
    achievable cost (its upper bound)."""
    g = frame[[f"g_{k}" for k in FAMILIES]].to_numpy(float).min(axis=1)
    if "g_pomdp" in frame:
        up = frame["g_pomdp"].to_numpy(float)
        g = np.where(np.isfinite(up), np.minimum(g, up), g)
    return g


def monitoring_split(frame: pd.DataFrame, base: BaseCase) -> tuple[np.ndarray, np.ndarray, str, str]:
    """``(no_monitoring, monitoring, name_no, name_mon)``: per draw, the costs of the base-case best
    time-based policy and of the base-case best condition-based policy (the POMDP's among them)."""
    cost = {k: float(base.row[f"g_{k}"]) for k in FAMILIES}
    if base.pomdp is not None:
        cost["POMDP"] = float(base.row["g_pomdp"])
    tb = min(TIME_BASED, key=lambda k: cost[k])  # ties: the first (min keeps the first of equal keys)
    cb = min([k for k in (*CONDITION_BASED, "POMDP") if k in cost], key=lambda k: cost[k])
    names = base.names
    return (frame[f"f_{tb}"].to_numpy(float), frame[f"f_{cb}"].to_numpy(float), names[tb], names[cb])


def convergence(frame: pd.DataFrame, base: BaseCase, points: int = 50) -> pd.DataFrame:
    """The running estimates over the first ``n`` draws, at up to ``points`` values of ``n``: the EVPI
    (:func:`summarize`'s headline, with its standard error) and P(optimal) of every re-optimised policy.

    A curve still moving at ``n = N`` says that more draws are needed.
    """
    pomdp = base.pomdp is not None
    fixed, best = strategy_costs(frame, base), draw_optimum(frame)
    win = winners(frame, pomdp)["winner"].to_numpy()
    names = [*FAMILIES, *(["POMDP"] if pomdp else [])]
    rows = []
    for n in sorted({int(round(x)) for x in np.linspace(1, len(frame), min(points, len(frame)))}):
        e = evpi(fixed.iloc[:n], best[:n])
        rows.append({"n": n, "evpi": e["evpi"], "se": e["se"],
                     **{f"p_{k}": float(np.mean(win[:n] == k)) for k in names}})
    return pd.DataFrame(rows)


def summarize(result: PSAResult, wtp: np.ndarray | None = None) -> tuple[dict[str, Any], dict[str, pd.DataFrame]]:
    """``(summary, tables)`` of a PSA: P(optimal), EVPI (per step, per year when ``[model] step`` is
    stated), the CEAC over ``wtp`` (default ``0 .. 1.2 max saving``, 51 points) and the draws."""
    f, base = result.frame, result.base
    pomdp = base.pomdp is not None
    popt = p_optimal(f, pomdp)
    fixed = strategy_costs(f, base)
    e_fixed = evpi(fixed)
    e_full = evpi(fixed, draw_optimum(f))
    no_mon, mon, name_no, name_mon = monitoring_split(f, base)
    delta = no_mon - mon
    disc = result.discount
    per_step = 1.0 if disc is None else 1.0 / (1.0 - disc)
    if wtp is None:
        top = float(np.max(delta)) / per_step
        wtp = np.linspace(0.0, 1.2 * top if top > 0 else 1.0, 51)
    curve = ceac(no_mon, mon, wtp, per_step)
    spy = steps_per_year(result.step)

    def per_year(x: float) -> float | None:
        return None if spy is None else x * spy

    tuned = [k for k in FAMILIES if k not in ("CBR0", "RTF")]  # CBR0 and RTF have no parameter: as fixed
    reopt = {**{f"{k}* (re-optimised)": f[f"g_{k}"] for k in tuned},
             **({"POMDP* (re-optimised)": f["g_pomdp"]} if pomdp else {})}
    mean_cost = pd.DataFrame({
        "strategy": [*fixed.columns, *reopt],
        "kind": ["fixed"] * fixed.shape[1] + ["re-optimised"] * len(reopt),
        "mean_cost": [*fixed.mean().tolist(), *(v.mean() for v in reopt.values())],
        "sd_cost": [*fixed.std(ddof=1).tolist(), *(v.std(ddof=1) for v in reopt.values())],
    })
    mean_cost["se"] = mean_cost["sd_cost"] / math.sqrt(len(f))
    ev_rows = []
    for name, e in (("fixed strategies", e_fixed), ("re-optimised (draw's optimum)", e_full)):
        ev_rows.append({"perfect_information": name, "decision": e["decision"], "evpi_per_step": e["evpi"],
                        "se_per_step": e["se"], "evpi_per_year": per_year(e["evpi"]),
                        "se_per_year": per_year(e["se"]), "expected_cost": e["expected_cost"],
                        "expected_cost_perfect": e["expected_cost_perfect"]})
    evpi_table = pd.DataFrame(ev_rows)
    crossing = float(np.mean(delta))
    summary = {
        "n_draws": int(len(f)), "n_computed": result.n_computed, "n_reused": result.n_reused,
        "seconds": round(result.wall_time_s, 3), "seed": result.settings.seed, "pomdp": pomdp,
        "steps_per_year": spy,
        "p_optimal": {r.policy: r.p_optimal for r in popt.itertuples()},
        "p_tie": float(popt["n_tie"].sum() / len(f)),
        "evpi": {"per_step": e_full["evpi"], "se": e_full["se"], "per_year": per_year(e_full["evpi"]),
                 "decision": e_full["decision"]},
        "evpi_fixed": {"per_step": e_fixed["evpi"], "se": e_fixed["se"], "per_year": per_year(e_fixed["evpi"])},
        "base_policies": base.names,
        "objective": "average" if disc is None else f"discounted {disc:g}",
        "monitoring": {"no_monitoring": name_no, "monitoring": name_mon, "mean_saving_per_step": crossing / per_step,
                       "p_cheaper_at_zero_price": float(np.mean(delta > 0)),
                       "max_saving_per_step": float(np.max(delta)) / per_step},
        "fixed_pomdp_evaluation": "monte carlo" if pomdp else None,
    }
    pfix = p_optimal_fixed(fixed)
    summary["p_optimal_fixed"] = dict(zip(pfix["strategy"], pfix["p_optimal"].astype(float), strict=True))
    tables = {"psa_draws": f, "psa_p_optimal": popt, "psa_p_optimal_fixed": pfix, "psa_evpi": evpi_table,
              "psa_ceac": curve, "psa_mean_cost": mean_cost, "psa_convergence": convergence(f, base)}
    return summary, tables
