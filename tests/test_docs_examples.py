"""Every ```python block of docs/*.md runs, on its own, in a fresh folder.

A block may name the POMDP files of ``tests/data/pomdp`` (``tiger.95.POMDP``, ...): they are copied
into its folder, as a user would have them beside their script. Blocks that take longer than a few
seconds are marked slow (:data:`SLOW`).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
POMDP_FILES = ROOT / "tests" / "data" / "pomdp"
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```", re.S | re.M)
#: (file, block number) of the blocks that run for more than ~5 s (the slow lane runs them): the quick
#: reproduction of the paper, and the simulation of the paper's 270-signal training bank.
SLOW: set[tuple[str, int]] = {("user-guide.md", 1), ("simulator.md", 1)}


def _blocks() -> list[tuple[str, int, int, str]]:
    out = []
    for md in sorted(DOCS.glob("*.md")):
        text = md.read_text(encoding="utf-8")
        for k, m in enumerate(FENCE.finditer(text), start=1):
            out.append((md.name, k, text.count("\n", 0, m.start(1)) + 1, m.group(1)))
    return out


BLOCKS = _blocks()


def test_the_docs_have_python_examples():
    assert len(BLOCKS) >= 8 and {b[0] for b in BLOCKS} >= {"architecture.md", "decision-model.md"}


@pytest.mark.parametrize(
    "name,k,line,code",
    [pytest.param(*b, id=f"{b[0]}-{b[1]}", marks=[pytest.mark.slow] if (b[0], b[1]) in SLOW else [])
     for b in BLOCKS])
def test_example_runs(name, k, line, code, tmp_path, monkeypatch):
    for f in POMDP_FILES.iterdir():
        if f.suffix.lower() == ".pomdp":
            shutil.copy(f, tmp_path / f.name)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    exec(compile(code, f"docs/{name}, line {line}", "exec"), {"__name__": f"docs_{name}_{k}"})
