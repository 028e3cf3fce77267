"""Shared test fixtures, and where the ``.POMDP`` benchmark files come from.

The files the tests use live in ``tests/data/pomdp/`` (copies whose licence allows it, and models written
here from their published definitions; see ``tests/data/pomdp/PROVENANCE.md``), so the suite runs on a
fresh clone. The full benchmark folder ``../shared/pomdp-benchmarks`` (beside the repository, not part of
it) adds the files that cannot be redistributed (CC BY-NC, GPL): tests marked
``@pytest.mark.pomdp_files(...)`` are parametrised over the named files that either place holds, so those
rows run where the folder exists and are not collected where it does not.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "pomdp"
SHARED = ROOT.parent / "shared"
#: ``CBM_POMDP_BENCHMARKS`` overrides it (point it at a missing folder to test as on a fresh clone).
BENCHMARKS = Path(os.environ.get("CBM_POMDP_BENCHMARKS", SHARED / "pomdp-benchmarks"))
#: ``pomdp_files(ALL_FILES)`` parametrises over every ``.pomdp`` file found in either place.
ALL_FILES = "*"


def locate(name: str, data: Path = DATA, shared: Path = BENCHMARKS) -> Path | None:
    """``tests/data/pomdp/NAME`` if present, else ``../shared/pomdp-benchmarks/NAME``, else ``None``."""
    for folder in (data, shared):
        if (folder / name).is_file():
            return folder / name
    return None


def _all_names(data: Path = DATA, shared: Path = BENCHMARKS) -> list[str]:
    names = set()
    for folder in (data, shared):
        if folder.is_dir():
            names |= {p.name for p in folder.iterdir() if p.suffix.lower() == ".pomdp"}
    return sorted(names)


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "pomdp_files(*names): parametrise `pomdp_name` over the named .POMDP files "
                                       "that tests/data/pomdp or ../shared/pomdp-benchmarks holds")


def pytest_generate_tests(metafunc) -> None:
    mark = metafunc.definition.get_closest_marker("pomdp_files")
    if mark is None or "pomdp_name" not in metafunc.fixturenames:
        return
    wanted = _all_names() if mark.args == (ALL_FILES,) else list(mark.args)
    metafunc.parametrize("pomdp_name", [n for n in wanted if locate(n) is not None])


@pytest.fixture(scope="session")
def benchmarks_dir() -> Path:
    """``tests/data/pomdp``: the benchmark files kept in the repository (tiger.95, 4x4.95, hallway, ...)."""
    return DATA


@pytest.fixture(scope="session")
def pomdp_file():
    """``pomdp_file(name) -> Path`` from ``tests/data/pomdp``, else ``../shared/pomdp-benchmarks``; skips if absent."""

    def find(name: str) -> Path:
        path = locate(name)
        if path is None:
            pytest.skip(f"{name} is neither in tests/data/pomdp nor in ../shared/pomdp-benchmarks")
        return path

    return find


@pytest.fixture(scope="session")
def shared_pomdp_file():
    """``shared_pomdp_file(name) -> Path | None``: the file in ``../shared/pomdp-benchmarks``, ``None`` if absent."""

    def find(name: str) -> Path | None:
        return BENCHMARKS / name if (BENCHMARKS / name).is_file() else None

    return find


@pytest.fixture(scope="session")
def example_policy(tmp_path_factory):
    """``example_policy(name)``: the POMDP optimum of a shipped example (``pbvi``, 0.1 % gap) as
    ``(saved file, SolveResult)``, solved once per test session and shared by every module that reads
    it (tests copy the file before changing it)."""
    cache: dict[str, tuple[Path, object]] = {}

    def get(name: str) -> tuple[Path, object]:
        if name not in cache:
            from cbm_pomdp import example, solve

            res = solve(example(name).pomdp, "pbvi", rel_gap=1e-3, time_limit=60.0)
            path = tmp_path_factory.mktemp("policies") / f"{name}.json"
            res.policy.save(path)
            cache[name] = (path, res)
        return cache[name]

    return get
