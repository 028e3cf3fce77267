"""``cbm simulate``: the CLI writes what the library computes; bad input exits 2 with no file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from simulator import Defect, Operation, load_signals, simulate

runner = CliRunner()
SHORT = ["--duration", "0.01", "--no-progress"]


def test_single_signal_matches_library(tmp_path):
    out = tmp_path / "one.npz"
    res = runner.invoke(app, ["simulate", "--defect", "inner", "--width", "0.5", "--position", "0", "--noise", "0.2",
                              "--out", str(out), "--seed", "4", "--format", "json", *SHORT])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["n_signals"] == 1 and summary["labels"]["I"] == 1
    bank = load_signals(out)
    op = Operation(duration_s=0.01, noise_std_m_s2=0.2)
    lib = simulate(defect=Defect("inner", 0.5, 0.0), operation=op, seed=4)
    assert np.array_equal(bank.signals, lib.signals)
    assert bank.header["operation"]["noise_std_m_s2"] == 0.2


def test_protocol_and_overrides(tmp_path):
    out = tmp_path / "r.npz"
    res = runner.invoke(app, ["simulate", "--protocol", "random", "--n", "8", "--mix", "0.5,0.5,0,0",
                              "--signals-per-defect", "2", "--n-balls", "9", "--fs", "10000", "--clearance", "5",
                              "--out", str(out), *SHORT])
    assert res.exit_code == 0, res.output
    bank = load_signals(out)
    assert list(bank.meta["label"]).count("H") == 4 and set(bank.meta["label"]) == {"H", "O"}
    assert bank.fs_hz == 10000 and bank.signals.shape == (8, 2, 100)
    assert bank.header["bearing"]["n_balls"] == 9 and bank.header["bearing"]["clearance_m"] == pytest.approx(5e-6)


@pytest.mark.parametrize(
    "args, field",
    [
        (["--defect", "outer", "--width", "0"], "width"),
        (["--defect", "ball", "--width", "11.27"], "width"),
        (["--defect", "crack", "--width", "0.5"], "defect"),
        (["--defect", "outer"], "--width"),
        (["--fs", "2000", "--dt", "1e-3"], "step too large"),
        (["--duration", "-1"], "duration"),
        (["--fs", "-5"], "fs_hz"),
        (["--protocol", "paper"], "--protocol"),
        (["--protocol", "random"], "--n"),
        (["--width", "0.5"], "--width"),  # no --defect: would silently simulate a healthy bearing
        (["--defect", "none", "--position", "0"], "--position"),
        (["--protocol", "paper-test", "--width", "0.5"], "--width"),  # ignored by a protocol
        (["--protocol", "paper-test", "--defect", "outer"], "--defect"),
    ],
)
def test_bad_input_exits_2_without_file(tmp_path, args, field):
    out = tmp_path / "x.npz"
    res = runner.invoke(app, ["simulate", *args, "--out", str(out), "--no-progress"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and field in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("target, problem", [("missing/x.npz", "does not exist"), ("adir", "is a directory"),
                                             ("x.txt", ".npz")])
def test_unwritable_output(tmp_path, target, problem):
    (tmp_path / "adir").mkdir()
    res = runner.invoke(app, ["simulate", "--out", str(tmp_path / target), *SHORT])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and "--out" in lines[0] and problem in lines[0], res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir"]


def test_help_defaults_are_the_library_defaults():
    """The "[value]" that ends an option's help is the Operation/BearingGeometry default in the option's unit."""
    import inspect
    import re

    from analysis.cli.commands.simulate import _OVERRIDES
    from simulator import BearingGeometry

    cmd = next(c for c in app.registered_commands if c.name == "simulate")
    params = inspect.signature(cmd.callback).parameters
    tables = {"bearing": BearingGeometry().to_dict(), "operation": Operation().to_dict()}
    for opt, (section, key, factor) in _OVERRIDES.items():
        shown = re.search(r"\[([^\]]+)\]\.?$", params[opt].default.help)
        assert shown, opt
        value = tables[section][key[0] if isinstance(key, tuple) else key]
        if isinstance(value, str):
            assert shown.group(1) == value, opt
        else:
            assert float(shown.group(1)) * (factor or 1) == pytest.approx(value, rel=1e-12), opt


def test_config_show_sections_load_back(tmp_path):
    from simulator import BearingGeometry, load_config

    res = runner.invoke(app, ["config", "show"])
    assert res.exit_code == 0
    path = tmp_path / "c.toml"
    path.write_text(res.stdout)
    assert load_config(path) == (BearingGeometry(), Operation())
    # and a config file drives the simulation
    path.write_text(res.stdout.replace("noise_std_m_s2 = 0.5", "noise_std_m_s2 = 0.0"))
    out = tmp_path / "h.npz"
    assert runner.invoke(app, ["simulate", "--config", str(path), "--out", str(out), *SHORT]).exit_code == 0
    assert load_signals(out).header["operation"]["noise_std_m_s2"] == 0.0


# ---------------------------------------------------------------------- real machines, bad input
def test_one_channel_ranges_machine_config_and_merge(tmp_path):
    cfg = tmp_path / "machine.toml"
    cfg.write_text("[operation]\nfs_hz = 40000.0\n[transfer]\nresonances = [[9000.0, 0.03, 10.0]]\n"
                   "[background]\nbroadband_m_s2 = 1.0\n")
    a, b, m = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "m.npz"
    res = runner.invoke(app, ["simulate", "--protocol", "random", "--n", "8", "--channels", "1", "--config", str(cfg),
                              "--position-range", "-120,-60", "--depth-range", "1,20", "--out", str(a), *SHORT])
    assert res.exit_code == 0, res.output
    bank = load_signals(a)
    assert bank.signals.shape[1] == 1 and bank.fs_hz == 40000.0
    assert bank.header["transfer"]["resonances"] == [[9000.0, 0.03, 10.0]]
    faults = bank.meta[bank.meta["defect"] != "none"]
    assert faults["position_deg"].between(-120, -60).all()
    res = runner.invoke(app, ["simulate", "--protocol", "random", "--n", "8", "--channels", "1", "--config", str(cfg),
                              "--seed", "1", "--out", str(b), *SHORT])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["simulate", "--merge", str(a), "--merge", str(b), "--out", str(m)])
    assert res.exit_code == 0, res.output
    merged = load_signals(m)
    assert len(merged) == 16 and merged.header["protocol"] == "merged"
    ids = merged.meta["defect_id"].to_numpy()
    assert len(set(ids[:8][ids[:8] >= 0]) & set(ids[8:][ids[8:] >= 0])) == 0


@pytest.mark.parametrize("args, field", [
    (["--duration", "1e6"], "size"),
    (["--speed", "1e9"], "speed_rpm"),
    (["--defect", "bogus"], "--defect"),
    (["--channels", "3"], "--channels"),
    (["--protocol", "random", "--n", "4", "--depth-range", "5"], "--depth-range"),
    (["--position-range", "0,10"], "--position-range"),
])
def test_absurd_or_wrong_requests_are_refused_up_front(tmp_path, args, field):
    out = tmp_path / "x.npz"
    res = runner.invoke(app, ["simulate", "--out", str(out), "--no-progress", *args])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and field in lines[0], res.stderr
    assert not out.exists()


def test_severity_range_matches_the_library_and_is_checked(tmp_path):
    out = tmp_path / "s.npz"
    args = ["simulate", "--protocol", "random", "--n", "4", "--mix", "0,1,0,0", "--signals-per-defect", "1",
            "--duration", "0.1", "--position-range", "-100,-80", "--severity-range", "1.2,1.5", "--seed", "3",
            "--out", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    bank = load_signals(out)
    lib = simulate("random", n=4, mix=(0, 1, 0, 0), signals_per_defect=1, seed=3, operation=Operation(duration_s=0.1),
                   position_range_deg=(-100.0, -80.0), severity_range=(1.2, 1.5))
    assert np.array_equal(bank.signals, lib.signals)
    assert np.allclose(bank.meta["severity"], lib.meta["severity"]) and np.all(bank.meta["severity"] > 1.15)
    res = runner.invoke(app, [*args[:-4], "--severity-range", "0.5,2", "--out", str(tmp_path / "bad.npz")])
    assert res.exit_code == 2 and "--severity-range" in res.stderr and not (tmp_path / "bad.npz").exists()


# ---------------------------------------------------------------------- what would be ignored or corrupt
@pytest.mark.parametrize("args, flag", [
    (["--protocol", "paper-train", "--position-range", "-10,10"], "--position-range"),
    (["--protocol", "paper-train", "--width-range", "0.3,0.4"], "--width-range"),
    (["--protocol", "paper-train", "--depth-range", "1,20"], "--depth-range"),
    (["--protocol", "random", "--n", "4", "--position-range", "-inf,inf"], "--position-range"),
    (["--protocol", "paper-test", "--width-range", "0.3,nan"], "--width-range"),
])
def test_ranges_that_would_be_ignored_or_overflow_are_refused(tmp_path, args, flag):
    from tests.analysis.cli._cli import one_line_error

    out = tmp_path / "x.npz"
    one_line_error(runner.invoke(app, ["simulate", "--out", str(out), *args, *SHORT]), flag)
    assert not out.exists()


def test_the_library_refuses_ranges_paper_train_would_ignore():
    from cbm_common import InputError
    from simulator.dataset import plan

    with pytest.raises(InputError, match="position_range_deg"):
        plan("paper-train", position_range_deg=(-10.0, 10.0))
    with pytest.raises(InputError, match="position_range_deg"):
        plan("random", n=4, position_range_deg=(-np.inf, np.inf))
    assert len(plan("paper-train", position_range_deg=(-90.0, 90.0))) == 270  # the default: nothing ignored


def test_merge_refuses_a_file_twice_its_own_output_and_non_finite_signals(tmp_path):
    from tests.analysis.cli._cli import one_line_error

    a = tmp_path / "a.npz"
    assert runner.invoke(app, ["simulate", "--n", "2", "--out", str(a), *SHORT]).exit_code == 0
    before = a.read_bytes()
    out = tmp_path / "m.npz"
    # the same file under another spelling, and through a link
    link = tmp_path / "link.npz"
    link.symlink_to(a)
    for second in (tmp_path / "." / "a.npz", link):
        one_line_error(runner.invoke(app, ["simulate", "--merge", str(a), "--merge", str(second), "--out", str(out)]),
                       "--merge", "twice")
        assert not out.exists()
    b = tmp_path / "b.npz"
    assert runner.invoke(app, ["simulate", "--n", "2", "--seed", "1", "--out", str(b), *SHORT]).exit_code == 0
    one_line_error(runner.invoke(app, ["simulate", "--merge", str(b), "--merge", str(a), "--out", str(a)]),
                   "--out", "must not overwrite")
    assert a.read_bytes() == before
    z = dict(np.load(a))
    z["signals"] = z["signals"].copy()
    z["signals"][1, 0, 3] = np.nan
    bad = tmp_path / "nan.npz"
    np.savez(bad, **z)
    line = one_line_error(runner.invoke(app, ["simulate", "--merge", str(a), "--merge", str(bad), "--out", str(out)]),
                          "nan.npz", "non-finite")
    assert "signal 1" in line and not out.exists()
