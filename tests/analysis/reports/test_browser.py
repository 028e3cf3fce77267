"""The report as a person sees it: report.html rendered by headless Chromium.

A fixture report (small DataFrames and real figures from :mod:`analysis.output.figures`) is written with
:func:`analysis.output.render.write_report`, loaded from disk in headless Chromium, and checked in the DOM
that Chromium dumps after the page's load event: every <img> decoded (``naturalWidth > 0``, recorded
by the page's own script in ``data-images-*`` attributes on <body>) and every table has rows. A
screenshot is taken and checked to be a PNG of the window size. A broken image must be detected
(negative control), so the check can fail. The report that :func:`analysis.studies.reproduce.reproduce`
writes (tiny sizes, seconds) gets the same checks: its six figures (confusion matrix, posterior
bars, cost against eta and tau, policy costs, excess) decode and its eight tables have rows. So does
the report of ``cbm report`` on the pump example (:mod:`analysis.reports.policy`): five figures (one
of them the optimal policy in belief space), twelve tables, no empty cell.

Skips with a clear message when Chromium is absent (``.ci/run`` installs Debian's ``chromium``).
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.output import figures as plots
from analysis.output.render import Report, ReportSection, write_report

WINDOW = (1200, 2400)
_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome")


def _chromium() -> str | None:
    env = os.environ.get("CBM_CHROMIUM")
    for c in ((env,) if env else ()) + _CANDIDATES:
        path = shutil.which(c) if not os.path.isabs(c) else (c if os.access(c, os.X_OK) else None)
        if path:
            return path
    return None


CHROMIUM = _chromium()
pytestmark = [
    pytest.mark.slow,  # a browser run per test
    pytest.mark.skipif(CHROMIUM is None,
                       reason="headless Chromium not found (install Debian's `chromium`; .ci/run does so when it can)"),
]


def _run(args: list[str], tmp: Path) -> subprocess.CompletedProcess:
    base = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--user-data-dir={tmp / 'profile'}", "--virtual-time-budget=5000"]
    return subprocess.run(base + args, capture_output=True, text=True, timeout=90, check=False)


def _fixture_report(d: Path) -> Report:
    tau = pd.DataFrame({"policy": ["TBR"] * 8 + ["TBI"] * 8, "tau": list(range(1, 9)) * 2,
                        "cost_rate": [8.0, 6.4, 5.75, 5.67, 5.71, 5.9, 6.0, 6.1,
                                      4.5, 4.52, 4.6, 4.7, 4.8, 4.9, 5.0, 5.1]})
    costs = pd.DataFrame({"policy": ["TBR(tau=4)", "TBI(tau=1)", "CBR0", "POMDP"],
                          "exact": [5.6653, 4.5, 5.62, np.nan], "mc": [5.66, 4.51, 5.6, 3.9]})
    costs["mc_lo"], costs["mc_hi"] = costs["mc"] - 0.03, costs["mc"] + 0.03
    excess = pd.DataFrame({"policy": ["TBR(tau=4)", "TBI(tau=1)", "CBR0"], "inspection": [-0.4, 1.6, -0.4],
                           "preventive": [0.3, 0.1, 2.1], "corrective": [1.9, -0.5, -0.2]})
    excess["excess"] = excess[["inspection", "preventive", "corrective"]].sum(axis=1)
    figs = {
        "cost_vs_tau": plots.plot_tau_curves(tau, d / "tau.png", bounds={"oracle": 2.5}),
        "policy_costs": plots.plot_policy_costs(costs, d / "costs.png", bounds={"oracle": 2.5}),
        "excess": plots.plot_excess(excess, d / "excess.png"),
    }
    return Report("Browser check", [
        ReportSection("Costs", "Exact and **Monte Carlo** cost rates.", tables={"costs": costs},
                      figures={"policy_costs": figs["policy_costs"], "cost_vs_tau": figs["cost_vs_tau"]}),
        ReportSection("Excess", tables={"excess": excess, "tau_curve": tau}, figures={"excess": figs["excess"]}),
    ], meta={"seed": "0"})


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("browser")
    (tmp / "src").mkdir()
    (tmp / "out").mkdir()
    report = _fixture_report(tmp / "src")
    write_report(report, tmp / "out")
    html = tmp / "out" / "report.html"
    dom = _run(["--dump-dom", html.as_uri()], tmp)
    shot = tmp / "screenshot.png"
    snap = _run([f"--screenshot={shot}", f"--window-size={WINDOW[0]},{WINDOW[1]}", html.as_uri()], tmp)
    return {"report": report, "dom": dom, "shot": shot, "snap": snap, "tmp": tmp}


def _body_attrs(dom: str) -> dict[str, str]:
    body = re.search(r"<body([^>]*)>", dom)
    assert body, "no <body> in the dumped DOM"
    return dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(1)))


def test_every_figure_decodes(rendered):
    dom = rendered["dom"]
    assert dom.returncode == 0, dom.stderr[-2000:]
    attrs = _body_attrs(dom.stdout)
    n_figs = sum(len(s.figures) for s in rendered["report"].sections)
    assert attrs.get("data-images-total") == str(n_figs)
    assert attrs.get("data-images-decoded") == str(n_figs)
    assert attrs.get("data-images-ok") == "true"


def test_no_table_is_empty(rendered):
    dom = rendered["dom"].stdout
    tables = re.findall(r'<table[^>]*data-table="([^"]+)"[^>]*>(.*?)</table>', dom, flags=re.S)
    expected = {n: len(t) for s in rendered["report"].sections for n, t in s.tables.items()}
    assert {n for n, _ in tables} == set(expected)
    for name, body in tables:
        rows = re.findall(r"<tr[^>]*>\s*<td", body)
        assert len(rows) == expected[name] > 0, name
        cells = re.findall(r"<td[^>]*>(.*?)</td>", body, flags=re.S)
        assert all(c.strip() for c in cells), f"empty cell in table {name}"


def test_screenshot_is_a_png_of_the_window(rendered):
    snap, shot = rendered["snap"], rendered["shot"]
    assert snap.returncode == 0, snap.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == WINDOW
    # not blank: a rendered page compresses far worse than a uniform one (~ a few kB)
    assert len(data) > 50_000
    keep = os.environ.get("CBM_KEEP_SCREENSHOT")
    if keep:
        shutil.copyfile(shot, keep)


def test_a_broken_image_is_detected(rendered):
    """Negative control: the same page with one image's data corrupted reports the failure."""
    tmp = rendered["tmp"]
    html = (tmp / "out" / "report.html").read_text()
    junk = "A" * 40
    broken = re.sub(r'src="data:image/png;base64,[^"]{40}', f'src="data:image/png;base64,{junk}',
                    html, count=1)
    assert broken != html
    page = tmp / "broken.html"
    page.write_text(broken)
    dom = _run(["--dump-dom", page.as_uri()], tmp)
    attrs = _body_attrs(dom.stdout)
    assert attrs.get("data-images-ok") == "false"
    n_figs = sum(len(s.figures) for s in rendered["report"].sections)
    assert attrs.get("data-images-decoded") == str(n_figs - 1)


