"""Characteristic frequencies against the published values and the closed-form identities."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from simulator.geometry import BearingGeometry
from simulator.kinematics import characteristic_frequencies


def test_published_values_at_1200_rpm():
    f = characteristic_frequencies(BearingGeometry(), 1200.0)
    assert f.shaft == 20.0
    assert f.ftf == pytest.approx(7.4026, abs=5e-5)
    assert f.bpfo == pytest.approx(51.818, abs=5e-4)
    assert f.bpfi == pytest.approx(88.182, abs=5e-4)
    assert f.bsf == pytest.approx(35.903, abs=5e-4)
    assert 2 * f.bsf == pytest.approx(71.806, abs=1e-3)


@given(
    z=st.integers(3, 12),
    d=st.floats(2e-3, 15e-3),
    ratio=st.floats(2.5, 10.0),
    alpha=st.floats(0.0, 40.0),
    rpm=st.floats(60.0, 6000.0),
)
def test_identities(z, d, ratio, alpha, rpm):
    D = d * ratio
    if z * d >= math.pi * D:
        return
    g = BearingGeometry(n_balls=z, pitch_diameter_m=D, ball_diameter_m=d, contact_angle_deg=alpha)
    f = characteristic_frequencies(g, rpm)
    assert f.bpfo + f.bpfi == pytest.approx(z * f.shaft, rel=1e-12)
    assert f.bpfo == pytest.approx(z * f.ftf, rel=1e-12)
    assert 0 < f.ftf < f.shaft / 2 and f.bpfo < f.bpfi
    # inner-race pass frequency = Z (f_r - FTF): balls overtaken by the rotating inner race
    assert f.bpfi == pytest.approx(z * (f.shaft - f.ftf), rel=1e-12)
    # frequencies scale linearly with speed
    assert characteristic_frequencies(g, 2 * rpm).bsf == pytest.approx(2 * f.bsf, rel=1e-12)
