"""Reliability of the sweep, reproduce and CLI layers under failures (kills, interrupts, locks, bad servers), each
against an independent truth.

* ``cbm reproduce`` staging: a run killed (SIGKILL, in a child process) before, between or after
  its renames is recovered by the next run on the same ``--out``; a second run on it is refused.
* the sweep store: two sweeps on one store at once, stale locks, a kill with ``--workers 2`` loses
  no finished point (each point's worker leaves a mark on disk: the truth the store is checked
  against), duplicates from a kill inside a merge are repaired, and ``pandas.read_parquet`` works.
* ``--scheduler``: unsupported schemes, a server that is not a scheduler, one that never answers.
* grid sizes, options given twice, Ctrl-C.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app, main
from analysis.output import staging as _fsutil
from analysis.studies.paper import SUMMARY_KIND
from analysis.studies.reproduce import ReproduceConfig
from analysis.sweeps.runner import LOCK, MAX_POINTS, check_size, read_store, run_points
from cbm_common import InputError

from ._cli import one_line_error as _one_line_error

runner = CliRunner()
CLI = [sys.executable, "-m", "analysis.cli"]
ROOT = Path(__file__).resolve().parents[3]


def _python(script: str, *args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(script), *args], cwd=ROOT, **kw)


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


# ---------------------------------------------------------------------- reproduce: staging and recovery
def _previous_report(out: Path) -> dict:
    """A directory that check_output_dir takes for a previous cbm reproduce output; its files."""
    out.mkdir()
    files = {"summary.json": json.dumps({"kind": SUMMARY_KIND, "seed": 41}), "report.html": "<p>previous</p>"}
    for name, text in files.items():
        (out / name).write_text(text)
    return files


def _tree(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_text() for p in sorted(d.rglob("*")) if p.is_file()}


# A run that publishes a new report into argv[1] and is SIGKILLed at the point named by argv[2]:
# "build" (while building), "between" (after moving the previous report away, the fallback without
# RENAME_EXCHANGE), "after" (after the one exchange, before removing the staging directory).
_KILLED_RUN = """
import os, signal, sys
from pathlib import Path
from analysis.output import staging as _fsutil
out, where = Path(sys.argv[1]), sys.argv[2]
die = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
if where == "between":
    _fsutil.exchange = lambda a, b: False
    real, calls = os.replace, []
    def replace(a, b):
        real(a, b)
        calls.append(b)
        if len(calls) == 1:
            die()
    _fsutil.os.replace = replace
if where == "after":
    _fsutil.shutil.rmtree = die
with _fsutil.staged_dir(out, "--out", "cbm reproduce") as (new, scratch):
    (new / "summary.json").write_text(sys.argv[3])
    (scratch / "work.txt").write_text("scratch")
    if where == "build":
        die()