# ---------------------------------------------------------------------- the real `cbm reproduce` report
_REPRODUCE_FIGURES = ("confusion", "posteriors", "cost_vs_eta", "cost_vs_tau", "policy_costs", "excess")
_REPRODUCE_TABLES = ("recommendation", "table3", "bounds", "excess", "tau_curves", "eta_curves", "diagnostics",
                     "timings")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> dict:
    """The report that ``reproduce`` writes (tiny sizes: seconds), rendered by Chromium."""
    from analysis.studies.reproduce import ReproduceConfig, reproduce

    tmp = tmp_path_factory.mktemp("reproduce-browser")
    res = reproduce(tmp / "rep", seed=1, progress=False, config=ReproduceConfig.tiny())
    dom = _run(["--dump-dom", (res.out_dir / "report.html").as_uri()], tmp)
    return {"result": res, "dom": dom}


def _every_figure_decoded(dom, names) -> None:
    """The page shows exactly these figures and every one of them decoded."""
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert set(re.findall(r'data-figure="([^"]+)"', dom.stdout)) == set(names)
    attrs = _body_attrs(dom.stdout)
    assert attrs.get("data-images-decoded") == attrs.get("data-images-total") == str(len(names))
    assert attrs.get("data-images-ok") == "true"


def _tables_filled(dom, names) -> dict[str, str]:
    """The page has exactly these tables, each with rows and no empty cell; ``name -> HTML body``."""
    tables = dict(re.findall(r'<table[^>]*data-table="([^"]+)"[^>]*>(.*?)</table>', dom.stdout, flags=re.S))
    assert set(tables) == set(names)
    for name, body in tables.items():
        assert re.findall(r"<tr[^>]*>\s*<td", body), f"table {name} has no rows"
        cells = re.findall(r"<td[^>]*>(.*?)</td>", body, flags=re.S)
        assert all(c.strip() for c in cells), f"empty cell in table {name}"
    return tables


def test_reproduce_report_shows_every_figure(reproduced):
    _every_figure_decoded(reproduced["dom"], _REPRODUCE_FIGURES)


def test_reproduce_report_has_no_empty_table(reproduced):
    tables = _tables_filled(reproduced["dom"], _REPRODUCE_TABLES)
    t3 = reproduced["result"].table3
    assert len(re.findall(r"<tr[^>]*>\s*<td", tables["table3"])) == len(t3)


# ---------------------------------------------------------------------- the real `cbm report` report
_POLICY_REPORT_FIGURES = ("policy_costs", "excess", "cost_vs_tau", "cost_vs_eta", "explain_belief_space")
_POLICY_REPORT_TABLES = ("recommendation", "states", "labels", "policies", "bounds", "excess", "curves", "timings",
                         "settings", "explain_decision_table", "explain_depths", "explain_rule")


@pytest.fixture(scope="module")
def policy_reported(tmp_path_factory) -> dict:
    """The report that ``cbm report`` writes for the pump example (2,000 cycles: seconds), rendered by Chromium."""
    from analysis.reports.policy import policy_report
    from analysis.reports.policy_sections import write_policy_report
    from cbm_pomdp.case import example

    tmp = tmp_path_factory.mktemp("policy-report-browser")
    res = policy_report(example("pump"), mc_cycles=2000, time_limit=20.0, progress=False)
    files = write_policy_report(res, tmp / "rep")
    dom = _run(["--dump-dom", files["report.html"].as_uri()], tmp)
    return {"result": res, "dom": dom}


def test_policy_report_shows_every_figure(policy_reported):
    _every_figure_decoded(policy_reported["dom"], _POLICY_REPORT_FIGURES)


def test_policy_report_has_no_empty_table(policy_reported):
    tables = _tables_filled(policy_reported["dom"], _POLICY_REPORT_TABLES)
    n = len(policy_reported["result"].policies)
    assert len(re.findall(r"<tr[^>]*>\s*<td", tables["policies"])) == n
    # the user's state names are in the rendered page
    for name in ("worn", "severe"):
        assert name in policy_reported["dom"].stdout
