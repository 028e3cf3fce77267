"""The report renderer: files, round trips, self-containment, validation and failure policy."""

from __future__ import annotations

import base64
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.output import figures as plots
from analysis.output.render import Report, ReportSection, format_value, render_html, render_markdown, write_report
from cbm_common import InputError


@pytest.fixture(scope="module")
def figures(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("figs")
    tau = pd.DataFrame({"policy": ["TBR"] * 6 + ["TBI"] * 6, "tau": list(range(1, 7)) * 2,
                        "cost_rate": [7.0, 6.0, 5.75, 5.67, 5.8, 6.0, 4.5, 4.52, 4.6, 4.7, 4.8, 4.9]})
    eta = pd.DataFrame({"policy": ["CBR1"] * 5 + ["CBR2"] * 5, "eta": [0.3, 0.4, 0.5, 0.7, 0.9] * 2,
                        "cost_rate": [5.0, 4.4, 4.6, 5.5, 6.0, 4.2, 4.0, 4.1, 4.3, 4.5]})
    return {
        "tau": plots.plot_tau_curves(tau, d / "tau.png", bounds={"oracle": 2.5}),
        "eta": plots.plot_eta_curves(eta, d / "eta.png", bounds={"POMDP optimum": 3.9}),
    }


def _report(figures: dict[str, Path]) -> Report:
    t = pd.DataFrame({"policy": ["TBR(tau=4)", "CBR0"], "cost_rate": [5.6653, np.nan], "cycles": [100, 200]})
    e = pd.DataFrame({"policy": ["CBR0"], "excess": [1.25]})
    return Report(
        "Test report",
        [
            ReportSection("First section", "Some *text*.", tables={"costs": t}, figures={"tau": figures["tau"]},
                          captions={"costs": "Cost rates"}),
            ReportSection("Second", tables={"excess": e}, figures={"eta": figures["eta"]},
                          display={"excess": pd.DataFrame({"policy": ["CBR0"], "excess": ["+1.25 ± 0.01"]})}),
        ],
        meta={"seed": "7"},
    )


def test_write_report_files_round_trip(tmp_path, figures):
    rep = _report(figures)
    files = write_report(rep, tmp_path)
    expected = {"report.md", "report.html", "tables/costs.csv", "tables/costs.parquet", "tables/excess.csv",
                "tables/excess.parquet", "figures/tau.png", "figures/eta.png"}
    assert set(files) == expected
    assert all(p.is_file() for p in files.values())
    original = rep.sections[0].tables["costs"]
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "tables/costs.parquet"), original)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "tables/costs.csv"), original)
    # the saved file holds the numeric frame, not its display form
    assert pd.read_csv(tmp_path / "tables/excess.csv")["excess"].tolist() == [1.25]
    assert (tmp_path / "figures/tau.png").read_bytes() == figures["tau"].read_bytes()
    assert not list(tmp_path.rglob(".*.tmp*")), "no temporary files left behind"


def test_html_is_self_contained_and_embeds_the_pngs(figures):
    html = render_html(_report(figures))
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:|#)""", html), "only data: URIs and anchors"
    assert "http://" not in html and "https://" not in html
    uris = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(uris) == 2
    decoded = {base64.b64decode(u) for u in uris}
    assert decoded == {figures["tau"].read_bytes(), figures["eta"].read_bytes()}
    # tables: formatted numbers, NaN as a dash, the display version where given
    assert "5.6653" in html and "–" in html and "+1.25 ± 0.01" in html
    assert html.count('data-table="costs"') == 1 and html.count('data-table="excess"') == 1
    assert '<section id="first-section">' in html and 'href="#second"' in html
    assert "<em>text</em>" in html


def test_markdown_links_figures_and_shows_tables(figures):
    md = render_markdown(_report(figures))
    assert md.startswith("# Test report\n")
    assert "![tau](figures/tau.png)" in md and "![eta](figures/eta.png)" in md
    assert "## First section" in md and "## Second" in md
    row = next(line for line in md.splitlines() if "TBR(tau=4)" in line)
    assert "5.6653" in row and "100" in row
    assert "+1.25 ± 0.01" in md and "*Cost rates*" in md