"""


NEW_SUMMARY = json.dumps({"kind": SUMMARY_KIND, "seed": 42})


def _kill_a_run(out: Path, where: str) -> None:
    proc = _python(_KILLED_RUN, str(out), where, NEW_SUMMARY)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL


@pytest.fixture
def failing_stages(monkeypatch):
    """Every reproduce run fails in its first stage with an InputError (exit 2), after staging began."""
    from analysis.studies import reproduce_stages as st

    def boom(run):
        raise InputError("--quick", "x", "stage failed on purpose")

    monkeypatch.setattr(st, "STAGES", [("boom", boom)])


@pytest.mark.parametrize("where", ["build", "between", "after"])
def test_killed_reproduce_is_recovered_by_the_next_run(tmp_path, where, failing_stages):
    out = tmp_path / "rep"
    previous = _previous_report(out)
    _kill_a_run(out, where)
    left = sorted(p.name for p in tmp_path.iterdir())
    if where == "between":  # a kill between the two renames: --out missing, the previous report hidden
        assert not out.exists() and any(n.startswith(".rep.old-") for n in left)
        assert _tree(next(tmp_path.glob(".rep.old-*")) / "previous") == previous
    elif where == "after":  # the one exchange happened: --out is the new report
        assert (out / "summary.json").read_text() == NEW_SUMMARY
    else:
        assert _tree(out) == previous
    assert any(n.startswith(".rep.tmp-") or n.startswith(".rep.old-") for n in left)
    assert ".rep.lock" in left  # the killed run's lock file stays: its process is dead, so it is not locked
    # the next run (it fails on purpose, so what is left is what recovery made of it)
    res = runner.invoke(app, ["reproduce", "--out", str(out), "--no-progress"])
    _one_line_error(res, "stage failed on purpose")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert _tree(out) == ({"summary.json": NEW_SUMMARY} if where == "after" else previous)


def _exchange_supported(where: Path) -> bool:
    a, b = where / "xa", where / "xb"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("a")
    (b / "y").write_text("b")
    ok = _fsutil.exchange(a, b)
    if ok:
        assert _tree(a) == {"y": "b"} and _tree(b) == {"x": "a"}
    for d in (a, b):
        for f in d.iterdir():
            f.unlink()
        d.rmdir()
    return ok


def test_staging_uses_one_rename_onto_an_existing_output(tmp_path, monkeypatch):
    if not _exchange_supported(tmp_path):
        pytest.skip("no renameat2(RENAME_EXCHANGE) here: the two-rename fallback is tested above")
    out = tmp_path / "rep"
    _previous_report(out)
    renames = []
    real = os.replace
    monkeypatch.setattr(_fsutil.os, "replace", lambda a, b: (renames.append((a, b)), real(a, b)))
    with _fsutil.staged_dir(out, "--out", "cbm reproduce") as (new, _):
        (new / "summary.json").write_text("{}")
    assert renames == []  # the one exchange, no rename
    assert _tree(out) == {"summary.json": "{}"} and sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_a_second_reproduce_on_the_same_out_is_refused_naming_the_first(tmp_path):
    out = tmp_path / "rep"
    holder = _python("""
        import sys, time
        from analysis.output import staging as _fsutil
        with _fsutil.exclusive(sys.argv[1], "--out", "rep", "cbm reproduce"):
            print("locked", flush=True)
            time.sleep(60)
        """, str(tmp_path / ".rep.lock"), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        res = runner.invoke(app, ["reproduce", "--out", str(out), "--no-progress"])
        _one_line_error(res, "--out", "in use by another cbm reproduce", f"pid {holder.pid}")
        assert not out.exists()
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.slow
def test_reproduce_keeps_its_scratch_beside_out(tmp_path, monkeypatch):
    """A tiny successful run: nothing is left in the temp directory nor beside --out."""
    import tempfile
    from dataclasses import replace

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    tiny = replace(ReproduceConfig.tiny(), n_train=40, n_test=12, n_bank=24, duration_s=0.2, max_epochs=2,
                   mc_cycles=2_000)
    monkeypatch.setattr(ReproduceConfig, "quick", classmethod(lambda cls: tiny))
    out = tmp_path / "rep"
    res = runner.invoke(app, ["reproduce", "--quick", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert (out / "report.html").is_file() and not (out / "new").exists() and not (out / "scratch").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep", "temp"]
    assert not [p for p in temp.iterdir() if p.name.startswith("cbm-reproduce-")]


# ---------------------------------------------------------------------- the sweep store
_SLOW = """
import os, time

def slow_point(k, marks, delay):
    time.sleep(delay)
    if marks:
        open(os.path.join(marks, str(k)), "w").close()  # the point is finished: the truth for the store
    return {"k": k, "v": 2.0 * k}


def dying_point(k, flag):
    # the worker of point 5 is killed (as by the out-of-memory killer) the first time only
    if k == 5 and not os.path.exists(flag):
        open(flag, "w").close()
        os.kill(os.getpid(), 9)
    time.sleep(0.05)
    return {"k": k, "v": 2.0 * k}
"""

_DRIVER = """
import sys
sys.path.insert(0, sys.argv[1])
from rel_slowmod import slow_point
from analysis.sweeps.runner import run_points
from cbm_common import InputError
n, workers, delay = int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6])
tasks = [(k, (k, sys.argv[3], delay)) for k in range(n)]
try:
    res = run_points(slow_point, tasks, store=sys.argv[2], description={"t": "two"}, workers=workers, progress=False)
