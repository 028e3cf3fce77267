"""`cbm diagnose --method envelope --report DIR` as a person sees it: report.html in headless Chromium.

Every envelope-spectrum figure decodes (the page's own script counts decoded images into
``data-images-*`` attributes on <body>), the verdict table has one filled row per recording, and a
page with one corrupted image reports it (negative control). Skips without Chromium, as the policy
report's browser test does; the report directory is checked to be all-or-nothing either way.
"""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app

from ..cli._cli import one_line_error
from ..cli.test_envelope import site  # noqa: F401  (the calibrated machine and its recordings)
from .test_browser import CHROMIUM, _body_attrs, _run

runner = CliRunner()
pytestmark = pytest.mark.slow  # a calibration, a diagnosis and two Chromium runs: about 30 s


@pytest.fixture(scope="module")
def report(site, tmp_path_factory):  # noqa: F811
    d = tmp_path_factory.mktemp("report")
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(site / "test.npz"), "--out", str(d / "bank.csv"), "--no-plots",
                              "--report", str(d / "rep")])
    assert res.exit_code == 0, res.output
    return d / "rep"


def test_the_report_has_a_figure_and_a_row_per_recording(report):
    figs = sorted((report / "figures").glob("ses_*.png"))
    assert len(figs) == 6 and all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in figs)
    html = (report / "report.html").read_text()
    assert html.count("Verdict: ") == 6 and "BPFO" in html


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not found (install Debian's `chromium`)")
def test_every_spectrum_decodes_and_the_verdict_table_is_filled(report, tmp_path):
    dom = _run(["--dump-dom", (report / "report.html").as_uri()], tmp_path)
    assert dom.returncode == 0, dom.stderr[-2000:]
    attrs = _body_attrs(dom.stdout)
    assert attrs.get("data-images-total") == attrs.get("data-images-decoded") == "6"
    assert attrs.get("data-images-ok") == "true"
    body = re.search(r'<table[^>]*data-table="verdicts"[^>]*>(.*?)</table>', dom.stdout, flags=re.S).group(1)
    assert len(re.findall(r"<tr[^>]*>\s*<td", body)) == 6
    assert all(c.strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", body, flags=re.S))


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not found (install Debian's `chromium`)")
def test_a_corrupted_spectrum_is_detected(report, tmp_path):
    page = tmp_path / "broken.html"
    text = (report / "report.html").read_text()
    page.write_text(text.replace("data:image/png;base64,iVBOR", "data:image/png;base64,AAAAA", 1))
    attrs = _body_attrs(_run(["--dump-dom", page.as_uri()], tmp_path).stdout)
    assert attrs.get("data-images-ok") == "false" and attrs.get("data-images-decoded") == "5"


def test_a_report_directory_that_is_in_use_is_refused_before_anything_is_written(site, tmp_path):  # noqa: F811
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(site / "test.npz"), "--out", str(tmp_path / "bank.csv"),
                              "--report", str(tmp_path / "rep")])
    one_line_error(res, "--report", "not a previous cbm diagnose report")
    assert not (tmp_path / "bank.csv").exists() and sorted(p.name for p in (tmp_path / "rep").iterdir()) == [
        "notes.txt"]
