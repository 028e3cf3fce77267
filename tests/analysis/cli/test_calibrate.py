"""``cbm calibrate``: the speed it writes is one ``cbm simulate`` accepts, else it is refused up front."""

from __future__ import annotations

import math

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from tests.analysis.cli._cli import one_line_error

runner = CliRunner()


@pytest.fixture(scope="module")
def healthy(tmp_path_factory):
    from simulator import Operation, simulate

    op = Operation(fs_hz=20000.0, duration_s=0.3, noise_std_m_s2=0.2)
    path = tmp_path_factory.mktemp("cal") / "h.npz"
    simulate(None, n=2, operation=op, channels=1, seed=3).write(path)
    return path


# the simulator's limit at 20 kHz with its 7-ball bearing: Z f_r < fs / 4, i.e. 60 * 20000 / (4 * 7) rpm
LIMIT = 60 * 20000 / (4 * 7)


@pytest.mark.parametrize("rpm, needle", [("-1200", "-1200.0"), ("0", "positive"), ("nan", "nan"), ("inf", "inf"),
                                         ("1e9", f"below {LIMIT:g} rpm"),
                                         (str(math.ceil(LIMIT)), f"below {LIMIT:g} rpm")])
def test_a_speed_simulate_would_refuse_is_refused_with_no_file(tmp_path, healthy, rpm, needle):
    out = tmp_path / "machine.toml"
    one_line_error(runner.invoke(app, ["calibrate", "--healthy", str(healthy), "--rpm", rpm, "--out", str(out)]),
                   "--rpm", needle)
    assert not out.exists()


def test_a_manifest_speed_is_checked_naming_its_row(tmp_path, healthy):
    (tmp_path / "m.csv").write_text(f"path,rpm\n{healthy},1500\n{healthy.with_name('h2.npz')},1e9\n")
    healthy.with_name("h2.npz").write_bytes(healthy.read_bytes())
    out = tmp_path / "machine.toml"
    one_line_error(runner.invoke(app, ["calibrate", "--manifest", str(tmp_path / "m.csv"), "--out", str(out)]),
                   "manifest row 1.rpm", f"below {LIMIT:g} rpm")
    assert not out.exists()


def test_an_accepted_speed_gives_a_machine_file_simulate_reads(tmp_path, healthy):
    out = tmp_path / "machine.toml"
    res = runner.invoke(app, ["calibrate", "--healthy", str(healthy), "--rpm", "1750", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "speed_rpm = 1750.0" in out.read_text()
    bank = tmp_path / "s.npz"
    res = runner.invoke(app, ["simulate", "--config", str(out), "--duration", "0.01", "--no-progress", "--out",
                              str(bank)])
    assert res.exit_code == 0, res.output


def test_a_flat_recording_is_refused_not_calibrated_to_nan(tmp_path, healthy):
    import numpy as np

    np.save(tmp_path / "dead.npy", np.zeros((1, 6000)))
    out = tmp_path / "machine.toml"
    res = runner.invoke(app, ["calibrate", "--healthy", str(healthy), "--healthy", str(tmp_path / "dead.npy"),
                              "--fs", "20000", "--out", str(out)])
    one_line_error(res, "--healthy", "flat", "dead.npy")
    assert not out.exists()
