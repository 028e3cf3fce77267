"""Several policies side by side: one table row per policy, exact or Monte Carlo.

The one entry point that ``cbm evaluate``, the reports and the studies share; the figures come from
:func:`~cbm_pomdp.evaluation.exact.evaluate_exact` or :func:`~cbm_pomdp.evaluation.montecarlo.evaluate_mc`.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from cbm_common import InputError
from cbm_pomdp.evaluation.exact import Evaluation, bound_bank, evaluate_exact
from cbm_pomdp.evaluation.montecarlo import DEFAULT_CYCLES, evaluate_mc
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import PosteriorBank

__all__ = ["evaluate", "evaluate_policies"]


def evaluate_policies(
    problem: CBMProblem,
    policies: list,
    bank: PosteriorBank | None = None,
    method: str = "exact",
    persistent: bool = False,
    cycles: int = DEFAULT_CYCLES,
    seed: Any = 0,
    progress: bool = False,
) -> list[Evaluation]:
    """One result per policy: an :class:`Evaluation` (``method="exact"``) or an
    :class:`~cbm_pomdp.evaluation.montecarlo.MCEvaluation` (``"mc"``).

    Monte Carlo uses common random numbers: the same ``seed`` gives every policy the same cycles. A
    policy that still needs solving (the spec ``pomdp`` without ``file=``: it has ``resolve``) is solved
    for ``problem`` and ``bank`` first. Any problem: the bank is bound to it
    (:func:`~cbm_pomdp.evaluation.exact.bound_bank`); ``bank=None`` is the embedded default bank, which
    covers the paper's states (for another problem only the policies that ignore the posterior run
    without a bank).
    """
    m = str(method).strip().lower()
    if m not in ("exact", "mc"):
        raise InputError("method", method, "must be 'exact' or 'mc'")
    if bank is not None or problem.is_paper_layout:
        bank = bound_bank(problem, bank)
        if persistent:
            bank.require_defects()
    policies = [p.resolve(problem, bank) if hasattr(p, "resolve") else p for p in policies]
    if m == "exact":
        return [evaluate_exact(problem, p, bank, persistent) for p in policies]
    return [evaluate_mc(problem, p, bank, cycles=cycles, seed=seed, persistent=persistent, progress=progress)
            for p in policies]


def evaluate(
    problem: CBMProblem,
    policies: list,
    bank: PosteriorBank | None = None,
    method: str = "exact",
    persistent: bool = False,
    **mc_options: Any,
) -> pd.DataFrame:
    """Evaluate several policies (:func:`evaluate_policies`); one row per policy with the columns of ``to_dict``.

    ``method="mc"`` (``mc_options``: ``cycles``, ``seed``, ``progress``) replaces ``cost_rate_ci95`` by
    ``cost_rate_lo``, ``cost_rate_hi`` and ``cost_rate_half_width``.
    """
    rows = []
    for ev in evaluate_policies(problem, policies, bank, method, persistent, **mc_options):
        d = ev.to_dict()
        if "cost_rate_ci95" in d:
            d.pop("cost_rate_ci95")
            d["cost_rate_lo"], d["cost_rate_hi"] = ev.cost_rate_ci95
            d["cost_rate_half_width"] = ev.cost_rate_half_width
        rows.append(d)
    return pd.DataFrame(rows)
