"""The installed package's version, as reports, summaries and ``cbm --version`` state it."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["package_version"]


def package_version() -> str:
    """``cbm-pomdp``'s version; ``"0+unknown"`` when running from a source tree without installation."""
    try:
        return version("cbm-pomdp")
    except PackageNotFoundError:
        return "0+unknown"
