"""Sweep machinery: grid specs, per-point seeds, the resumable Parquet store, executors.

The CBM point function itself is checked in ``test_cli_sweep.py`` against a direct call of the
core's optimisers; here a cheap deterministic point function exercises the store and executors.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from analysis.sweeps import grid as sweeps
from analysis.sweeps.grid import GridAxis, SweepResult, grid_points, parse_grid, point_seed, read_store, run_points
from cbm_common import InputError


def toy_point(x: float, y: float, seed) -> dict:
    """Cheap deterministic 'point': a seeded draw, so the seed hand-out is checked too."""
    rng = np.random.default_rng(seed)
    return {"x": x, "y": y, "value": x * y + rng.standard_normal()}


_CALLS = {"n": 0, "fail_after": None}


def counting_point(x: float, y: float, seed) -> dict:
    """toy_point that counts its calls and can raise after ``fail_after`` calls (an interruption)."""
    if _CALLS["fail_after"] is not None and _CALLS["n"] >= _CALLS["fail_after"]:
        raise RuntimeError("simulated interruption")
    _CALLS["n"] += 1
    return toy_point(x, y, seed)


def _tasks(axes, seed=7):
    pts = grid_points(axes)
    return [(int(r.point_id), (float(r.x), float(r.y), point_seed(seed, int(r.point_id)))) for r in pts.itertuples()]


AXES = [GridAxis("x", 0.0, 1.0, 4), GridAxis("y", 1.0, 3.0, 3)]


# ---------------------------------------------------------------------- grid specs
def test_parse_grid_is_inclusive_linspace():
    ax = parse_grid("C_I=0.5:8:16")
    assert (ax.name, ax.count) == ("C_I", 16)
    assert ax.values[0] == 0.5 and ax.values[-1] == 8.0 and len(ax.values) == 16
    np.testing.assert_allclose(np.diff(ax.values), 7.5 / 15)
    assert parse_grid(" C_C = 2e1 : 200 : 10 ").values[0] == 20.0
    assert parse_grid("C_P=10:10:1").values.tolist() == [10.0]


@pytest.mark.parametrize(
    "spec", ["C_I", "C_I=1:2", "C_I=1:2:0", "C_I=a:2:3", "=1:2:3", "C_I=1:2:3:4", "C_I=1:1:3", "C_I=1:2:-3", ""]
)
def test_malformed_grid_spec_names_the_spec(spec):
    with pytest.raises(InputError) as err:
        parse_grid(spec)
    assert "--grid" in str(err.value) and repr(spec) in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_grid_name_is_refused():
    with pytest.raises(InputError, match="unknown parameter 'C_X'"):
        parse_grid("C_X=1:2:3", allowed=("C_I", "C_P", "C_C"))


@given(
    start=st.floats(-1e6, 1e6, allow_nan=False), stop=st.floats(-1e6, 1e6, allow_nan=False),
    count=st.integers(2, 200),
)
def test_parse_grid_round_trips_repr_of_floats(start, stop, count):
    if start == stop:
        return
    ax = parse_grid(f"a={start!r}:{stop!r}:{count}")
    assert (ax.start, ax.stop, ax.count) == (start, stop, count)
    v = ax.values
    assert v[0] == start and v[-1] == stop and len(v) == count


@given(st.text(max_size=30))
def test_parse_grid_never_raises_other_errors(text):
    try:
        parse_grid(text)
    except InputError:
        pass


def test_grid_points_c_order_and_duplicates():
    pts = grid_points(AXES)
    assert len(pts) == 12 and pts["point_id"].tolist() == list(range(12))
    assert pts.loc[1, "x"] == 0.0 and pts.loc[1, "y"] == 2.0  # last axis fastest
    with pytest.raises(InputError, match="twice"):
        grid_points([GridAxis("x", 0, 1, 2), GridAxis("x", 0, 1, 3)])


def test_point_seed_is_the_spawned_child():
    children = np.random.SeedSequence(11).spawn(5)
    for k, child in enumerate(children):
        assert point_seed(11, k).generate_state(4).tolist() == child.generate_state(4).tolist()


# ---------------------------------------------------------------------- store and resume
def test_store_round_trip_and_marker(tmp_path):
    out = tmp_path / "store"
    res = run_points(toy_point, _tasks(AXES), store=out, description={"t": 1}, progress=False)
    assert isinstance(res, SweepResult) and res.n_computed == 12 and res.n_reused == 0
    meta = json.loads((out / "_sweep.json").read_text())
    assert meta["format"] == "cbm-sweep" and meta["schema_version"] == sweeps.SCHEMA_VERSION
    frame = read_store(out)
    pd.testing.assert_frame_equal(frame, res.frame)
    assert frame["point_id"].tolist() == list(range(12))
    # pandas reads the directory as one dataset too
    assert len(pd.read_parquet(out)) == 12
    # a second run computes nothing
    again = run_points(toy_point, _tasks(AXES), store=out, description={"t": 1}, progress=False)
    assert again.n_computed == 0 and again.n_reused == 12
    pd.testing.assert_frame_equal(again.frame, frame)


def test_interrupted_sweep_resumes_without_recomputing_or_losing_rows(tmp_path):
    reference = run_points(toy_point, _tasks(AXES), store=None, description={}, progress=False).frame
    out = tmp_path / "store"
    _CALLS.update(n=0, fail_after=5)
    with pytest.raises(RuntimeError, match="simulated interruption"):
        run_points(counting_point, _tasks(AXES), store=out, description={"t": 2}, progress=False, flush_every=2)
    assert _CALLS["n"] == 5
    assert len(read_store(out)) == 5  # every finished point was flushed when the run stopped
    _CALLS.update(n=0, fail_after=None)
    res = run_points(counting_point, _tasks(AXES), store=out, description={"t": 2}, progress=False)
    assert _CALLS["n"] == 7 and res.n_computed == 7 and res.n_reused == 5
    pd.testing.assert_frame_equal(res.frame[reference.columns], reference)


def test_killed_sweep_leaves_only_complete_parts(tmp_path):
    out = tmp_path / "store"
    run_points(toy_point, _tasks(AXES)[:6], store=None, description={}, progress=False)
    res = run_points(toy_point, _tasks(AXES), store=out, description={"t": 3}, progress=False, flush_every=3)
    # a kill between writing a temporary part and renaming it leaves a stray temporary file
    (out / ".part-00000099-dead.parquet.tmp").write_bytes(b"garbage")
    parts = sorted(out.glob("part-*.parquet"))
    parts[-1].unlink()  # ... and the points of the last part unflushed
    left = len(read_store(out))
    again = run_points(toy_point, _tasks(AXES), store=out, description={"t": 3}, progress=False)
    assert again.n_computed == 12 - left and not list(out.glob(".part-*.tmp"))
    pd.testing.assert_frame_equal(again.frame, res.frame)


def test_incompatible_or_foreign_store_is_refused_before_any_work(tmp_path):
    out = tmp_path / "store"
    run_points(toy_point, _tasks(AXES), store=out, description={"t": 4}, progress=False)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(InputError, match="different sweep"):
        run_points(toy_point, _tasks(AXES), store=out, description={"t": 5}, progress=False)
    meta = json.loads((out / "_sweep.json").read_text())
    meta["schema_version"] = 0
    (out / "_sweep.json").write_text(json.dumps(meta))
    _CALLS.update(n=0, fail_after=None)
    with pytest.raises(InputError, match="incompatible version"):
        run_points(counting_point, _tasks(AXES), store=out, description={"t": 4}, progress=False)
    assert _CALLS["n"] == 0 and sorted(p.name for p in out.iterdir()) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "x.txt").write_text("x")
    with pytest.raises(InputError, match="non-empty directory"):
        run_points(toy_point, _tasks(AXES), store=other, description={}, progress=False)
    with pytest.raises(InputError, match="does not exist"):
        run_points(toy_point, _tasks(AXES), store=tmp_path / "no" / "s", description={}, progress=False)


# ---------------------------------------------------------------------- executors
def test_process_pool_and_dask_cluster_match_serial_exactly(tmp_path):
    distributed = pytest.importorskip("distributed")
    serial = run_points(toy_point, _tasks(AXES), store=tmp_path / "a", description={}, workers=1, progress=False)
    pool = run_points(toy_point, _tasks(AXES), store=tmp_path / "b", description={}, workers=2, progress=False)
    pd.testing.assert_frame_equal(pool.frame, serial.frame, check_exact=True)
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None, protocol="tcp", host="127.0.0.1"
    ) as cluster:
        dask_res = run_points(
            toy_point, _tasks(AXES), store=tmp_path / "c", description={}, scheduler=cluster.scheduler_address,
            progress=False,
        )
    pd.testing.assert_frame_equal(dask_res.frame, serial.frame, check_exact=True)


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path):
    import socket
    import time

    with socket.socket() as s:  # a free loopback port that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(InputError) as err:
        run_points(toy_point, _tasks(AXES), store=tmp_path / "s", description={},
                   scheduler=f"tcp://127.0.0.1:{port}", progress=False, connect_timeout_s=1.0)
    assert time.monotonic() - t0 < 15
    assert "--scheduler" in str(err.value)
    assert not (tmp_path / "s").exists()



@pytest.mark.slow
@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "foo://a:1", "localhost:99999", "inproc://x"])
def test_malformed_scheduler_address_is_refused_before_connecting(tmp_path, address, capfd):
    """A malformed address fails at once: no 5 s connection wait, no 10 s Client teardown noise on stderr."""
    import gc
    import time

    t0 = time.monotonic()
    with pytest.raises(InputError) as err:
        run_points(toy_point, _tasks(AXES), store=tmp_path / "s", description={}, scheduler=address,
                   progress=False, connect_timeout_s=5.0)
    gc.collect()  # a half-built Client would print its failed close from __del__ here
    assert time.monotonic() - t0 < 3
    assert "not a scheduler address" in str(err.value) and address in str(err.value)
    assert "Traceback" not in capfd.readouterr().err
    assert not (tmp_path / "s").exists()

_SLOW_MODULE = '''
import time
import numpy as np

def slow_point(x, y, seed):
    time.sleep(0.15)
    return {"x": x, "y": y, "value": x * y + np.random.default_rng(seed).standard_normal()}
'''


@pytest.mark.slow
def test_sigkilled_sweep_resumes_without_losing_rows(tmp_path, monkeypatch):
    import importlib
    import os
    import signal
    import subprocess
    import sys
    import time

    (tmp_path / "slowmod.py").write_text(_SLOW_MODULE)
    out = tmp_path / "store"
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "from slowmod import slow_point;"
        "from analysis.sweeps.grid import GridAxis, grid_points, point_seed, run_points;"
        "axes=[GridAxis('x', 0.0, 1.0, 4), GridAxis('y', 1.0, 3.0, 3)];"
        "pts=grid_points(axes);"
        "tasks=[(int(r.point_id), (float(r.x), float(r.y), point_seed(7, int(r.point_id)))) for r in pts.itertuples()];"
        "run_points(slow_point, tasks, store=sys.argv[2], description={'t': 'kill'}, progress=False, flush_every=1)"
    )
    proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path), str(out)])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(out.glob("part-*.parquet"))) < 3:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    have = len(read_store(out))
    assert 3 <= have < 12
    monkeypatch.syspath_prepend(str(tmp_path))
    slow = importlib.import_module("slowmod").slow_point
    res = run_points(slow, _tasks(AXES), store=out, description={"t": "kill"}, progress=False)
    assert res.n_computed == 12 - have and res.n_reused == have
    reference = run_points(toy_point, _tasks(AXES), store=None, description={}, progress=False).frame
    pd.testing.assert_frame_equal(res.frame, reference)
