"""Static equilibrium against Stribeck's closed form, and the step-size guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbm_common import InputError
from simulator.geometry import BearingGeometry
from simulator.statics import check_step, healthy_forces, linear_stiffness, static_equilibrium


@pytest.mark.parametrize("load", [(-100.0, 0.0), (-90.0, 12.0), (-110.0, -15.0), (30.0, 70.0)])
@pytest.mark.parametrize("theta0", [0.0, 0.4, 2.0])
def test_equilibrium_balances_the_load(load, theta0):
    g = BearingGeometry()
    xy = static_equilibrium(g, *load, theta0)
    assert np.allclose(healthy_forces(g, *xy, theta0), load, rtol=0, atol=1e-6)
    # the shaft moves towards the load by more than the clearance
    assert np.dot(xy, load) / np.hypot(*load) > g.clearance_m


def test_stribeck_zero_clearance():
    # zero clearance, ball 0 on the load line, Z = 7: only balls 0 and +-1 are loaded and
    # F_r = Q_max (1 + 2 cos^2.5(2 pi / 7))  (Stribeck), Q_max = K delta_0^1.5
    g = BearingGeometry(clearance_m=0.0)
    fr = 100.0
    xy = static_equilibrium(g, -fr, 0.0, math.pi)
    q_max = fr / (1 + 2 * math.cos(2 * math.pi / 7) ** 2.5)
    delta0 = (q_max / g.stiffness_n_m15) ** (2 / 3)
    assert xy[0] == pytest.approx(-delta0, rel=1e-8)
    assert xy[1] == pytest.approx(0.0, abs=1e-15)


def test_stiffness_is_the_force_jacobian():
    g = BearingGeometry()
    xy = static_equilibrium(g, -100.0, 5.0, 0.3)
    k = linear_stiffness(g, *xy, 0.3)
    h = 1e-10
    num = np.column_stack([(healthy_forces(g, *(xy + h * e), 0.3) - healthy_forces(g, *(xy - h * e), 0.3)) / (2 * h)
                           for e in np.eye(2)])
    assert np.allclose(k, num, rtol=1e-5)
    # scale from bearing-physics.md: 3-4e7 N/m at 100 N
    assert 2.5e7 < np.max(np.linalg.eigvalsh(k)) < 5e7


def test_step_guard():
    g = BearingGeometry()
    xy = static_equilibrium(g, -100.0, 0.0, 0.0)
    lam = check_step(g, 1.0, 500.0, *xy, 0.0, 1e-5)
    assert 2 * math.pi * 700 < lam < 2 * math.pi * 1300  # natural frequency about 1 kHz for M = 1 kg
    with pytest.raises(InputError, match="step too large"):
        check_step(g, 1.0, 500.0, *xy, 0.0, 2.5 / lam)
