"""The inputs that several commands read: the problem of ``--config`` and the bank of ``--bank``.

Library imports sit inside the functions: commands import this module when ``cbm`` starts, and
pandas/scipy should load only when a command runs (start-up time of ``cbm --help``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["load_case"]


def load_case(config: Path | None, bank: Path | None = None) -> Any:
    """The case of ``--config`` (problem and ``[observation]``) with the bank of ``--bank`` if given
    (it overrides the config's bank); without ``--config`` the paper's case."""
    from cbm_pomdp import PosteriorBank
    from cbm_pomdp import load_case as _load_case

    return _load_case(config, None if bank is None else PosteriorBank.read(bank))
