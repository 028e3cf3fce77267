"""The feature band on simulator signals (needs the simulator; the full paper run is in benchmarks/).

Checks the physics behind the default cut-off (docs/diagnostics.md): below 2 kHz, inner-race, ball
and in-load-zone outer-race defects raise the spectrum around the contact resonance far above the
healthy level, while an outer-race dent outside the load zone (0 deg; -90 deg = load direction)
leaves it at the healthy level. The model cannot be better than this separation.
"""

from __future__ import annotations

import numpy as np
import pytest

simulator = pytest.importorskip("simulator")

from diagnostics.features import DEFAULT_F_CUTOFF_HZ, FeatureSpec, spectra  # noqa: E402


@pytest.fixture(scope="module")
def band_rms():
    cases = [("none", 0.0, 0.0), ("none", 0.0, 0.0), ("outer", 0.5, -90.0), ("outer", 0.5, 0.0),
             ("inner", 0.5, 0.0), ("ball", 0.5, 0.0)]
    defects = [simulator.Defect(kind, w, p) for kind, w, p in cases]
    x, _ = simulator.simulate_batch(defects, seeds=list(range(len(cases))), workers=1)
    spec = FeatureSpec(20000.0, x.shape[2], DEFAULT_F_CUTOFF_HZ)
    f = spectra(x, spec)
    band = (spec.freqs_hz >= 500) & (spec.freqs_hz <= DEFAULT_F_CUTOFF_HZ)
    return np.sqrt((f[:, :, band] ** 2).sum(axis=(1, 2)))


def test_fault_signatures_lie_inside_the_feature_band(band_rms):
    healthy = band_rms[:2].max()
    assert band_rms[2] > 3 * healthy  # outer race in the load zone
    assert band_rms[4] > 3 * healthy  # inner race
    assert band_rms[5] > 3 * healthy  # ball
    assert band_rms[3] < 1.5 * healthy  # outer race outside the load zone: looks healthy
