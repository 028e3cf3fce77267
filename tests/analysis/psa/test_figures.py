"""The PSA's figures draw the numbers they are given (read back from the figure)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.psa import figures


def test_p_optimal_bars_and_their_95_percent_error_bars(tmp_path, monkeypatch):
    seen = {}
    real = figures.save_png
    monkeypatch.setattr(figures, "save_png", lambda fig, path: (seen.setdefault("fig", fig), real(fig, path))[1])
    table = pd.DataFrame({"policy": ["TBR", "CBR0", "POMDP"], "p_optimal": [0.1, 0.3, 0.6], "se": [0.02, 0.04, 0.05]})
    path = figures.plot_p_optimal(table, tmp_path / "p.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
    ax = seen["fig"].axes[0]
    np.testing.assert_allclose([b.get_height() for b in ax.patches], table["p_optimal"])
    segments = ax.collections[0].get_segments()  # one vertical error bar per policy: p -/+ 1.96 se
    np.testing.assert_allclose(sorted(s[0][1] for s in segments), sorted(table["p_optimal"] - 1.96 * table["se"]))
    np.testing.assert_allclose(sorted(s[1][1] for s in segments), sorted(table["p_optimal"] + 1.96 * table["se"]))
    assert [t.get_text() for t in ax.get_xticklabels()] == ["TBR*", "CBR0", "POMDP*"]
