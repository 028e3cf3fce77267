"""The sweep's figures draw the numbers they are given: the tornado's bars and the value-of-information curves
are read back from the figure and compared with the input frame."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from matplotlib.patches import Rectangle

from analysis.sweeps import figures


@pytest.fixture
def drawn(monkeypatch):
    """The figure each plot function saves (captured before it is written)."""
    seen = {}
    real = figures.save_png

    def capture(fig, path):
        seen["fig"] = fig
        return real(fig, path)

    monkeypatch.setattr(figures, "save_png", capture)
    return seen


def _png(path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tornado_bars_span_from_the_base_to_each_end(tmp_path, drawn):
    frame = pd.DataFrame({"parameter": ["C_C", "C_I"], "low": [25.0, 1.0], "high": [75.0, 3.0],
                          "g_low": [3.0, 3.2], "g_high": [4.1, 3.5], "g_base": [3.3, 3.3]})
    path = figures.plot_tornado(frame, tmp_path / "t.png")
    assert _png(path)
    bars = [p for p in drawn["fig"].axes[0].patches if isinstance(p, Rectangle)]
    ends = sorted((round(b.get_x(), 9), round(b.get_x() + b.get_width(), 9)) for b in bars)
    want = sorted((3.3, round(3.3 + (g - 3.3), 9)) for g in (3.0, 4.1, 3.2, 3.5))
    assert [tuple(sorted(e)) for e in ends] == [tuple(sorted(w)) for w in want]
    # rows keep the frame's order (tornado() sorts the largest swing first): the first row is drawn highest
    top_y = max(b.get_y() for b in bars)
    np.testing.assert_allclose(sorted(b.get_width() for b in bars if b.get_y() == top_y), [3.0 - 3.3, 4.1 - 3.3])


def test_value_of_information_curves_follow_the_frame_in_x_order(tmp_path, drawn):
    frame = pd.DataFrame({"C_I": [3.0, 1.0, 2.0], "g_no_diag": [5.0, 4.0, 4.5], "g_pomdp": [3.6, 3.0, 3.3],
                          "g_oracle": [2.6, 2.4, 2.5]})
    figures.plot_voi(frame, "C_I", tmp_path / "v.png", observations="the vendor's matrix")
    lines = {ln.get_label(): ln for ln in drawn["fig"].axes[0].get_lines()}
    order = np.argsort(frame["C_I"].to_numpy())
    for col, label in (("g_no_diag", "no diagnostics (inspections only)"),
                       ("g_pomdp", "with the vendor's matrix (POMDP optimum)"), ("g_oracle", "perfect information")):
        np.testing.assert_array_equal(lines[label].get_xdata(), frame["C_I"].to_numpy()[order])
        np.testing.assert_array_equal(lines[label].get_ydata(), frame[col].to_numpy()[order])
