"""What every extra study returns: tables, figures and the report section built from them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from analysis.output.render import ReportSection
from analysis.studies.reproduce_stages import as_recordings as rec
from analysis.sweeps import decision_calls as core
from cbm_common import spawn
from cbm_pomdp import PosteriorBank
from diagnostics.predict import diagnose
from diagnostics.train import TrainConfig, fit
from simulator.config import Operation
from simulator.dataset import simulate

__all__ = ["StudyOutput", "policy_costs"]


@dataclass(frozen=True, eq=False)
class StudyOutput:
    """The result of a study: ``tables`` (DataFrames), ``figures`` (PNG paths) and report text."""

    title: str
    markdown: str
    tables: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    figures: Mapping[str, Path] = field(default_factory=dict)
    findings: Mapping[str, float] = field(default_factory=dict)

    def section(self):
        """This study as an :class:`analysis.output.render.ReportSection` (the reports' extension point)."""

        return ReportSection(title=self.title, markdown=self.markdown, tables=dict(self.tables),
                             figures=dict(self.figures))


def policy_costs(problem, bank, persistent: bool = False, tau_max: int = 30) -> dict[str, float]:
    """Exact optimised cost rate of TBR*, TBI*, CBR0, CBR1*, CBR2* (``name -> g``), via the sweep's point code."""

    return {k: core.optimised(problem, bank, k, tau_max, persistent)[1] for k in ("TBR", "TBI", "CBR0", "CBR1", "CBR2")}


def diagnostic_banks(
    noise_std: float,
    methods: tuple[str, ...] = ("mc_dropout",),
    n_train: int = 96,
    n_bank: int = 96,
    signals_per_defect: int = 3,
    duration_s: float = 0.25,
    max_epochs: int = 15,
    mc_passes: int = 20,
    n_members: int = 0,
    seed: int = 0,
) -> dict:
    """Simulate -> train the CNN -> posterior banks, at sensor noise ``noise_std`` (m/s^2), one bank per UQ method.

    A ``random`` training set of ``n_train`` signals and a held-out ``random`` bank set of ``n_bank``
    signals (``signals_per_defect`` per defect, so defect-persistent draws work) of ``duration_s`` s.
    """

    s_train, s_bank, s_fit, s_post = (int(c.generate_state(1)[0]) for c in spawn(seed, 4))
    op = Operation(duration_s=duration_s, noise_std_m_s2=float(noise_std))

    train = rec(simulate("random", n=n_train, signals_per_defect=3, operation=op, seed=s_train), "train")
    held = rec(simulate("random", n=n_bank, signals_per_defect=signals_per_defect, operation=op, seed=s_bank), "bank")
    model = fit(train, TrainConfig(seed=s_fit, max_epochs=max_epochs, patience=max(3, max_epochs // 3), device="cpu",
                                   n_threads=1, n_members=n_members))
    out = {}
    for m in methods:
        frame = diagnose(model, held, method=m, k=mc_passes, seed=s_post, device="cpu")
        out[m] = PosteriorBank.from_frame(frame, source=f"simulated, noise {noise_std:g} m/s^2, {m}")
    return out
