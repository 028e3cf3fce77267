"""Operating conditions: validation, TOML round trip, derived step."""

from __future__ import annotations

import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from cbm_common import InputError
from simulator.config import Operation, default_sections, load_config
from simulator.geometry import BearingGeometry


def test_defaults_and_derived_step():
    op = Operation()
    assert (op.speed_rpm, op.speed_std_rpm, op.load_x_n, op.load_x_std_n, op.load_y_n, op.load_y_std_n) == (
        1200.0, 12.0, -100.0, 10.0, 0.0, 10.0)
    assert op.steps_per_sample == 3 and op.step_s == pytest.approx(1 / 60000) and op.n_samples == 20000


@given(dt=st.floats(1e-7, 1e-3), fs=st.floats(1e3, 1e5))
def test_step_never_exceeds_request(dt, fs):
    op = Operation(dt_s=dt, fs_hz=fs, duration_s=1.0)
    assert op.step_s <= dt * (1 + 1e-9)
    assert op.steps_per_sample == 1 or op.step_s > dt / 2 * (1 - 1e-9)


@pytest.mark.parametrize("kw", [{"duration_s": -1.0}, {"fs_hz": 0.0}, {"dt_s": -1e-5}, {"noise_std_m_s2": -0.1},
                                {"mass_kg": 0.0}, {"profile": "square"}, {"ball_kinematics": "x"},
                                {"slip_jitter": 0.5}, {"speed_rpm": float("nan")}, {"duration_s": 1e-4}])
def test_bad_operation(kw):
    with pytest.raises(InputError):
        Operation(**kw)


def test_toml_round_trip(tmp_path):
    sections = default_sections()
    sections["bearing"]["n_balls"] = 9
    sections["operation"]["noise_std_m_s2"] = 0.1
    sections["model"] = {"ignored": True}  # other stages' sections are ignored
    path = tmp_path / "c.toml"
    path.write_text(tomli_w.dumps(sections))
    g, op = load_config(path)
    assert g == BearingGeometry(n_balls=9) and op == Operation(noise_std_m_s2=0.1)
    assert load_config(None) == (BearingGeometry(), Operation())


def test_bad_config_files(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[operation\n")
    with pytest.raises(InputError, match="TOML"):
        load_config(bad)
    bad.write_text("[operation]\nspeed = 3\n")
    with pytest.raises(InputError, match="operation.speed"):
        load_config(bad)
