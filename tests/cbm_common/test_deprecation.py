"""Deprecations: one helper, a removal version on each, none past its removal."""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import pytest
from packaging.version import Version

from cbm_common.deprecation import CBMDeprecationWarning, deprecated
from cbm_common.version import package_version

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("cbm_common", "cbm_pomdp", "simulator", "diagnostics", "analysis")


def test_the_warning_names_the_replacement_and_the_removal_version():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        deprecated("old_name", "new_name", "9.0", stacklevel=1)
    assert len(caught) == 1 and issubclass(caught[0].category, CBMDeprecationWarning)
    assert issubclass(CBMDeprecationWarning, DeprecationWarning)
    assert str(caught[0].message) == "old_name is deprecated and will be removed in cbm-pomdp 9.0: use new_name"


def _deprecations() -> list[tuple[str, int, str]]:
    """(file, line, removal version) of every call of the helper in the packages."""
    out = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                name = getattr(node.func, "id", getattr(node.func, "attr", "")) if isinstance(node, ast.Call) else ""
                if name == "deprecated":
                    args = [*node.args, *(k.value for k in node.keywords if k.arg == "removal")]
                    removal = args[2] if len(args) > 2 else None
                    assert isinstance(removal, ast.Constant) and isinstance(removal.value, str), (
                        f"{path}:{node.lineno}: the removal version must be a literal string")
                    out.append((str(path.relative_to(ROOT)), node.lineno, removal.value))
    return out


def test_every_deprecation_is_removed_before_its_version():
    calls = _deprecations()
    assert calls, "the helper is used (the policy spec's former parameter name)"
    current = Version(package_version()) if package_version() != "0+unknown" else None
    if current is None:
        pytest.skip("the package is not installed: no version to compare with")
    from analysis.cli.options import RENAMED_OPTIONS_REMOVED_IN

    calls.append(("analysis/cli/options.py (renamed options)", 0, RENAMED_OPTIONS_REMOVED_IN))
    late = [c for c in calls if Version(c[2]) <= current]
    assert not late, f"deprecations past their removal version {current}: {late}"
