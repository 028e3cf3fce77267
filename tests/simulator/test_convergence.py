"""The default RK4 step is converged: halving it changes RMS and spectrum by less than 1 %."""

from __future__ import annotations

import numpy as np
import pytest

from simulator.config import Operation
from simulator.convergence import relative_changes, step_convergence
from simulator.defects import Defect


def test_relative_changes_closed_form():
    rng = np.random.default_rng(0)
    b = rng.standard_normal((2, 256))
    rms, spec = relative_changes(1.01 * b, b)
    assert rms == pytest.approx(0.01) and spec == pytest.approx(0.01)


def test_default_step_is_converged():
    op = Operation(duration_s=0.25)
    defects = [Defect(), Defect("outer", 0.8, -90), Defect("inner", 0.5, -45), Defect("ball", 0.8, -90)]
    study = step_convergence(defects, [op.steps_per_sample], op, seed=1)
    assert study["dt_s"].iloc[0] == pytest.approx(op.step_s) and op.step_s <= op.dt_s
    assert (study["rms_change"] < 0.01).all() and (study["spectrum_change"] < 0.01).all(), study
    # and the study is sensitive: a 4x coarser step (no anti-alias margin left) changes more
    coarse = step_convergence(defects[1:2], [1], op, seed=1)
    assert coarse["spectrum_change"].iloc[0] > study["spectrum_change"].iloc[1]
