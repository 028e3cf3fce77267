"""The inputs that several commands read: the problem of ``--config`` and the bank of ``--bank``.

Library imports sit inside the functions: commands import this module when ``cbm`` starts, and
pandas/scipy should load only when a command runs (start-up time of ``cbm --help``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["bank_note", "load_bank", "load_case", "load_problem"]


def load_problem(config: Path | None) -> Any:
    """The problem of ``--config`` (its ``[model]``/``[costs]``), or the embedded paper case."""
    from cbm_pomdp.model import CBMProblem

    return CBMProblem.paper() if config is None else CBMProblem.from_toml(config)


def load_case(config: Path | None, bank: Path | None = None) -> Any:
    """The case of ``--config`` (problem and ``[observation]``) with the bank of ``--bank`` if given
    (it overrides the config's bank); without ``--config`` the paper's case."""
    from cbm_pomdp.case import load_case as _load_case
    from cbm_pomdp.observe.bank import PosteriorBank

    return _load_case(config, None if bank is None else PosteriorBank.read(bank))


def load_bank(bank: Path | None) -> Any:
    """The bank of ``--bank``, or the embedded default bank."""
    from cbm_pomdp.observe.bank import PosteriorBank, default_bank

    return default_bank() if bank is None else PosteriorBank.read(bank)


def bank_note(bank: Any, persistent: bool) -> str:
    """One line naming the bank (and saying loudly when it is synthetic) and the sampling mode."""
    mode = "defect-persistent" if persistent else "i.i.d. given the state"
    src = bank.source or "bank"
    if bank.synthetic:
        src = "SYNTHETIC, not from the diagnostics model" + ("" if src == "synthetic" else f" ({src})")
    return f"bank: {src}, {bank.n} rows; observations {mode}"
