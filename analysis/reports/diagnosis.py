"""The report of ``cbm diagnose --method envelope --report DIR``: what an analyst looks at, per recording.

One HTML page (and its Markdown, tables and figures, :mod:`analysis.reports`) with, for every
recording of the run: the verdict (the majority of its windows' ``pred``), the mean posterior, the
indicators (standardised ``t`` and carrier peak ratios, medians over the windows) and the squared-
envelope spectrum in shaft orders of its most telling window (the one where the verdict's family,
or for a healthy verdict the largest indicator, stands out most), with BPFO, BPFI +- 1, 2 BSF +- FTF
and FTF markers at the speed the indicators found. At most :data:`MAX_FIGURES` spectra are drawn
(the first recordings); the tables keep every recording.

The directory is built under a temporary name beside ``DIR`` and renamed at the end, so a failed
run leaves nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.output.render import Report, ReportSection, write_report
from analysis.output.staging import OutputKind, check_output_dir, staged_dir
from cbm_common import InputError, atomic_output

__all__ = ["DIAGNOSIS_REPORT", "MAX_FIGURES", "check_report_dir", "write_diagnosis_report"]

#: Recordings whose envelope spectrum is drawn.
MAX_FIGURES = 40


#: The report directory of ``cbm diagnose --report`` (a previous one may be replaced).
DIAGNOSIS_REPORT = OutputKind("cbm diagnose report", "cbm-diagnosis-report", "diagnosis-report.json")


def check_report_dir(report_dir: str | Path) -> Path:
    """``report_dir`` must be missing, empty or a previous diagnosis report (nothing else is overwritten)."""
    return check_output_dir(report_dir, DIAGNOSIS_REPORT, field="--report")


def _verdicts(frame: pd.DataFrame, classes: tuple[str, ...]) -> pd.DataFrame:
    rows = []
    for rec, g in frame.groupby("recording", sort=True):
        counts = g["pred"].astype(str).value_counts()
        top = counts[counts == counts.max()].index.tolist()
        mean = g[[f"p_{c}" for c in classes]].mean()
        verdict = top[0] if len(top) == 1 else max(top, key=lambda c: mean.get(f"p_{c}", -1.0))
        row = {"recording": int(rec), "name": str(g["recording_name"].iloc[0]), "windows": len(g),
               "verdict": verdict, "share": float(counts.max() / len(g))}
        if "state" in g.columns:
            row["true state"] = str(g["state"].iloc[0])
        row.update({f"P({c})": float(mean[f"p_{c}"]) for c in classes})
        row.update({f"t_{c}": float(g[f"t_{c}"].median()) for c in classes[1:]})
        row.update({f"peak_{c}": float(g[f"peak_{c}"].median()) for c in classes[1:] if f"peak_{c}" in g.columns})
        if "ood_score" in g.columns:
            row["ood_score"] = float(g["ood_score"].median())
        rows.append(row)
    return pd.DataFrame(rows)


def write_diagnosis_report(frame: pd.DataFrame, model, report_dir: str | Path, title: str = "") -> Path:
    """Write the report of an envelope-method bank ``frame`` (from
    :func:`diagnostics.predict.diagnose_envelope` with ``keep_spectra=True``) into ``report_dir``."""
    from diagnostics.envelope import FAMILIES, fault_orders
    from diagnostics.plots import plot_envelope_orders

    out = check_report_dir(report_dir)
    if "spectra" not in frame.attrs:
        raise InputError("report_dir", str(out), "the bank has no envelope spectra (diagnose with the envelope method)")
    ses, df = frame.attrs["spectra"]
    ind = frame.attrs["indicators"]
    classes = tuple(model.classes)
    table = _verdicts(frame, classes)
    base = fault_orders(model.geometry)
    with staged_dir(out, "--report", DIAGNOSIS_REPORT.what) as (tmp, scratch):
        figdir = scratch / "figures"
        figdir.mkdir()
        sections = []
        t_cols = [f"t_{c}" for c in classes[1:]]
        for k, row in table.head(MAX_FIGURES).iterrows():
            g = frame.index[frame["recording"] == row["recording"]].to_numpy()
            fam = row["verdict"] if row["verdict"] in FAMILIES else classes[1 + int(np.argmax(
                frame.loc[g, t_cols].median().to_numpy()))]
            w = g[int(np.argmax(frame.loc[g, f"t_{fam}"].to_numpy()))]
            j = FAMILIES.index(fam)
            shaft = float(frame.loc[w, "rpm"]) / 60.0 * float(ind.speed_factor[w, j])
            spec = ses[w, j]
            orders = np.arange(len(spec)) * df / shaft
            name = f"ses_{k}"
            plot_envelope_orders(orders, spec, base, figdir / f"{name}.png",
                                 title=f"{row['name']}, window at {float(frame.loc[w, 'window_start_s']):g} s, "
                                       f"band {ind.band_hz[w, j, 0]:.0f}-{ind.band_hz[w, j, 1]:.0f} Hz "
                                       f"({fam} lines)",
                                 n_harmonics=model.settings.n_harmonics)
            lines = [f"**Verdict: {row['verdict']}** ({row['share']:.0%} of {row['windows']} windows)"]
            if "true state" in row:
                lines.append(f"true state: {row['true state']}")
            lines.append("posterior " + ", ".join(f"P({c}) = {row[f'P({c})']:.3f}" for c in classes))
            lines.append("indicators (null sigmas) " + ", ".join(f"t_{c} = {row[f't_{c}']:.1f}" for c in classes[1:])
                         + "; carrier peaks over the local median " + ", ".join(
                             f"{c} {row[f'peak_{c}']:.1f}x" for c in classes[1:] if f"peak_{c}" in row))
            if "ood_score" in row:
                lines.append(f"ood_score {row['ood_score']:.2f} (1 = the 99th percentile of the calibration data)")
            sections.append(ReportSection(title=f"Recording {row['recording']}: {row['name']}",
                                          markdown="\n\n".join(lines), figures={name: figdir / f"{name}.png"},
                                          captions={name: "squared-envelope spectrum in shaft orders; dashed: "
                                                    "carriers, dotted: sidebands"}))
        intro = ReportSection(
            title="Verdicts",
            markdown=(f"{len(table)} recording(s), {len(frame)} window(s) of {model.duration_s:g} s at "
                      f"{model.fs_hz:g} Hz, method envelope (docs/diagnostics.md). Fault orders of the bearing: "
                      + ", ".join(f"{k} {v:.3f}" for k, v in base.items())
                      + (f". Spectra are drawn for the first {MAX_FIGURES} recordings." if len(table) > MAX_FIGURES
                         else ".")),
            tables={"verdicts": table})
        report = Report(title=title or "Envelope diagnosis", sections=(intro, *sections),
                        meta={"source": str(frame.attrs.get("source", "")), "classes": ", ".join(classes)})
        write_report(report, tmp)
        with atomic_output(tmp / DIAGNOSIS_REPORT.marker) as marker:
            marker.write_text(json.dumps({"kind": DIAGNOSIS_REPORT.kind, "recordings": len(table),
                                          "windows": len(frame)}, indent=2))
    return out
