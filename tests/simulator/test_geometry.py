"""Bearing geometry: Table-1 values, guards, serialisation."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cbm_common import InputError
from simulator.geometry import BearingGeometry


def test_table1_values_and_derived_diameters():
    g = BearingGeometry()
    assert (g.n_balls, g.pitch_diameter_m, g.ball_diameter_m) == (7, 43.39e-3, 11.27e-3)
    assert g.clearance_m == 11.29e-6 and g.stiffness_n_m15 == 8.375e9 and g.contact_angle_deg == 0.0
    assert g.inner_race_diameter_m == pytest.approx(32.12e-3)
    assert g.outer_race_diameter_m == pytest.approx(54.66e-3)
    # a 6305 bearing: (bore 25 + OD 62) / 2 = 43.5 mm, so 43.39 mm is the pitch diameter
    assert abs(g.pitch_diameter_m - 43.5e-3) < 0.2e-3


def test_swapped_diameters_are_rejected():
    with pytest.raises(InputError, match="ball_diameter_m"):
        BearingGeometry(pitch_diameter_m=11.27e-3, ball_diameter_m=43.39e-3)


@pytest.mark.parametrize(
    "kw",
    [{"n_balls": 2}, {"n_balls": 7.0}, {"pitch_diameter_m": -1.0}, {"ball_diameter_m": 0.0},
     {"contact_angle_deg": 90.0}, {"clearance_m": -1e-6}, {"stiffness_n_m15": float("nan")}, {"n_balls": 20}],
)
def test_bad_geometry(kw):
    with pytest.raises(InputError):
        BearingGeometry(**kw)


def test_dict_round_trip_and_unknown_key():
    g = BearingGeometry(n_balls=9, clearance_m=5e-6)
    assert BearingGeometry.from_dict(g.to_dict()) == g
    with pytest.raises(InputError, match="bearing.diameter"):
        BearingGeometry.from_dict({"diameter": 1.0})


@given(d=st.floats(1e-3, 30e-3), D=st.floats(1e-3, 100e-3))
def test_guard_holds_for_any_diameters(d, D):
    if d < D and 7 * d < 3.14159 * D:
        assert BearingGeometry(pitch_diameter_m=D, ball_diameter_m=d).ratio < 1
    elif d >= D:
        with pytest.raises(InputError):
            BearingGeometry(pitch_diameter_m=D, ball_diameter_m=d)
