"""Step-size convergence study: how much do the RMS and the spectrum change when the step halves?

For a defect and an RK4 step h (the output rate fixed), the same signal (same seed, no noise) is
simulated with h and h/2, and two relative changes are reported:

* RMS:      |rms(h) − rms(h/2)| / rms(h/2), over both axes;
* spectrum: ||A(h) − A(h/2)||₂ / ||A(h/2)||₂, where A is the amplitude spectrum |rfft| of both
  axes up to the cut-off of the decimation filter (the output Nyquist frequency).

The default step (``Operation.dt_s``) is the largest one for which both stay below 1 %
(``docs/simulator.md`` records the study).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from simulator.config import Operation
from simulator.defects import Defect
from simulator.geometry import BearingGeometry
from simulator.signal import simulate_batch

__all__ = ["relative_changes", "step_convergence"]


def relative_changes(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(RMS change, spectrum change) of signal ``a`` relative to the reference ``b``, both (2, T)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ra, rb = np.sqrt(np.mean(a**2)), np.sqrt(np.mean(b**2))
    sa, sb = np.abs(np.fft.rfft(a, axis=-1)), np.abs(np.fft.rfft(b, axis=-1))
    return abs(ra - rb) / rb, float(np.linalg.norm(sa - sb) / np.linalg.norm(sb))


def step_convergence(
    defects: Sequence[Defect],
    steps_per_sample: Sequence[int],
    operation: Operation | None = None,
    geometry: BearingGeometry | None = None,
    seed: int = 0,
) -> pd.DataFrame:
    """Compare each q in ``steps_per_sample`` (step 1/(q fs)) with 2q, for every defect.

    Returns
    -------
    pandas.DataFrame
        Columns ``defect, width_mm, position_deg, q, dt_s, rms_change, spectrum_change``.
    """
    operation = operation or Operation()
    rows = []
    cache: dict[int, np.ndarray] = {}

    def run(q: int) -> np.ndarray:
        if q not in cache:
            op = operation.replace(dt_s=1.0 / (q * operation.fs_hz) * (1 + 1e-12))
            sig, _ = simulate_batch(list(defects), [seed] * len(defects), geometry, op, noise=False)
            cache[q] = sig.astype(float)
        return cache[q]

    for q in steps_per_sample:
        coarse, fine = run(q), run(2 * q)
        for i, d in enumerate(defects):
            rms, spec = relative_changes(coarse[i], fine[i])
            rows.append((d.kind, d.width_mm, d.position_deg, q, 1.0 / (q * operation.fs_hz), rms, spec))
    return pd.DataFrame(rows, columns=["defect", "width_mm", "position_deg", "q", "dt_s", "rms_change",
                                       "spectrum_change"])
