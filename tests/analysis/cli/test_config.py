"""`cbm config show` round-trips through CBMProblem, and `cbm --version` reports the package."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.model import CBMProblem

runner = CliRunner()


def test_config_show_round_trips(tmp_path):
    res = runner.invoke(app, ["config", "show"])
    assert res.exit_code == 0, res.output
    path = tmp_path / "c.toml"
    path.write_text(res.stdout)
    problem = CBMProblem.from_toml(path)
    paper = CBMProblem.paper()
    np.testing.assert_array_equal(problem.transition, paper.transition)
    assert (problem.c_i, problem.c_c) == (2.0, 50.0)
    np.testing.assert_array_equal(problem.c_p, [10.0] * 4)


def test_config_show_rejects_bad_config_with_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[costs]\npreventive = -1.0\n")
    res = runner.invoke(app, ["config", "show", "--config", str(path)])
    assert res.exit_code == 2
    assert "costs.preventive" in res.stderr and "-1.0" in res.stderr
    assert "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1


def test_version():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.startswith("cbm-pomdp ")


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["solve", "--resolution", "0"], ["--resolution", "'0'"]),
        (["evaluate", "--bogus"], ["--bogus"]),
        (["nosuch"], ["nosuch"]),
    ],
)
def test_click_usage_errors_are_one_line_exit_2(argv, needles):
    """The console entry point turns Click's multi-line usage blocks into the project's one-line errors."""
    proc = subprocess.run([sys.executable, "-m", "analysis.cli", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert all(n in lines[0] for n in needles)
    assert proc.stdout == ""


def test_missing_pomdp_file_names_the_option(tmp_path):
    res = runner.invoke(app, ["solve", "--pomdp", str(tmp_path / "none.POMDP")])
    assert res.exit_code == 2
    assert "--pomdp" in res.stderr and "none.POMDP" in res.stderr


def test_config_show_prints_and_checks_the_simulator_sections(tmp_path):
    import tomllib

    path = tmp_path / "sim.toml"
    path.write_text("[bearing]\nn_balls = 9\n[operation]\nfs_hz = 48000.0\n"
                    "[transfer]\nresonances = [[9000.0, 0.03, 10.0]]\n")
    res = runner.invoke(app, ["config", "show", "--config", str(path)])
    assert res.exit_code == 0, res.output
    shown = tomllib.loads(res.stdout)
    assert shown["bearing"]["n_balls"] == 9 and shown["operation"]["fs_hz"] == 48000.0
    assert shown["operation"]["speed_rpm"] == 1200.0  # defaults filled in
    assert shown["transfer"]["resonances"] == [[9000.0, 0.03, 10.0]] and "model" in shown
    for bad, field in (("[operation]\nspeedrpm = 3.0\n", "operation.speedrpm"),
                       ("[bearing]\nballs = 3\n", "bearing.balls"),
                       ("[transfer]\nresonances = [[9000.0, 2.0, 10.0]]\n", "damping")):
        path.write_text(bad)
        res = runner.invoke(app, ["config", "show", "--config", str(path)])
        assert res.exit_code == 2 and field in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_calibrate_writes_a_machine_config_the_simulator_reads(tmp_path):
    from simulator import Operation, simulate
    from simulator.machine import Background, Resonance, TransferPath, load_machine

    op = Operation(fs_hz=40000.0, duration_s=0.3, noise_std_m_s2=0.0)
    healthy = simulate(None, n=4, operation=op, transfer=TransferPath((Resonance(7000.0, 0.04, 8.0),)),
                       background=Background(2.0), channels=1, seed=2)
    healthy.write(tmp_path / "h.npz")
    out = tmp_path / "machine.toml"
    res = runner.invoke(app, ["calibrate", "--healthy", str(tmp_path / "h.npz"), "--out", str(out), "--format", "json"])
    assert res.exit_code == 0, res.output
    tp, bg = load_machine(out)
    assert abs(tp.resonances[0].frequency_hz - 7000.0) < 100 and bg.broadband_m_s2 > 0
    res = runner.invoke(app, ["calibrate", "--healthy", str(tmp_path / "h.npz"), "--out", str(tmp_path / "m.txt")])
    assert res.exit_code == 2 and ".toml" in res.stderr


def test_config_show_keeps_fit_and_psa_and_checks_psa(tmp_path):
    """[fit] and [psa] belong to later commands: printed back as written (a round trip gives the same
    tables), and a bad [psa] entry is refused as `cbm psa` refuses it."""
    import tomllib

    from cbm_pomdp.case import example_text

    body = example_text("pump") + (
        "\n[fit]\nlogs = \"x.csv\"\nlog_likelihood = -1.5\n"
        "\n[psa]\ntransition = { concentration = 50 }\n[psa.costs]\n"
        "corrective = { dist = \"uniform\", low = 90, high = 150 }\n")
    path = tmp_path / "c.toml"
    path.write_text(body)
    res = runner.invoke(app, ["config", "show", "--config", str(path)])
    assert res.exit_code == 0, res.output
    shown, given = tomllib.loads(res.stdout), tomllib.loads(body)
    assert shown["fit"] == given["fit"] and shown["psa"] == given["psa"]
    path.write_text(body.replace("high = 150", "high = 80"))
    res = runner.invoke(app, ["config", "show", "--config", str(path)])
    assert res.exit_code == 2 and "psa.costs.corrective" in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1
