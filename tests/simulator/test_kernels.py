"""The compiled RK4 kernel against an independent adaptive integration of the same model."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.config import Operation
from simulator.defects import Defect
from simulator.geometry import BearingGeometry
from simulator.reference import integrate_reference
from simulator.signal import prepare, simulate_batch

G = BearingGeometry()
OP = Operation(duration_s=0.025, settle_s=0.01, slip_jitter=0.01)


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize(
    "defect, op",
    [
        (Defect("outer", 0.5, -90), OP),
        (Defect("inner", 0.8, -90), OP),
        (Defect("ball", 0.5, -90), OP),
        (Defect("ball", 0.5, -90), OP.replace(ball_kinematics="paper")),
    ],
)
@pytest.mark.slow
def test_kernel_matches_solve_ivp(defect, op):
    # default step: within the 1 % accuracy the step was chosen for; half of it: 10x closer
    for q, tol in ((op.steps_per_sample, 1e-2), (2 * op.steps_per_sample, 1e-3)):
        opq = op.replace(dt_s=1.000001 / (q * op.fs_hz))
        ref = integrate_reference(prepare([defect], [11], G, opq), 0, G, opq, method="DOP853", rtol=1e-9)
        sig, _ = simulate_batch([defect], [11], G, opq, noise=False)
        assert _rel(sig[0], ref) < tol, q
    # the window holds defect strikes: the signal is far from the healthy one
    healthy, _ = simulate_batch([Defect()], [11], G, op, noise=False)
    assert _rel(healthy[0], ref) > 0.3


def test_rectangular_dent_converges_to_solve_ivp():
    # a rectangular dent makes the force jump, so fixed-step RK4 is only first order at the jumps:
    # the error must fall as the step falls
    d = Defect("outer", 0.5, -90)
    errors = []
    for q in (4, 16):
        op = OP.replace(profile="rectangular", dt_s=1.000001 / (q * OP.fs_hz))
        ref = integrate_reference(prepare([d], [11], G, op), 0, G, op, method="DOP853", rtol=1e-9)
        sig, _ = simulate_batch([d], [11], G, op, noise=False)
        errors.append(_rel(sig[0], ref))
    assert errors[1] < 0.5 * errors[0] and errors[1] < 0.01, errors


def test_threads_do_not_change_the_result():
    defects = [Defect(), Defect("outer", 0.5, -90), Defect("inner", 0.3, 0), Defect("ball", 0.8, 45)] * 2
    seeds = list(range(len(defects)))
    one, _ = simulate_batch(defects, seeds, G, OP, workers=1)
    two, _ = simulate_batch(defects, seeds, G, OP, workers=2)
    assert np.array_equal(one, two)


def test_compiled_decimation_equals_resample_poly():
    from simulator.signal import _integrate, decimate

    defects = [Defect("outer", 0.8, -90), Defect("ball", 0.3, 10)]
    prep = prepare(defects, [1, 2], G, OP)
    full = _integrate(prep, np.arange(2), G, OP)
    ref = decimate(full, OP.steps_per_sample)[:, :, prep.n_settle: prep.n_settle + OP.n_samples]
    sig, _ = simulate_batch(defects, [1, 2], G, OP, noise=False)
    assert sig.shape == ref.shape
    assert np.max(np.abs(sig - ref)) < 1e-6 * np.max(np.abs(ref))  # float32 rounding only
