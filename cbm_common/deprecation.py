"""The one way to retire a name: :func:`deprecated` warns once per call site, naming what replaces it
and the release that removes it; :func:`deprecation_message` is its text, which the command line
prints as a note for a renamed option (``analysis.cli.options.renamed``).

A former name (a keyword, a policy-spec parameter, a command-line spelling) keeps working for one
release after its replacement ships, then goes. Every deprecation goes through :func:`deprecated`,
so they are found in one search and each states its removal version; the test suite fails for a
removal version the package has reached (``tests/cbm_common/test_deprecation.py``).
"""

from __future__ import annotations

import warnings

__all__ = ["CBMDeprecationWarning", "deprecated", "deprecation_message"]


class CBMDeprecationWarning(DeprecationWarning):
    """A former name of cbm-pomdp that still works until its removal version."""


def deprecation_message(old: str, new: str, removal: str) -> str:
    """``"<old> is deprecated and will be removed in cbm-pomdp <removal>: use <new>"``."""
    return f"{old} is deprecated and will be removed in cbm-pomdp {removal}: use {new}"


def deprecated(old: str, new: str, removal: str, stacklevel: int = 3) -> None:
    """Warn that ``old`` is deprecated: ``new`` replaces it, and release ``removal`` removes it.

    ``stacklevel`` 3 points at the caller of the function that calls this one (the user's code).
    """
    warnings.warn(deprecation_message(old, new, removal), CBMDeprecationWarning, stacklevel=stacklevel)
