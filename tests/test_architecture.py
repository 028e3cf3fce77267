"""The import structure of the project: no import cycles anywhere (function-level imports included), the
stages import only earlier stages, and the rooms of ``analysis`` only the rooms below them.

Every ``import`` and ``from ... import`` statement of every module is read from its source (the AST), wherever
it sits: module level, inside a function, or under ``TYPE_CHECKING``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cbm_common", "simulator", "diagnostics", "cbm_pomdp", "analysis")
#: What each stage may import (besides itself): data flows one way, 1 -> 2 -> 3 -> 4.
STAGE_FLOORS = {
    "cbm_common": set(),
    "simulator": {"cbm_common"},
    "diagnostics": {"cbm_common", "simulator"},
    "cbm_pomdp": {"cbm_common"},
    "analysis": {"cbm_common", "simulator", "diagnostics", "cbm_pomdp"},
}
#: The rooms of ``analysis`` and the rooms each may import (``docs/architecture.md``).
ROOM_FLOORS = {
    "output": set(),
    "reports": {"output"},
    "sweeps": {"reports", "output"},
    "psa": {"sweeps", "reports", "output"},
    "studies": {"sweeps", "reports", "output"},
    "cli": {"studies", "psa", "sweeps", "reports", "output"},
}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            mods[".".join(parts).removesuffix(".__init__")] = f
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """The project modules ``name`` imports (a package's ``__init__`` counts as the package)."""
    pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, f, mods) for m, f in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), iteratively. An import of a
    package's ``__init__`` that only re-exports (the package itself) does not close a cycle with its own
    submodules, so edges from a submodule to its own package are left out."""
    edges = {v: {w for w in ws if not v.startswith(w + ".")} for v, ws in graph.items()}
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_planted_cycle():
    g = {"a.x": {"a.y"}, "a.y": {"a.z"}, "a.z": {"a.x"}, "a.w": {"a.x"}, "a": {"a.x"}, "a.v": {"a"}}
    assert _cycles(g) == [["a.x", "a.y", "a.z"]]


def test_there_is_no_import_cycle(graph):
    assert _cycles(graph) == []


def test_each_stage_imports_only_earlier_stages(graph):
    bad = [(m, t) for m, ts in graph.items() for t in ts
           if t.split(".")[0] != m.split(".")[0] and t.split(".")[0] not in STAGE_FLOORS[m.split(".")[0]]]
    assert bad == []


def test_each_room_of_analysis_imports_only_the_rooms_below_it(graph):
    def room(m: str) -> str | None:
        parts = m.split(".")
        return parts[1] if parts[0] == "analysis" and len(parts) > 1 else None

    assert set(ROOM_FLOORS) == {p.name for p in (ROOT / "analysis").iterdir() if (p / "__init__.py").is_file()}
    bad = [(m, t) for m, ts in graph.items() if room(m) for t in ts
           if room(t) and room(t) != room(m) and room(t) not in ROOM_FLOORS[room(m)]]
    assert bad == []
