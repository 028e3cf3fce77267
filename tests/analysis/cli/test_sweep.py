"""`cbm sweep`: the paper's point, the store against the API, dask against serial, and every bad-input path."""

from __future__ import annotations

import json
import socket

import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.sweeps.grid import VOLATILE_COLUMNS, SweepSettings, read_store, run_sweep
from cbm_pomdp.evaluation.optimize import optimize
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank

runner = CliRunner()
FAST = ["--no-pomdp", "--tornado", "0", "--workers", "1", "--no-progress"]


def _stable(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in VOLATILE_COLUMNS if c in frame.columns])


def test_sweep_store_matches_the_core_optimisers(tmp_path):
    out = tmp_path / "s"
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:3:2", "--grid", "C_C=80:80:1", "--out", str(out),
                              "--format", "json", *FAST])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["n_points"] == 2 and summary["n_computed"] == 2
    frame = read_store(out)
    assert frame[["C_I", "C_C"]].values.tolist() == [[1, 80], [3, 80]]
    bank = default_bank()
    for rec in frame.to_dict("records"):
        prob = CBMProblem.paper().replace(c_i=rec["C_I"], c_c=rec["C_C"])
        for kind in ("tbr", "cbr2"):
            opt = optimize(prob, kind, bank, tau_max=30)
            assert rec[f"g_{kind.upper()}"] == opt.evaluation.cost_rate
    # data and figures apart: the report lies beside the store, and pandas reads the store as one table
    html = tmp_path / "s-report" / "report.html"
    assert html.is_file() and summary["report"] == str(html)
    pd.testing.assert_frame_equal(pd.read_parquet(out).sort_values("point_id").reset_index(drop=True), frame)
    # re-running the same command resumes: nothing is recomputed
    again = runner.invoke(app, ["sweep", "--grid", "C_I=1:3:2", "--grid", "C_C=80:80:1", "--out", str(out),
                                "--format", "json", *FAST])
    assert again.exit_code == 0 and json.loads(again.stdout)["n_computed"] == 0


@pytest.mark.slow
def test_dask_local_cluster_matches_serial_exactly(tmp_path):
    distributed = pytest.importorskip("distributed")
    settings = SweepSettings(rel_gap=0.05, time_limit=60.0)
    axes = ["C_I=1:3:2", "C_C=50:50:1"]
    serial = run_sweep(axes, settings=settings, store=tmp_path / "a", workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                  protocol="tcp", host="127.0.0.1") as cluster:
        res = runner.invoke(app, ["sweep", "--grid", axes[0], "--grid", axes[1], "--out", str(tmp_path / "b"),
                                  "--scheduler", cluster.scheduler_address, "--rel-gap", "0.05",
                                  "--time-limit", "60", "--tornado", "0", "--no-progress"])
    assert res.exit_code == 0, res.output
    pd.testing.assert_frame_equal(_stable(read_store(tmp_path / "b")), _stable(serial.frame), check_exact=True)


@pytest.mark.parametrize("spec", ["C_I=1:2", "C_I=a:b:3", "X=1:2:3", "C_I=1:2:0"])
def test_malformed_grid_exit_2_one_line_nothing_written(tmp_path, spec):
    out = tmp_path / "s"
    res = runner.invoke(app, ["sweep", "--grid", spec, "--out", str(out), *FAST])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--grid" in lines[0] and spec in lines[0] and "Traceback" not in res.output
    assert not out.exists()


def test_unreachable_scheduler_exit_2_nothing_written(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "s"
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:2:2", "--out", str(out), "--scheduler",
                              f"tcp://127.0.0.1:{port}", "--no-pomdp", "--tornado", "0", "--no-progress"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0]
    assert not out.exists()


def test_store_of_an_incompatible_version_exit_2_untouched(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "--grid", "C_I=1:2:2", "--out", str(out), *FAST]
    assert runner.invoke(app, args).exit_code == 0
    marker = out / "_sweep.json"
    meta = json.loads(marker.read_text())
    meta["schema_version"] = 999
    marker.write_text(json.dumps(meta))
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert "incompatible version" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    # a store of another sweep is refused the same way
    meta["schema_version"] = 1
    marker.write_text(json.dumps(meta))
    res = runner.invoke(app, ["sweep", "--grid", "C_I=1:5:2", "--out", str(out), *FAST])
    assert res.exit_code == 2 and "different sweep" in res.stderr


def test_grid_with_an_invalid_corner_exit_2_nothing_written(tmp_path):
    out = tmp_path / "s"
    # p_HO = 0.5 with p_HI = 0.5 leaves p_HH < 0: only a mixed corner of the grid is invalid
    res = runner.invoke(app, ["sweep", "--grid", "p_HO=0.5:0.1:3", "--grid", "p_HI=0.1:0.5:3", "--out", str(out),
                              *FAST])
    assert res.exit_code == 2 and "--grid" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists()
