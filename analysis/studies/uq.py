"""UQ method against maintenance cost: MC dropout, temperature scaling, the deep ensemble (and no UQ).

One simulated training set and one held-out set; one CNN (with ``n_members`` extra ensemble
members). Each UQ method turns the held-out set into a posterior bank; on each bank the threshold
policies are re-optimised and the POMDP is solved. Calibration metrics (NLL, Brier, ECE) sit beside
the costs, so the table shows whether better calibration buys cheaper maintenance. ``deterministic``
is the plain softmax (no UQ), the baseline.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.studies.common import StudyOutput, diagnostic_banks, policy_costs
from analysis.sweeps import decision_calls as core
from analysis.sweeps.figures import POLICY_COLORS, new_figure, save_png
from analysis.sweeps.grid import SweepSettings, point_seed
from cbm_pomdp import CBMProblem, PosteriorBank
from diagnostics.calibration import calibration_report

__all__ = ["METHODS", "run_uq", "uq_study"]

METHODS = ("deterministic", "mc_dropout", "temperature", "ensemble")


def run_uq(
    out_dir: str | Path, problem: CBMProblem | None = None, noise_std: float = 0.5, quick: bool = False,
    pomdp: bool = True, seed: int = 0, banks: Mapping[str, PosteriorBank] | None = None,
) -> StudyOutput:
    """Run the study; table ``uq`` (one row per method), figure ``uq``.

    ``banks`` (``method -> bank``) replaces the simulate-train-diagnose pipeline by given banks.
    """

    prob = problem or CBMProblem.paper()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sizes = dict(n_train=64, n_bank=64, max_epochs=4, mc_passes=10, n_members=2) if quick else dict(
        n_train=160, n_bank=160, max_epochs=25, mc_passes=30, n_members=4)
    if banks is None:
        banks = diagnostic_banks(noise_std, METHODS, seed=seed, **sizes)
    settings = SweepSettings(rel_gap=0.05 if quick else 0.01)
    rows = []
    for k, (m, bank) in enumerate(banks.items()):
        rep = calibration_report(bank.probs, bank.states)
        row = {"method": m, **{x: float(rep.get(x, np.nan)) for x in ("accuracy", "nll", "brier", "ece")}}
        row.update({f"g_{p}": v for p, v in policy_costs(prob, bank).items()})
        row["g_pomdp"] = float(core.pomdp(prob, bank, settings, point_seed(seed, k)).upper) if pomdp else np.nan
        rows.append(row)
    frame = pd.DataFrame(rows)
    fig = new_figure(6.4, 3.8)
    ax = fig.add_subplot()
    x = np.arange(len(frame))
    cols = ["g_CBR0", "g_CBR1", "g_CBR2", "g_pomdp"]
    for j, c in enumerate(cols):
        name = c[2:].upper() if c != "g_pomdp" else "POMDP"
        ax.bar(x + (j - 1.5) * 0.2, frame[c], 0.2, label=name, color=POLICY_COLORS[name])
    ax.set_xticks(x, frame["method"])
    ax.set_ylabel("optimised cost rate per step")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(f"Maintenance cost by UQ method (sensor noise {noise_std:g} m/s^2)", fontsize=10)
    fig_path = save_png(fig, out / "uq.png")
    key = "g_pomdp" if pomdp else "g_CBR2"
    best = frame.loc[frame[key].idxmin()]
    text = (f"Lowest {'POMDP' if pomdp else 'CBR2*'} cost with {best['method']} ({best[key]:.4f}); range over the "
            f"methods {frame[key].min():.4f}-{frame[key].max():.4f}. ECE: "
            + ", ".join(f"{r.method} {r.ece:.3f}" for r in frame.itertuples()) + "."
            + (" --quick sizes: indicative only." if quick else ""))
    return StudyOutput("UQ method against maintenance cost", text, {"uq": frame}, {"uq": fig_path},
                       {"best": float(best[key])})


def uq_study(ctx):
    """``cbm reproduce`` extra study (``StudyContext`` -> ``ReportSection``)."""
    return run_uq(ctx.work_dir, ctx.problem, quick=ctx.config.name != "default", seed=ctx.seed).section()
