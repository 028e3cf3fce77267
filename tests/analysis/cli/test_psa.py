"""`cbm psa`: the report against the library, resuming, bad [psa] input, an unreachable scheduler."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from PIL import Image
from typer.testing import CliRunner

from analysis.cli.app import app
from analysis.psa.draws import PSASettings, parse_psa, run_psa
from analysis.psa.summary import summarize
from analysis.sweeps.runner import read_store
from cbm_pomdp.case import load_case

runner = CliRunner()
FAST = ["--no-pomdp", "--workers", "1", "--no-progress"]

CONFIG = """
[model]
step = "1 week"
[costs]
inspection = 2.0
preventive = 10.0
corrective = 50.0
[psa]
transition = { concentration = 300 }
[psa.costs]
inspection = { dist = "lognormal", median = 2.0, sdlog = 0.3 }
corrective = { dist = "uniform", low = 40, high = 60 }
"""


@pytest.fixture
def config(tmp_path):
    p = tmp_path / "case.toml"
    p.write_text(CONFIG)
    return p


@pytest.mark.slow
def test_report_matches_the_library_and_resumes(tmp_path, config):
    out = tmp_path / "r"
    res = runner.invoke(app, ["psa", "--config", str(config), "--draws", "4", "--out", str(out),
                              "--format", "json", *FAST])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    assert (summary["n_draws"], summary["n_computed"]) == (4, 4)
    case = load_case(config)
    lib = run_psa(case, parse_psa(tomllib.loads(CONFIG), case), 4, None, PSASettings(pomdp=False), progress=False)
    expect, tables = summarize(lib)
    for key in ("p_optimal", "evpi", "evpi_fixed", "monitoring", "base_policies", "steps_per_year"):
        assert summary[key] == json.loads(json.dumps(expect[key])), key
    assert summary["evpi"]["per_year"] == pytest.approx(summary["evpi"]["per_step"] * 365.25 / 7)
    # the store beside the report, readable as one table; the report's tables hold rows
    store = tmp_path / "r-draws"
    assert len(pd.read_parquet(store)) == 4
    for name in ("psa_p_optimal", "psa_p_optimal_fixed", "psa_evpi", "psa_ceac", "psa_draws", "psa_mean_cost",
                 "psa_convergence"):
        assert len(pd.read_csv(out / "tables" / f"{name}.csv")) > 0
    pd.testing.assert_frame_equal(pd.read_parquet(out / "tables" / "psa_ceac.parquet"), tables["psa_ceac"])
    # every figure of the HTML decodes as a PNG
    html = (out / "report.html").read_text()
    uris = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(uris) == 5
    for u in uris:
        img = Image.open(io.BytesIO(base64.b64decode(u)))
        img.load()
        assert img.format == "PNG" and img.size[0] > 100
    # more draws on the same store: only the new ones are computed, the first ones kept
    again = runner.invoke(app, ["psa", "--config", str(config), "--draws", "6", "--out", str(out),
                                "--format", "json", *FAST])
    assert again.exit_code == 0, again.output
    s2 = json.loads(again.stdout)
    assert (s2["n_computed"], s2["n_reused"]) == (2, 4)
    draws = pd.read_parquet(out / "tables" / "psa_draws.parquet")
    first = tables["psa_draws"].drop(columns="seconds")
    pd.testing.assert_frame_equal(draws.iloc[:4].drop(columns="seconds"), first)


BAD = [
    ('transition = { concentration = -1 }', "psa.transition.concentration"),
    ('[psa.costs]\ncorrective = { dist = "uniform", low = 90, high = 50 }', "psa.costs.corrective.high"),
    ('[psa.costs]\ninspection = { dist = "beta", a = 1, b = 2 }', "psa.costs.inspection.dist"),
]


@pytest.mark.parametrize(("body", "field"), BAD)
def test_bad_psa_entry_exits_2_naming_the_field_and_writes_nothing(tmp_path, body, field):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[costs]\ncorrective = 50.0\n[psa]\n" + body + "\n")
    out = tmp_path / "r"
    res = runner.invoke(app, ["psa", "--config", str(cfg), "--draws", "2", "--out", str(out), *FAST])
    assert res.exit_code == 2
    assert field in res.stderr and "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "r-draws").exists()


def test_bad_options_exit_2(tmp_path, config):
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x.txt").write_text("mine")
    for extra, field in ((["--wtp", "5:1:3"], "--wtp"), (["--out", str(tmp_path / "busy")], "--out"),
                         (["--store", str(tmp_path / "r" / "inside")], "--out")):
        args = ["psa", "--config", str(config), "--draws", "2", "--out", str(tmp_path / "r"), *FAST, *extra]
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and field in res.stderr, (extra, res.output)
    assert (tmp_path / "busy" / "x.txt").read_text() == "mine"
    assert not (tmp_path / "r").exists()


def test_unreachable_scheduler_fails_fast(tmp_path, config):
    with socket.socket() as s:  # a free port: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    res = runner.invoke(app, ["psa", "--config", str(config), "--draws", "2", "--out", str(tmp_path / "r"),
                              "--scheduler", f"tcp://127.0.0.1:{port}", "--no-pomdp", "--no-progress"])
    assert res.exit_code == 2 and "--scheduler" in res.stderr
    assert time.monotonic() - t0 < 10
    assert not (tmp_path / "r").exists() and not (tmp_path / "r-draws").exists()


@pytest.mark.slow
def test_dask_scheduler_gives_the_serial_draws(tmp_path, config):
    distributed = pytest.importorskip("distributed")
    serial = tmp_path / "a"
    res = runner.invoke(app, ["psa", "--config", str(config), "--draws", "3", "--out", str(serial), *FAST])
    assert res.exit_code == 0, res.output
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None,
                                  protocol="tcp", host="127.0.0.1") as cluster:
        res = runner.invoke(app, ["psa", "--config", str(config), "--draws", "3", "--out", str(tmp_path / "b"),
                                  "--scheduler", cluster.scheduler_address, "--no-pomdp", "--no-progress"])
    assert res.exit_code == 0, res.output
    a = pd.read_parquet(tmp_path / "a-draws").drop(columns="seconds")
    b = pd.read_parquet(tmp_path / "b-draws").drop(columns="seconds")
    pd.testing.assert_frame_equal(a.sort_values("point_id").reset_index(drop=True),
                                  b.sort_values("point_id").reset_index(drop=True))


def test_one_draw_writes_strict_json(tmp_path, config):
    out = tmp_path / "r"
    res = runner.invoke(app, ["psa", "--config", str(config), "--draws", "1", "--out", str(out), "--wtp", "0:3:4",
                              "--format", "json", *FAST])
    assert res.exit_code == 0, res.output
    text = (out / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    # one draw: the fixed decision is that draw's cheapest fixed policy, so its EVPI is 0; no standard error
    assert summary["evpi"]["se"] is None and summary["evpi_fixed"]["per_step"] == 0.0
    assert len(pd.read_csv(out / "tables" / "psa_ceac.csv")) == 4


def test_a_store_of_another_psa_is_refused_naming_store(tmp_path, config):
    args = ["psa", "--config", str(config), "--draws", "1", "--store", str(tmp_path / "s"), *FAST]
    assert runner.invoke(app, [*args, "--out", str(tmp_path / "r1")]).exit_code == 0
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "r2"), "--seed", "1"])
    assert res.exit_code == 2 and "--store" in res.stderr and "different" in res.stderr
    assert not (tmp_path / "r2").exists()


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="kill -9 as an operating system delivers it")
def test_a_killed_run_resumes_with_the_same_draws(tmp_path, config):
    store, n = tmp_path / "s", 40
    args = ["psa", "--config", str(config), "--draws", str(n), "--store", str(store), *FAST]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[3]),
                                                        os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-c", "from analysis.cli.app import main; main()", *args, "--out", str(tmp_path / "r1")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 60
        while not list(store.glob("part-*.parquet")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    kept = len(read_store(store))
    assert 0 < kept < n
    assert not (tmp_path / "r1").exists()  # no report from the killed run
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "r2"), "--format", "json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert (s["n_reused"], s["n_computed"]) == (kept, n - kept)
    case = load_case(config)
    fresh = run_psa(case, parse_psa(tomllib.loads(CONFIG), case), n, None, PSASettings(pomdp=False), progress=False)
    got = read_store(store).rename(columns={"point_id": "draw"}).drop(columns="seconds")
    pd.testing.assert_frame_equal(got, fresh.frame.drop(columns="seconds"))