except InputError as exc:
    print("refused:", exc, flush=True)
    sys.exit(2)
print("computed", res.n_computed, flush=True)
"""


@pytest.fixture
def slowmod(tmp_path, monkeypatch):
    (tmp_path / "rel_slowmod.py").write_text(_SLOW)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    return importlib.import_module("rel_slowmod")


def _driver(tmp_path, store, marks="", n=12, workers=1, delay=0.1):
    return _python(_DRIVER, str(tmp_path), str(store), str(marks), str(n), str(workers), str(delay),
                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(pred, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


@pytest.mark.slow
def test_two_sweeps_on_one_store_at_once(tmp_path, slowmod):
    store = tmp_path / "store"
    first = _driver(tmp_path, store, n=12, delay=0.3)
    _wait_for(lambda: (store / LOCK).exists() and any(store.glob("part-*.parquet")))
    second = _driver(tmp_path, store, n=12, delay=0.3)
    out2, err2 = second.communicate(timeout=60)
    out1, err1 = first.communicate(timeout=60)
    assert first.returncode == 0 and out1.strip() == "computed 12", err1
    assert second.returncode == 2, (out2, err2)
    assert "in use by another cbm sweep" in out2 and f"pid {first.pid}" in out2 and str(store) in out2
    frame = pd.read_parquet(store)  # one row per point: nothing was computed twice
    assert sorted(frame["k"]) == list(range(12)) and (frame["v"] == 2.0 * frame["k"]).all()
    assert not (store / LOCK).exists()
    # once the first has finished, the same sweep may run again: it finds everything done
    third = _driver(tmp_path, store, n=12)
    assert third.communicate(timeout=60)[0].strip() == "computed 0"


@pytest.mark.slow
def test_two_cbm_sweeps_on_one_store_at_once(tmp_path):
    store = tmp_path / "s"
    args = [*CLI, "sweep", "--grid", "C_I=1:8:6", "--out", str(store), "--tornado", "0", "--workers", "1",
            "--rel-gap", "1e-12", "--time-limit", "1.5",  # each point runs to its 1.5 s limit: ~9 s
            "--no-progress", "--format", "json"]
    first = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: (store / LOCK).exists())
    second = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120)
    out1, err1 = first.communicate(timeout=120)
    if first.returncode == 0 and second.returncode == 0:  # the first finished before the second looked
        pytest.skip("the first sweep was done before the second started")
    assert first.returncode == 0, err1
    assert second.returncode == 2 and second.stdout == ""
    line = second.stderr.strip()
    # the first holds the store's lock while it computes and the report's while it writes the report
    assert len(line.splitlines()) == 1 and line.startswith(("error: --out: is in use by another cbm sweep",
                                                            "error: --report: is in use by another cbm sweep"))
    assert f"pid {first.pid}" in line and str(store) in line
    assert json.loads(out1)["n_computed"] == 6 and len(pd.read_parquet(store)) == 6


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path, slowmod):
    store = tmp_path / "store"
    store.mkdir()
    (store / LOCK).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname()}))
    tasks = [(k, (k, "", 0.0)) for k in range(3)]
    res = run_points(slowmod.slow_point, tasks, store=store, description={"t": 1}, progress=False)
    assert res.n_computed == 3 and sorted(read_store(store)["k"]) == [0, 1, 2]
    assert not (store / LOCK).exists()


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        kids += [int(x) for x in task.read_text().split()]
    return kids


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and PR_SET_PDEATHSIG are Linux's")
def test_kill_with_two_workers_loses_no_finished_point(tmp_path, slowmod):
    # the two workers finish a point each every 0.4 s; the kill comes when 14 are done: a writer that
    # buffered rows (8 at a time, as before) would have lost the 9th to the 12th, finished > 0.4 s before
    store, marks = tmp_path / "store", tmp_path / "marks"
    marks.mkdir()
    proc = _driver(tmp_path, store, marks, n=200, workers=2, delay=0.4)
    _wait_for(lambda: len(list(marks.iterdir())) >= 14)
    workers = _children(proc.pid)
    killed_at = time.time()
    proc.kill()
    proc.wait(timeout=30)
    # the truth: every point whose worker had finished it (left its mark) a moment before the kill
    finished = {int(p.name) for p in marks.iterdir() if p.stat().st_mtime < killed_at - 0.25}
    stored = set(pd.read_parquet(store)["k"])
    assert len(finished) >= 12 and finished <= stored, sorted(finished - stored)
    # the pool's workers die with the sweep: none is left waiting on its queue
    _wait_for(lambda: not [p for p in workers if Path(f"/proc/{p}").exists()
                           and Path(f"/proc/{p}/stat").read_text().split()[2] != "Z"], 10)
    res = run_points(slowmod.slow_point, [(k, (k, "", 0.0)) for k in range(200)], store=store,
                     description={"t": "two"}, progress=False)
    assert res.n_reused == len(stored) and sorted(res.frame["k"]) == list(range(200))


def test_a_killed_worker_is_named_and_a_rerun_resumes(tmp_path, slowmod):
    from analysis.sweeps.runner import WorkerDied

    store, flag = tmp_path / "store", str(tmp_path / "killed-once")
    tasks = [(k, (k, flag)) for k in range(16)]
    with pytest.raises(WorkerDied) as info:
        run_points(slowmod.dying_point, tasks, store=store, description={"t": "oom"}, workers=2, progress=False)
    msg = str(info.value)
    assert "\n" not in msg and "was killed by SIGKILL (as the out-of-memory killer does)" in msg, msg
    assert "rerun the same command to resume" in msg and str(store) in msg
    kept = set(read_store(store)["k"])
    assert 5 not in kept and f"{len(kept)} of 16 points are kept" in msg
    res = run_points(slowmod.dying_point, tasks, store=store, description={"t": "oom"}, workers=2, progress=False)
    assert res.n_reused == len(kept) and sorted(res.frame["k"]) == list(range(16))


def test_duplicates_left_by_a_kill_inside_a_merge_are_repaired(tmp_path, slowmod):
    store = tmp_path / "store"
    tasks = [(k, (k, "", 0.0)) for k in range(40)]
    run_points(slowmod.slow_point, tasks, store=store, description={"t": 1}, progress=False)
    parts = sorted(store.glob("part-*.parquet"))
    assert len(parts) == 1  # 40 points, one part each as they finished, merged at the end
    # a merge killed after writing the merged part and before deleting the small ones: rows twice
    frame = pd.read_parquet(parts[0])
    frame.iloc[:7].to_parquet(store / "part-00000000-deadbeef0000.parquet", index=False)
    assert len(pd.read_parquet(store)) == 47 and len(read_store(store)) == 40
    res = run_points(slowmod.slow_point, tasks, store=store, description={"t": 1}, progress=False)
    assert res.n_computed == 0
    again = pd.read_parquet(store).sort_values("k").reset_index(drop=True)
    pd.testing.assert_frame_equal(again, frame.sort_values("k").reset_index(drop=True))


def test_a_long_sweep_keeps_few_part_files(tmp_path, slowmod, monkeypatch):
    from analysis.sweeps import runner as sweep_runner

    monkeypatch.setattr(sweep_runner, "MERGE_EVERY", 4)
    seen = []
    real = sweep_runner._write_part

    def spy(path, frame):
        seen.append(len(list(path.glob("part-*.parquet"))))
        return real(path, frame)

    monkeypatch.setattr(sweep_runner, "_write_part", spy)
    tasks = [(k, (k, "", 0.0)) for k in range(100)]
    res = run_points(slowmod.slow_point, tasks, store=tmp_path / "s", description={}, progress=False)
    # levels of 4: at most 3 parts per level, 4 levels for 100 points
    assert max(seen) <= 4 * 4 and len(list((tmp_path / "s").glob("part-*.parquet"))) == 1
    assert sorted(res.frame["k"]) == list(range(100))


# ---------------------------------------------------------------------- --scheduler
@pytest.mark.parametrize("address", ["tls://127.0.0.1:8786", "ucx://127.0.0.1:8786", "ws://127.0.0.1:8786",
                                     "wss://127.0.0.1:8786"])
def test_unsupported_scheduler_schemes_are_refused_at_once(tmp_path, address):
    t0 = time.monotonic()
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:2:2", "--out", str(tmp_path / "s"), "--scheduler", address,
                              "--no-pomdp", "--tornado", "0", "--no-progress"])
    line = _one_line_error(res, "--scheduler", address, "is not supported")
    assert time.monotonic() - t0 < 3, line
    assert list(tmp_path.iterdir()) == []


class _Server:
    """A TCP server on a free loopback port that answers each connection with ``reply`` (None: never)."""

    def __init__(self, reply: bytes | None) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.reply, self.conns = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.reply is not None:
                conn.sendall(self.reply)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.slow
@pytest.mark.parametrize("reply", [b"\xff" * 64, b"HTTP/1.1 200 OK\r\n\r\nhello", None])
def test_a_server_that_is_not_a_scheduler_is_refused_within_the_timeout(tmp_path, reply, capfd):
    import gc

    server = _Server(reply)
    try:
        t0 = time.monotonic()
        with pytest.raises(InputError) as err:
            run_points(len, [(0, ("x",))], store=tmp_path / "s", description={}, scheduler=server.address,
                       progress=False, connect_timeout_s=1.0)
        elapsed = time.monotonic() - t0
    finally:
        server.close()
    gc.collect()
    msg = str(err.value)
    assert msg.startswith("--scheduler:") and server.address in msg and "\n" not in msg
    assert ("no dask scheduler answered within 1 s" in msg) if reply is None else ("does not answer as" in msg)
    assert elapsed < 3.5
    assert "Traceback" not in capfd.readouterr().err
    assert not (tmp_path / "s").exists()


# ---------------------------------------------------------------------- sizes
def test_an_absurd_grid_is_refused_before_allocating(tmp_path):
    t0 = time.monotonic()
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:2:100000000", "--grid", "C_C=50:60:3", "--out",
                              str(tmp_path / "s"), "--no-pomdp", "--no-progress"])
    line = _one_line_error(res, "--grid", "C_I=1:2:100000000", f"{100_000_000 * 3:,} points",
                           f"{MAX_POINTS:,}", "--max-points")
    assert time.monotonic() - t0 < 5, line
    assert list(tmp_path.iterdir()) == []
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:2:3", "--max-points", "2", "--out", str(tmp_path / "s"),
                              "--no-pomdp", "--no-progress"])
    _one_line_error(res, "--grid", "3 points", "limit of 2")
    assert f"{MAX_POINTS:,}" in runner.invoke(app, ["sweep", "--help"]).stdout


def test_a_grid_that_needs_too_much_memory_is_refused(monkeypatch, tmp_path):
    from cbm_common import memory

    gib = 2**30
    monkeypatch.setattr(memory, "available_memory", lambda: 8 * gib)
    check_size(10**6, 10**12, "--grid", "g")  # 10^6 points of 2 kB: under the default 4 GiB
    n = 3 * 10**6  # 6.1e9 bytes: over 4 GiB, under the 8 GiB available
    with pytest.raises(InputError, match=r"a grid of 3,000,000 points would need about 5.72 GiB, more than the limit "
                                         r"of 4 GiB .*--max-memory"):
        check_size(n, 10**12, "--grid", "g")
    check_size(n, 10**12, "--grid", "g", max_memory=7 * gib)
    with pytest.raises(InputError, match=r"more than the limit of 8 GiB"):  # never more than there is
        check_size(n * 2, 10**12, "--grid", "g", max_memory=64 * gib)
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:2:3000", "--grid", "C_C=50:60:1000", "--max-points",
                              "10000000", "--out", str(tmp_path / "s"), "--no-progress"])
    _one_line_error(res, "--grid", "3,000,000 points", "--max-memory")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- messages and Ctrl-C
def test_an_option_given_twice_is_quoted_with_the_value_used(capsys):
    for argv, used in ((["evaluate", "--seed", "1", "--seed=-3"], "-3"), (["evaluate", "--seed=-3", "--seed", "-4"],
                                                                          "-4")):
        with pytest.raises(SystemExit) as ex:
            main(argv)
        err = capsys.readouterr().err.strip()
        assert ex.value.code == 2 and len(err.splitlines()) == 1
        assert f"(got '{used}')" in err and "--seed was given 2 times, the last value counts" in err
    # a value the command refuses (not Click): the same note
    with pytest.raises(SystemExit) as ex:
        main(["evaluate", "--method", "mc", "--cycles", "10", "--cycles", "-5"])
    err = capsys.readouterr().err.strip()
    assert ex.value.code == 2 and len(err.splitlines()) == 1
    assert "(got -5)" in err and "--cycles was given 2 times, the last value counts" in err
    with pytest.raises(SystemExit) as ex:  # given once: no note
        main(["evaluate", "--method", "mc", "--cycles", "-5"])
    assert "times" not in capsys.readouterr().err
    with pytest.raises(SystemExit) as ex:  # a repeatable option is not "given twice"
        main(["evaluate", "-p", "rtf", "-p", "bogus"])
    err = capsys.readouterr().err
    assert ex.value.code == 2 and "'bogus'" in err and "times" not in err


def test_ctrl_c_outside_a_command_body_says_interrupted(monkeypatch, capsys):
    import analysis.cli.app as cli

    def interrupt(on):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "set_debug", interrupt)  # runs in the root callback, before any command body
    with pytest.raises(SystemExit) as ex:
        main(["config", "show"])
    assert ex.value.code == 130 and capsys.readouterr().err.strip() == "error: interrupted"


def _sigint_after(args: list[str], ready, delay: float = 0.0, timeout: float = 120) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(ready, timeout)
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


@pytest.mark.slow
def test_ctrl_c_stops_a_sweep_with_workers_keeping_its_rows(tmp_path):
    store = tmp_path / "s"
    res = _sigint_after([*CLI, "sweep", "--grid", "C_I=1:8:60", "--out", str(store), "--workers", "2", "--tornado",
                         "0", "--no-progress"], lambda: any(store.glob("part-*.parquet")))
    assert res.returncode == 130 and res.stderr.strip() == "error: interrupted", res.stderr
    assert 1 <= len(read_store(store)) < 60 and not (store / LOCK).exists()


@pytest.mark.slow
def test_ctrl_c_stops_reproduce_leaving_nothing(tmp_path):
    res = _sigint_after([*CLI, "reproduce", "--quick", "--out", str(tmp_path / "rep"), "--no-progress"],
                        lambda: any(tmp_path.glob(".rep.tmp-*")), delay=2.0)
    assert res.returncode == 130 and res.stderr.strip() == "error: interrupted", res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("apart", [False, True])
def test_one_check_of_an_output_directory_serves_every_command(tmp_path, apart):
    """:func:`_fsutil.check_output_dir`: missing, empty or the same command's previous output pass;
    a file, a foreign directory, another command's output, a missing parent, a path inside (or holding)
    the store are refused naming the field."""
    store = tmp_path / "store"
    store.mkdir()
    kw = {"output": _fsutil.OutputKind("cbm x report", "k", "m.json"), "field": "--report",
          "apart_from": store if apart else None}
    check = _fsutil.check_output_dir
    assert check(tmp_path / "new", **kw) == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    check(tmp_path / "empty", **kw)
    prev = tmp_path / "prev"
    prev.mkdir()
    (prev / "m.json").write_text(json.dumps({"kind": "k"}))
    check(prev, **kw)
    (prev / "m.json").write_text(json.dumps({"kind": "other"}))
    (tmp_path / "file").write_text("x")
    bad = {prev: "not a previous cbm x report", tmp_path / "file": "not a directory",
           tmp_path / "no" / "out": "does not exist"}
    if apart:
        bad.update({store / "r": "must lie outside the store", store: "must lie outside the store"})
    for path, needle in bad.items():
        with pytest.raises(InputError) as err:
            check(path, **kw)
        assert err.value.field == "--report" and needle in str(err.value), (path, str(err.value))
