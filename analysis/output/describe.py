"""One-line descriptions of a problem and its observations, for command output and reports.

Library imports sit inside the functions: commands import this module when ``cbm`` starts, and
numpy should load only when a command runs (start-up time of ``cbm --help``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["bank_note", "observation_note", "problem_line"]


def bank_note(bank: Any, persistent: bool) -> str:
    """One line naming the bank (and saying loudly when it is synthetic) and the sampling mode."""
    mode = "defect-persistent" if persistent else "i.i.d. given the state"
    src = bank.source or "bank"
    if bank.synthetic:
        src = "SYNTHETIC, not from the diagnostics model" + ("" if src == "synthetic" else f" ({src})")
    return f"bank: {src}, {bank.n} rows; observations {mode}"


def _fmt_per_state(names: tuple[str, ...], values: Any) -> str:
    """``15`` when every state has the same value, else ``{new: 15, worn: 15, severe: 25}``."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    if v.size and np.all(v == v[0]):
        return f"{v[0]:g}"
    return "{" + ", ".join(f"{s}: {x:g}" for s, x in zip(names, v, strict=True)) + "}"


def problem_line(problem: Any) -> str:
    """One line naming the problem: its states, costs (per-state C_P and operating costs), inspection
    quality and objective. The paper's case keeps its short form ``paper (C_I=2, C_P=10, C_C=50)``."""
    costs = f"C_I={problem.c_i:g}, C_P={_fmt_per_state(problem.alive, problem.c_p)}, C_C={problem.c_c:g}"
    import numpy as np

    if np.any(problem.operating != 0):
        costs += f", operating={_fmt_per_state(problem.alive, problem.operating)}"
    parts = [costs]
    if not problem.is_paper_layout:
        roles = [f"{problem.states[0]} (new)", *problem.degraded, *(f"{f} (failed)" for f in problem.failed)]
        parts.insert(0, f"states {', '.join(roles)}")
    if not problem.perfect_inspection:
        det = ", ".join(f"{s}: {x:g}" for s, x in zip(problem.degraded, problem.detection[1:], strict=True))
        parts.append(f"inspection: false alarm {problem.detection[0]:g}, detection {{{det}}}")
    if problem.discount is not None:
        parts.append(f"objective: expected discounted cost, discount {problem.discount:g} per step")
    step = problem.step
    if step:
        parts.append(f"step {step}")
    return f"problem: {problem.name} ({'; '.join(parts)})"


def observation_note(case: Any, persistent: bool = False) -> str:
    """One line on the observations: the kind (bank, confusion matrix, none), the labels and what each
    label stands for. A bank-driven case of the paper's layout keeps :func:`bank_note`'s line."""
    src, bank = case.source, case.bank
    if src.kind == "bank" and case.problem.is_paper_layout:
        return bank_note(bank, persistent)
    if src.kind == "none":
        return "observations: none (no condition monitoring: time-based information only)"
    names = bank.state_names
    mapping = ", ".join(f"{lab} -> {names[int(k)]}" for lab, k in zip(bank.labels, bank.label_states, strict=True))
    if src.kind == "confusion":
        return f"observations: confusion matrix over labels {', '.join(bank.labels)} ({mapping})"
    return f"{bank_note(bank, persistent)}; labels {', '.join(bank.labels)} ({mapping})"
