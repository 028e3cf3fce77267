"""Fuzzing the sweep's --grid parser and the --out handling of sweep and reproduce.

Every generated input must end in a valid result or in an :class:`InputError` (exit 2, one line
``error: --flag: ...``), never in another exception, and every example must finish within seconds.
Where the generator knows an input is invalid (count 0, a name outside the parameters, a grid over
``--max-points``), the test requires the refusal; where the CLI accepts a grid, the axes it passes on
must be the generated ones. The computation itself is replaced by a stand-in, so that only parsing
and validation run (the real sweeps are tested in test_cli_sweep.py and test_reliability.py).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.output import staging as _fsutil
from analysis.studies.paper import SUMMARY_KIND
from analysis.studies.reproduce import REPRODUCE_OUTPUT
from analysis.sweeps.grid import PARAMETERS, SweepResult
from analysis.sweeps.runner import LOCK, MARKER, read_store, run_points
from cbm_common import InputError

runner = CliRunner()
FUZZ = settings(max_examples=120, deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture])
SECONDS = 5.0  # no example may run longer than this


# ---------------------------------------------------------------------- --grid
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.sampled_from(["1e400", "-1e400", "nan", "inf", ".5", "5.", "1e", "+-1", "0x10", "1_000", "9" * 400]),
)
COUNTS = st.one_of(st.integers(0, 40).map(str), st.integers(0, 10**40).map(str),
                   st.sampled_from(["-3", "2.5", "1e3", "", "9" * 5000, "0000000000000000000000000000007"]))
NAMES = st.one_of(st.sampled_from(PARAMETERS), st.sampled_from(["c_i", "X", "C_I ", "", "p_HH", "1C", "C-I"]))


@st.composite
def grid_spec(draw):
    """``(spec, parts)``: a generated spec and its parts when it was built from them (else None)."""
    kind = draw(st.sampled_from(["text", "any", "plausible", "plausible"]))
    if kind == "text":
        return draw(st.text(max_size=40)), None
    if kind == "plausible":  # mostly valid: costs and probabilities in range, small counts
        name = draw(st.sampled_from(PARAMETERS))
        hi = 50.0 if name.startswith("C_") else 0.3
        start, stop = (repr(draw(st.floats(0, hi))) for _ in range(2))
        count, sep = str(draw(st.integers(1, 60))), ":"
    else:
        name, start, stop, count = draw(NAMES), draw(NUMBERS), draw(NUMBERS), draw(COUNTS)
        sep = draw(st.sampled_from([":", ":", " : ", ";", "::"]))
    return f"{name}={start}{sep}{stop}{sep}{count}", (name, start, stop, count, sep)


def _obviously_invalid(parts) -> bool:
    name, start, stop, count, sep = parts
    if any("_" in v for v in (start, stop, count)):
        return True  # Python reads "1_000" as 1000; the grid's numbers are plain decimals
    try:
        c = int(count)
    except ValueError:
        return True
    try:
        a, b = float(start), float(stop)
    except ValueError:
        return True
    return (sep.strip() != ":" or name.strip() not in PARAMETERS or c < 1 or not (math.isfinite(a) and math.isfinite(b))
            or (c > 1 and a == b) or len(count) > 30)


@pytest.fixture
def validated(monkeypatch):
    """Replace the sweep's work by a stand-in that records what validation let through.

    The stand-in still runs ``run_sweep``'s own checks (the grid's corners must be valid problems)
    with the point loop replaced, so that every check before the first point runs for real.
    """
    from analysis.cli.commands import sweep as command
    from analysis.sweeps import grid as sweeps

    seen = []

    def fake_points(points, problem, bank, store, settings, **kw):
        return SweepResult(points, None, 0, 0, 0.0, {})

    def fake_run(axes, problem, bank, store, report_dir, settings, *rest):
        sweeps.run_sweep(axes, problem, bank, store, settings)
        seen.append([(a.name, a.start, a.stop, a.count) for a in axes])
        return {"n_points": math.prod(a.count for a in axes)}

    monkeypatch.setattr(sweeps, "sweep_points", fake_points)
    monkeypatch.setattr(command, "_run", fake_run)
    return seen


def _check_cli_outcome(res, t0) -> None:
    assert time.monotonic() - t0 < SECONDS
    assert res.exit_code in (0, 2), (res.exit_code, res.output, res.exception)
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
        assert lines[0].startswith(("error: --", "error: Invalid value", "error: Option")), lines[0]


@pytest.mark.slow
@FUZZ
@given(specs=st.lists(grid_spec(), min_size=1, max_size=3), max_points=st.one_of(st.none(), st.integers(1, 10**7)))
def test_grid_specs_end_in_a_grid_or_a_one_line_error(tmp_path_factory, validated, specs, max_points):
    out = tmp_path_factory.mktemp("g") / "s"
    args = ["sweep", "--out", str(out), "--no-progress", "--format", "json"]
    for spec, _ in specs:
        args += ["--grid", spec]
    if max_points is not None:
        args += ["--max-points", str(max_points)]
    n_before = len(validated)
    t0 = time.monotonic()
    res = runner.invoke(app, args)
    _check_cli_outcome(res, t0)
    event(f"exit {res.exit_code}: {res.stderr.split(':')[1].strip() if res.exit_code else 'accepted'}")
    built = [parts for _, parts in specs]
    if any(p is not None and _obviously_invalid(p) for p in built):
        assert res.exit_code == 2
    if res.exit_code == 0:
        axes = validated[n_before]
        limit = max_points or 100_000
        assert math.prod(c for *_, c in axes) <= limit
        for (name, start, stop, count), parts in zip(axes, built, strict=True):
            assert name in PARAMETERS and count >= 1 and math.isfinite(start) and math.isfinite(stop)
            if parts is not None:  # the very numbers that were written
                assert (name, start, stop, count) == (parts[0].strip(), float(parts[1]), float(parts[2]), int(parts[3]))
    elif all(p is not None and not _obviously_invalid(p) for p in built):
        counts = [int(p[3]) for p in built]
        names = [p[0].strip() for p in built]
        over = math.prod(counts) > (max_points or 100_000)
        # the only other reasons: a repeated name, or a corner of the grid that is no valid problem
        assert over or len(set(names)) < len(names) or "gives an invalid problem" in res.stderr, res.stderr
    assert not out.exists()


# ---------------------------------------------------------------------- --out: paths and what is there
SEGMENT = st.text(alphabet=st.sampled_from("ab .-_é\n:*?\\'\"<>|~"), min_size=1, max_size=12).filter(
    lambda s: s not in (".", ".."))
PATHS = st.one_of(
    st.lists(SEGMENT, min_size=1, max_size=3).map("/".join),
    st.sampled_from([".", "./", "a/.", "a//b", "x" * 255, "x" * 300, "a/" + "y" * 260, "s\x00", " ", "-"]),
)
STATES = st.sampled_from(["missing", "file", "empty", "foreign", "store", "other-store", "old-store", "bad-marker",
                          "lock-only", "report", "report-leftovers", "between-renames"])


def _prepare(path: Path, state: str) -> None:
    """Put ``state`` at ``path`` (some states only make sense for one of the two commands)."""
    if state == "missing":
        return
    if state == "between-renames":  # a reproduce killed between its two renames: out missing
        old = path.parent / f".{path.name}.old-fuzz" / "previous"
        old.mkdir(parents=True)
        (old / "summary.json").write_text(json.dumps({"kind": SUMMARY_KIND, "seed": 5}))
        return
    if state == "file":
        path.write_text("precious")
        return
    path.mkdir()
    if state == "foreign":
        (path / "thesis.tex").write_text("keep")
    elif state in ("store", "other-store", "old-store"):
        run_points(_toy, TASKS, store=path, description={"t": "other" if state == "other-store" else "fuzz"},
                   progress=False)
        if state == "old-store":
            meta = json.loads((path / MARKER).read_text())
            (path / MARKER).write_text(json.dumps({**meta, "schema_version": 0}))
    elif state == "bad-marker":
        (path / MARKER).write_text("{not json")
    elif state == "lock-only":
        (path / LOCK).write_text('{"pid": 999999999}')
    elif state in ("report", "report-leftovers"):
        (path / "summary.json").write_text(json.dumps({"kind": SUMMARY_KIND, "seed": 5}))
        if state == "report-leftovers":
            (path.parent / f".{path.name}.tmp-fuzz" / "new").mkdir(parents=True)


def _toy(k: int) -> dict:
    return {"k": k, "v": 2.0 * k}


TASKS = [(k, (k,)) for k in range(3)]


def _snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def _where(tmp_path_factory, path: str, state: str) -> tuple[Path, Path] | None:
    """A fresh sandbox and ``path`` in it holding ``state`` (None: a state this path cannot hold)."""
    root = tmp_path_factory.mktemp("o")
    assert not os.path.isabs(path) and ".." not in Path(path).parts  # PATHS stay inside the sandbox
    target = root / path
    if "\x00" in path:
        return (root, target) if state == "missing" else None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _prepare(target, state)
    except OSError:  # too long for the file system, ...
        return None
    return root, target


#: Names the staging or lock files of an output cannot be made for (the file system's 255 bytes).
def _too_long(target: Path) -> bool:
    return len(os.fsencode(target.name)) > 255 - len(".tmp-12345678.lock")


SWEEP_OK = ("missing", "empty", "store", "lock-only", "between-renames")
REPRODUCE_OK = ("missing", "empty", "report", "report-leftovers", "between-renames")


@pytest.mark.slow
@FUZZ
@given(path=PATHS, state=STATES)
def test_sweep_out_ends_in_a_store_or_a_one_line_error(tmp_path_factory, monkeypatch, path, state):
    where = _where(tmp_path_factory, path, state)
    event(f"{state}{'' if where else ' (cannot be made)'}")
    if where is None:
        return
    root, target = where
    monkeypatch.chdir(root)
    before = _snapshot(root)
    t0 = time.monotonic()
    try:
        res = run_points(_toy, TASKS, store=path, description={"t": "fuzz"}, progress=False)
    except InputError as exc:
        assert str(exc).startswith("--out: ") and "\n" not in str(exc)
        assert _snapshot(root) == before  # refused before anything was written
        assert state not in SWEEP_OK or "\x00" in path or len(os.fsencode(target.name)) > 255
    else:
        import pandas as pd

        assert state in SWEEP_OK
        assert sorted(res.frame["k"]) == [0, 1, 2] and (res.frame["v"] == 2 * res.frame["k"]).all()
        assert sorted(pd.read_parquet(target)["k"]) == [0, 1, 2] == sorted(read_store(target)["k"])
        assert res.n_computed == (0 if state == "store" else 3) and not (target / LOCK).exists()
    assert time.monotonic() - t0 < SECONDS


@pytest.mark.slow
@FUZZ
@given(path=PATHS, state=STATES)
def test_reproduce_out_ends_in_a_report_or_a_one_line_error(tmp_path_factory, path, state):
    where = _where(tmp_path_factory, path, state)
    event(f"{state}{'' if where else ' (cannot be made)'}")
    if where is None:
        return
    root, target = where
    cwd = os.getcwd()
    os.chdir(root)
    before = _snapshot(root)
    t0 = time.monotonic()
    new = json.dumps({"kind": SUMMARY_KIND, "seed": 99})
    try:
        out = _fsutil.check_output_dir(path, REPRODUCE_OUTPUT)
        with _fsutil.staged_dir(out, "--out", "cbm reproduce") as (staging, scratch):
            (staging / "summary.json").write_text(new)
            (scratch / "work").write_text("x")
    except InputError as exc:
        assert str(exc).startswith("--out: ") and "\n" not in str(exc)
        assert _snapshot(root) == before
        assert state not in REPRODUCE_OK or "\x00" in path or _too_long(target) or target == root
    else:
        assert state in REPRODUCE_OK
        assert {p.name: p.read_text() for p in target.iterdir()} == {"summary.json": new}
        # nothing left beside it: no staging, no hidden previous report, no lock
        assert not [p for p in target.parent.iterdir() if p.name.startswith(f".{target.name}.")]
    finally:
        os.chdir(cwd)
    assert time.monotonic() - t0 < SECONDS
