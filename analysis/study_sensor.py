"""Sensor quality: the cost rate of each policy as the sensor noise grows (simulator -> CNN -> bank -> policies).

For every noise level (the standard deviation of eq. (10)'s Gaussian sensor noise, m/s^2) the study
simulates a training set and a held-out set, trains the Table-2 CNN, builds the MC-dropout posterior
bank of the held-out set and computes, exactly, the optimised cost rate of TBR*, TBI*, CBR0, CBR1*
and CBR2*, the POMDP optimum (achievable upper bound) and the information bounds (no diagnostics,
full information). TBR*, TBI* and the bounds do not depend on the bank: they are the flat lines the
diagnostics-driven policies are measured against.

Reading it: uncertainty-awareness pays where ``g_CBR0 - min(g_CBR1, g_CBR2)`` is large (diagnostics
informative but imperfect); the paper's claim reverses where a diagnostics-driven policy loses to the
best time-based policy (noisy sensors: the posterior carries little information, so TBI* wins), and
the gap vanishes where diagnostics are near perfect (CBR0 is then as good as CBR1/CBR2).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._study_common import StudyOutput, diagnostic_banks, policy_costs
from cbm_common import spawn
from cbm_pomdp.model import CBMProblem

__all__ = ["run_sensor", "sensor_study"]

DEFAULT_NOISE = (0.1, 0.5, 2.0, 8.0, 32.0)
QUICK_NOISE = (0.1, 16.0)


def run_sensor(
    out_dir: str | Path,
    noise_levels: Sequence[float] = DEFAULT_NOISE,
    problem: CBMProblem | None = None,
    quick: bool = False,
    pomdp: bool = True,
    seed: int = 0,
) -> StudyOutput:
    """Run the study; table ``sensor`` (one row per noise level), figure ``sensor``."""
    from analysis import _sweep_core as core
    from analysis.sweep_plots import plot_lines
    from analysis.sweeps import SweepSettings, point_seed

    prob = problem or CBMProblem.paper()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sizes = dict(n_train=64, n_bank=64, max_epochs=4, mc_passes=10) if quick else dict(
        n_train=160, n_bank=160, max_epochs=25, mc_passes=30)
    settings = SweepSettings(pomdp_gap=0.05 if quick else 0.01)
    rows = []
    for k, (noise, ss) in enumerate(zip(noise_levels, spawn(seed, len(noise_levels)), strict=True)):
        bank = diagnostic_banks(noise, seed=int(ss.generate_state(1)[0]), **sizes)["mc_dropout"]
        g = policy_costs(prob, bank)
        row = {"noise_std": float(noise), "accuracy": float(np.mean(bank.argmax() == bank.states)),
               **{f"g_{p}": v for p, v in g.items()}}
        row["g_oracle"], row["g_no_diag"] = core.information_bounds(prob, bank, settings, None)
        row["g_pomdp"] = np.nan
        if pomdp:
            row["g_pomdp"] = float(core.pomdp(prob, bank, settings, point_seed(seed, k)).upper)
        rows.append(row)
    frame = pd.DataFrame(rows)
    frame["uq_gain"] = frame["g_CBR0"] - frame[["g_CBR1", "g_CBR2"]].min(axis=1)
    frame["best_time_based"] = frame[["g_TBR", "g_TBI"]].min(axis=1)
    frame["cbr_minus_time_based"] = frame[["g_CBR1", "g_CBR2"]].min(axis=1) - frame["best_time_based"]
    cols = ["g_TBI", "g_CBR0", "g_CBR1", "g_CBR2", "g_pomdp", "g_no_diag", "g_oracle"]
    labels = ["TBI*", "CBR0 (point estimate)", "CBR1*", "CBR2*", "POMDP", "no diagnostics", "oracle"]
    if not pomdp:
        cols, labels = cols[:4] + cols[5:], labels[:4] + labels[5:]
    fig = plot_lines(frame, "noise_std", cols, out / "sensor.png", labels=labels, xlabel="sensor noise std (m/s^2)",
                     title="Cost rate against sensor noise (each policy re-optimised)", logx=True)
    pays = frame.loc[frame["uq_gain"].idxmax()]
    rev = frame[frame["cbr_minus_time_based"] > 1e-9]
    text = (
        f"Noise levels {', '.join(f'{x:g}' for x in frame['noise_std'])} m/s^2 (CNN accuracy "
        f"{', '.join(f'{a:.2f}' for a in frame['accuracy'])}). Uncertainty-awareness (best of CBR1*/CBR2* against "
        f"the point-estimate CBR0) pays most at noise {pays['noise_std']:g}: {pays['uq_gain']:.3f} per step. "
        + (f"The paper's claim reverses at noise {', '.join(f'{x:g}' for x in rev['noise_std'])}: the best "
           "posterior-threshold policy is then dearer than the best time-based policy."
           if len(rev) else "In this range the best posterior-threshold policy never loses to the time-based ones.")
        + (" Sizes are the --quick ones (few signals and epochs): the numbers are indicative only." if quick else "")
    )
    return StudyOutput("Sensor quality: cost against sensor noise", text, {"sensor": frame}, {"sensor": fig},
                       {"max_uq_gain": float(pays["uq_gain"]), "n_reversed": float(len(rev))})


def sensor_study(ctx):
    """``cbm reproduce`` extra study (``StudyContext`` -> ``ReportSection``); quick sizes under a quick run."""
    quick = ctx.config.name != "default"
    return run_sensor(ctx.work_dir, QUICK_NOISE if quick else DEFAULT_NOISE, ctx.problem, quick=quick,
                      seed=ctx.seed).section()