def test_names_must_be_unique_and_safe(figures):
    t = pd.DataFrame({"a": [1]})
    with pytest.raises(InputError, match="used twice"):
        Report("r", [ReportSection("A", tables={"x": t}), ReportSection("B", tables={"x": t})])
    with pytest.raises(InputError, match="letters, digits"):
        ReportSection("A", tables={"bad name/..": t})
    with pytest.raises(InputError, match="no table of that name"):
        ReportSection("A", tables={"x": t}, display={"y": t})
    with pytest.raises(InputError, match="must not be empty"):
        ReportSection("  ")
    with pytest.raises(InputError, match="DataFrame"):
        ReportSection("A", tables={"x": [1, 2]})


@pytest.mark.parametrize("content", [None, b"GIF89a not a png"])
def test_bad_figure_fails_before_anything_is_written(tmp_path, content):
    fig = tmp_path / "in" / "f.png"
    fig.parent.mkdir()
    if content is not None:
        fig.write_bytes(content)
    out = tmp_path / "out"
    out.mkdir()
    rep = Report("r", [ReportSection("A", tables={"t": pd.DataFrame({"a": [1]})}, figures={"f": fig})])
    with pytest.raises(InputError, match="report.figure"):
        write_report(rep, out)
    assert [p for p in out.rglob("*") if p.is_file()] == []


def test_missing_out_dir_is_an_input_error(tmp_path, figures):
    with pytest.raises(InputError, match="--out"):
        write_report(_report(figures), tmp_path / "nope")


def test_with_sections_appends():
    rep = Report("r", [ReportSection("A")])
    rep2 = rep.with_sections(ReportSection("B"), ReportSection("C"))
    assert [s.title for s in rep2.sections] == ["A", "B", "C"] and len(rep.sections) == 1


@pytest.mark.parametrize(
    ("value", "text"),
    [(5.66531, "5.6653"), (math.nan, "–"), (None, "–"), (123.456, "123.46"), (np.int64(3), "3"),
     (float("inf"), "∞"), (1e-7, "1.00e-07"), (0.0, "0.0000"), ("CBR0", "CBR0"),
     (-5.0e-18, "0.0000"), (8.33e-18, "0.0000"), (7.04e-6, "7.04e-06")],  # round-off shows as 0, small values stay
)
def test_format_value(value, text):
    assert format_value(value) == text


HOSTILE = ["<img src=x onerror=alert(1)>", "[click](javascript:alert(1))", "a|b", "<script>alert(2)</script>",
           "**bold**", "`tick"]


def test_report_md_escapes_user_text_like_report_html():
    """A viewer that renders inline HTML (markdown-it with html on) shows every name as its characters:
    no element and no link comes out of them, and a table keeps its columns."""
    from markdown_it import MarkdownIt

    frame = pd.DataFrame({"state": HOSTILE, "P(next = <b>)": np.arange(len(HOSTILE), dtype=float)})
    rep = Report(HOSTILE[0], [ReportSection(f"States {HOSTILE[3]}", f"The state {HOSTILE[0]} is new; `code <i>`.",
                                            tables={"states": frame}, captions={"states": HOSTILE[1]})],
                 meta={"state": HOSTILE[3]})
    md = render_markdown(rep)
    shown = MarkdownIt("commonmark", {"html": True}).enable("table").render(md)
    assert "<img" not in shown and "<script" not in shown and "<b>" not in shown and "<a " not in shown
    for name in HOSTILE:  # the text itself survives, HTML-escaped once by the renderer
        assert name.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;") in shown
    assert shown.count("<tr>") == len(HOSTILE) + 1 and all(row.count("<td") == 2 for row in
                                                          shown.split("<tbody>")[1].split("</tr>")[:-1])
    assert "<code>code &lt;i&gt;</code>" in shown  # a code span in the prose stays a code span
