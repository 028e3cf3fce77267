"""Sensor quality: the cost rate of each policy as the sensor noise grows (simulator -> CNN -> bank -> policies).

For every noise level (the standard deviation of eq. (10)'s Gaussian sensor noise, m/s^2) the study
simulates a training set and a held-out set, trains the Table-2 CNN, builds the MC-dropout posterior
bank of the held-out set and computes, exactly, the optimised cost rate of TBR*, TBI*, CBR0, CBR1*
and CBR2*, the POMDP optimum (achievable upper bound) and the information bounds (no diagnostics,
full information). TBR*, TBI* and the bounds do not depend on the bank: they are the flat lines the
diagnostics-driven policies are measured against.

Reading it: uncertainty-awareness pays where ``uq_gain = g_CBR0 - min(g_CBR1, g_CBR2)`` is large;
the paper's claim that point-estimate diagnostics (CBR0) cost more than time-based maintenance
reverses where ``cbr0_minus_time_based < 0``; the diagnostics stop paying for themselves where even
the best threshold policy loses to TBI* (``cbr_minus_time_based > 0``). Every level uses the same
seed (same operating draws, defects and network initialisation), so the levels differ by the noise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.studies.common import StudyOutput, diagnostic_banks, policy_costs
from analysis.sweeps import decision_calls as core
from analysis.sweeps.figures import plot_lines
from analysis.sweeps.grid import SweepSettings, point_seed
from cbm_pomdp import CBMProblem, PosteriorBank

__all__ = ["run_sensor", "sensor_study"]

DEFAULT_NOISE = (0.5, 8.0, 64.0, 256.0, 1024.0, 4096.0)
QUICK_NOISE = (0.5, 1024.0)


def run_sensor(
    out_dir: str | Path,
    noise_levels: Sequence[float] = DEFAULT_NOISE,
    problem: CBMProblem | None = None,
    quick: bool = False,
    pomdp: bool = True,
    seed: int = 0,
    banks: Mapping[float, PosteriorBank] | None = None,
) -> StudyOutput:
    """Run the study; table ``sensor`` (one row per noise level), figure ``sensor``.

    ``banks`` (``noise -> bank``) replaces the simulate-train-diagnose pipeline by given banks (tests,
    or banks built elsewhere); ``noise_levels`` is then ignored.
    """

    prob = problem or CBMProblem.paper()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sizes = dict(n_train=64, n_bank=64, max_epochs=4, mc_passes=10) if quick else dict(
        n_train=160, n_bank=160, max_epochs=25, mc_passes=30)
    settings = SweepSettings(rel_gap=0.05 if quick else 0.01)
    rows = []
    levels = list(banks) if banks is not None else list(noise_levels)
    for k, noise in enumerate(levels):
        # the same seed at every level: the same operating draws, defects and network initialisation,
        # so that the levels differ by the sensor noise only (common random numbers)
        bank = banks[noise] if banks is not None else diagnostic_banks(noise, seed=seed, **sizes)["mc_dropout"]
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
    frame["cbr0_minus_time_based"] = frame["g_CBR0"] - frame["best_time_based"]
    frame["cbr_minus_time_based"] = frame[["g_CBR1", "g_CBR2"]].min(axis=1) - frame["best_time_based"]
    cols = ["g_TBI", "g_CBR0", "g_CBR1", "g_CBR2", "g_pomdp", "g_no_diag", "g_oracle"]
    labels = ["TBI*", "CBR0 (point estimate)", "CBR1*", "CBR2*", "POMDP", "no diagnostics", "oracle"]
    if not pomdp:
        cols, labels = cols[:4] + cols[5:], labels[:4] + labels[5:]
    fig = plot_lines(frame, "noise_std", cols, out / "sensor.png", labels=labels, xlabel="sensor noise std (m/s^2)",
                     title="Cost rate against sensor noise (each policy re-optimised)", logx=True)
    pays = frame.loc[frame["uq_gain"].idxmax()]
    cbr0_wins = frame[frame["cbr0_minus_time_based"] < -1e-9]["noise_std"]
    # "no longer pays": the best threshold policy is within 1 % of the best time-based one, or dearer
    # (finite banks leave some spurious information even in pure noise, worth a few 0.1 %)
    lost = frame[frame["cbr_minus_time_based"] > -0.01 * frame["best_time_based"]]["noise_std"]
    lv = lambda v: ", ".join(f"{x:g}" for x in v)  # noqa: E731
    text = (
        f"Noise levels {lv(frame['noise_std'])} m/s^2 (same signals, defects and network initialisation at every "
        f"level; CNN accuracy {', '.join(f'{a:.2f}' for a in frame['accuracy'])}). "
        f"Uncertainty-awareness (best of CBR1*/CBR2* against the point-estimate CBR0) pays most at noise "
        f"{pays['noise_std']:g}: {pays['uq_gain']:.3f} per step ({100 * pays['uq_gain'] / pays['g_CBR0']:.1f} % of "
        "CBR0's cost). "
        + (f"The paper's first claim (point-estimate CBR0 costs more than time-based maintenance) reverses at noise "
           f"{lv(cbr0_wins)}: CBR0 is cheaper than TBR* and TBI* there. " if len(cbr0_wins) else
           "CBR0 never beats the best time-based policy here, as in the paper. ")
        + (f"At noise {lv(lost)} even the best posterior-threshold policy is no better than TBI* (within 1 %): the "
           "diagnostics no longer pay for themselves. " if len(lost) else
           "The best posterior-threshold policy beats TBI* at every level tested. ")
        + "`g_pomdp` is the solver's achievable cost under the observation model estimated from the bank; with a "
        "small bank that model keeps some spurious information, so at pure-noise levels it can sit a little "
        "below the no-diagnostics optimum."
        + (" Sizes are the --quick ones (few signals and epochs): the numbers are indicative only." if quick else "")
    )
    findings = {"max_uq_gain": float(pays["uq_gain"]), "n_cbr0_beats_time_based": float(len(cbr0_wins)),
                "n_diagnostics_lose": float(len(lost))}
    return StudyOutput("Sensor quality: cost against sensor noise", text, {"sensor": frame}, {"sensor": fig}, findings)


def sensor_study(ctx):
    """``cbm reproduce`` extra study (``StudyContext`` -> ``ReportSection``); quick sizes under a quick run."""
    quick = ctx.config.name != "default"
    return run_sensor(ctx.work_dir, QUICK_NOISE if quick else DEFAULT_NOISE, ctx.problem, quick=quick,
                      seed=ctx.seed).section()
