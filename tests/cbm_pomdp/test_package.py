"""The package's public names: every one resolves to the object of the module it is mapped to, lazily."""

import importlib
import subprocess
import sys

import cbm_pomdp


def test_every_public_name_resolves_to_its_module():
    assert len(set(cbm_pomdp.__all__)) == len(cbm_pomdp.__all__)
    assert set(cbm_pomdp.__all__) == set(cbm_pomdp._LAZY)
    for name in cbm_pomdp.__all__:
        module = importlib.import_module(f"cbm_pomdp.{cbm_pomdp._LAZY[name]}")
        assert getattr(cbm_pomdp, name) is getattr(module, name), name


def test_the_heuristic_search_solvers_are_public():
    from cbm_pomdp.finite.hsvi import HSVI, SARSOP
    from cbm_pomdp.solvers.hsvi_renewal import RenewalHSVI, RenewalSARSOP

    assert (cbm_pomdp.HSVI, cbm_pomdp.SARSOP) == (HSVI, SARSOP)
    assert (cbm_pomdp.RenewalHSVI, cbm_pomdp.RenewalSARSOP) == (RenewalHSVI, RenewalSARSOP)


def test_importing_the_package_loads_no_heavy_dependency():
    code = ("import sys, cbm_pomdp; "
            "print(','.join(m for m in ('numpy', 'pandas', 'numba', 'cvxpy', 'torch') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""


def _table_order() -> list[str]:
    """The modules of the package docstring's table, top to bottom (``observe/`` -> ``observe``)."""
    import re

    doc = cbm_pomdp.__doc__
    table = doc[doc.index("module           what it holds"):]
    return [m.rstrip("/") for m in re.findall(r"^``([a-z_]+/?)``", table, re.M)]


def test_every_module_imports_only_the_rows_above_it_in_the_docstring_table():
    """No cycle, and each layer below the ones that use it (``observe.fit`` below ``case``, ``case`` below
    ``api``): every import of a ``cbm_pomdp`` module, function-level ones included, by an AST walk."""
    import ast
    from pathlib import Path

    order = _table_order()
    root = Path(cbm_pomdp.__file__).parent
    tops = {p.stem for p in root.glob("*.py") if p.stem != "__init__"}
    tops |= {p.parent.name for p in root.glob("*/__init__.py")}
    assert set(order) == tops, "the docstring table lists every module and subpackage"
    rank = {name: k for k, name in enumerate(order)}
    upward = []
    for path in sorted(root.rglob("*.py")):
        own = path.relative_to(root).parts[0].removesuffix(".py")
        if own == "__init__":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else (
                [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            for name in names:
                parts = name.split(".")
                if parts[0] == "cbm_pomdp" and len(parts) > 1 and rank[parts[1]] > rank[own]:
                    upward.append(f"{path.relative_to(root)} imports {name}")
    assert not upward, upward
