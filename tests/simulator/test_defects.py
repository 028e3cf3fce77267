"""Defect geometry: depth cap, angular widths, angle convention, validation."""

from __future__ import annotations

import math

import pytest

from cbm_common import InputError
from simulator.defects import Defect, angular_width, depth_cap, position_to_frame
from simulator.geometry import BearingGeometry

G = BearingGeometry()


@pytest.mark.parametrize("w_mm, cap_um", [(0.3, 2.0), (0.5, 5.5), (0.8, 14.2)])
def test_depth_cap_published(w_mm, cap_um):
    assert depth_cap(w_mm * 1e-3, G.ball_diameter_m) * 1e6 == pytest.approx(cap_um, abs=0.05)


def test_depth_cap_is_the_sagitta():
    # small-width limit of the chord sagitta: u ~ w^2 / (4 d)
    w = 1e-5
    assert depth_cap(w, G.ball_diameter_m) == pytest.approx(w * w / (4 * G.ball_diameter_m), rel=1e-6)
    assert Defect("outer", 0.8, 0, depth_m=3e-6).effective_depth(G, 50e-6) == 3e-6
    assert Defect("outer", 0.8, 0).effective_depth(G, 50e-6) == pytest.approx(depth_cap(0.8e-3, G.ball_diameter_m))


def test_angular_widths():
    w = 0.5e-3
    assert angular_width("outer", w, G) == pytest.approx(w / 27.33e-3)
    assert angular_width("inner", w, G) == pytest.approx(w / 16.06e-3)
    assert angular_width("ball", w, G) == pytest.approx(2 * math.asin(w / 11.27e-3))


def test_angle_convention():
    # -90 deg (mean load direction) is -x in the simulator frame, +90 deg is +x
    assert math.cos(position_to_frame(-90)) == pytest.approx(-1)
    assert math.cos(position_to_frame(90)) == pytest.approx(1)
    assert math.sin(position_to_frame(0)) == pytest.approx(-1)


@pytest.mark.parametrize("kw", [{"kind": "crack"}, {"kind": "outer", "width_mm": 0.0},
                                {"kind": "inner", "width_mm": -0.1}, {"kind": "ball", "width_mm": 0.5, "depth_m": 0.0},
                                {"kind": "ball", "width_mm": float("inf")}])
def test_bad_defects(kw):
    with pytest.raises(InputError):
        Defect(**kw)


def test_width_must_be_below_ball_diameter():
    with pytest.raises(InputError, match="ball diameter"):
        Defect("ball", 11.27).check(G)
    Defect("ball", 11.0).check(G)
    assert Defect().label == "H" and Defect("inner", 0.3).label == "I"
