"""The diagnosis report (``cbm diagnose --method envelope --report DIR``) on synthetic bearing signals.

An envelope model is fitted on impulse trains at the Table-1 bearing's fault rates (no simulator, no
calibration: fast); its bank of eight recordings (two per label) is then written as a report. The
truths: the verdict of each recording is the majority of its windows' ``pred``, every recording drawn
gets one spectrum figure, and the output directory follows the one output contract (a previous report
is replaced, anything else is refused before a file is written).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.reports.diagnosis import DIAGNOSIS_REPORT, write_diagnosis_report
from cbm_common import InputError
from diagnostics.envelope import fit_envelope
from diagnostics.ingest import Recordings
from diagnostics.predict import diagnose_envelope

from ...diagnostics._synth import FS, GEOM, RPM, batch

LABELS = "HOIB"


@pytest.fixture(scope="module")
def diagnosed():
    faults = np.concatenate([batch(k, 8, 10 + i, amp=a) for i, k in enumerate("OIB") for a in (0.6, 1.0)])
    model = fit_envelope(batch("H", 16, 5), RPM, FS, GEOM, sim_healthy=batch("H", 24, 6), sim_healthy_rpm=RPM,
                         sim_faults=faults, sim_fault_labels=np.repeat(list("OIB"), 16), sim_fault_rpm=RPM)
    # eight recordings of 2 s (two windows of the model's 1 s each), two per label
    x = np.concatenate([np.concatenate([batch(k, 2, 40 + i, amp=0.8), batch(k, 2, 50 + i, amp=0.8)], axis=-1)
                        for i, k in enumerate(LABELS)])
    rec = Recordings(x, FS, np.repeat(np.arange(4), 2), None, pd.DataFrame({"speed_rpm": [RPM] * 8}), "synthetic")
    return model, diagnose_envelope(model, rec, rpm=RPM, keep_spectra=True)


def test_the_report_gives_each_recording_its_verdict_and_spectrum(diagnosed, tmp_path):
    model, frame = diagnosed
    out = write_diagnosis_report(frame, model, tmp_path / "rep", title="bench")
    verdicts = pd.read_csv(out / "tables" / "verdicts.csv")
    assert len(verdicts) == 8 and list(verdicts["windows"]) == [2] * 8
    for _, row in verdicts.iterrows():  # the verdict is the majority of the recording's windows
        counts = frame.loc[frame["recording"] == row["recording"], "pred"].astype(str).value_counts()
        assert row["verdict"] in set(counts.index[counts == counts.max()])
        assert row["share"] == pytest.approx(counts.max() / counts.sum())
    assert np.mean(verdicts["verdict"].to_numpy() == np.repeat(list(LABELS), 2)) >= 0.75
    assert sorted(p.name for p in (out / "figures").iterdir()) == [f"ses_{k}.png" for k in range(8)]
    html = (out / "report.html").read_text()
    assert html.count("Recording ") >= 8 and "Verdict:" in html and "BPFO" in html
    assert json.loads((out / DIAGNOSIS_REPORT.marker).read_text())["kind"] == DIAGNOSIS_REPORT.kind


def test_a_previous_report_is_replaced_and_anything_else_refused(diagnosed, tmp_path):
    model, frame = diagnosed
    frame = frame.loc[frame["recording"] < 2]  # two recordings are enough here (the spectra stay attached)
    out = tmp_path / "rep"
    write_diagnosis_report(frame, model, out)
    (out / "stale.txt").write_text("from the run before")
    write_diagnosis_report(frame, model, out)  # a previous report: replaced as a whole
    assert not (out / "stale.txt").exists() and (out / "report.html").is_file()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="^--report: .*not a previous cbm diagnose report"):
        write_diagnosis_report(frame, model, foreign)
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def test_a_bank_without_spectra_is_refused(diagnosed, tmp_path):
    model, frame = diagnosed
    plain = frame.copy()
    plain.attrs = {}
    with pytest.raises(InputError, match="no envelope spectra"):
        write_diagnosis_report(plain, model, tmp_path / "rep")
    assert not (tmp_path / "rep").exists()
