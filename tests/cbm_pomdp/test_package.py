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
