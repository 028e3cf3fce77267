"""`cbm calibrate --config` then `cbm diagnose --method envelope`: the physics-first method end to end on
simulated recordings of a machine with its own resonance and floor, and the bad inputs of that path
refused with one line, exit 2 and nothing written."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from simulator import Operation, simulate
from simulator.machine import Background, Resonance, TransferPath

from ._cli import one_line_error

runner = CliRunner()
FS = 24000.0
OP = Operation(fs_hz=FS, duration_s=1.0, noise_std_m_s2=1.0, speed_rpm=1500.0, speed_std_rpm=10.0,
               load_x_n=-180.0, profile="rectangular")
MACHINE = {"transfer": TransferPath((Resonance(7000.0, 0.04, 10.0),)), "background": Background(2.0, (0.5,), 0.2)}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    d = tmp_path_factory.mktemp("site")
    simulate(None, n=4, seed=1, operation=OP, channels=1, **MACHINE).write(d / "healthy.npz")
    test = simulate("random", n=6, mix=(1 / 3, 1 / 3, 1 / 3, 0), signals_per_defect=1, seed=2, operation=OP,
                    channels=1, position_range_deg=(-110.0, -70.0), severity_range=(1.5, 2.5), **MACHINE)
    test.write(d / "test.npz")
    (d / "bearing.toml").write_text("[bearing]\nn_balls = 7\npitch_diameter_m = 0.04339\nball_diameter_m = 0.01127\n")
    out = d / "machine.toml"
    res = runner.invoke(app, ["calibrate", "--healthy", str(d / "healthy.npz"), "--config", str(d / "bearing.toml"),
                              "--classes", "H,O,I", "--window", "0.5", "--fault-signals", "8", "--out", str(out)])
    assert res.exit_code == 0, res.output
    return d


def test_calibrate_then_diagnose_with_the_envelope_method(site):
    text = (site / "machine.toml").read_text()
    assert "[diagnosis]" in text and "[bearing]" in text and (site / "machine_envelope_ood.npz").is_file()
    out = site / "bank.csv"
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(site / "test.npz"), "--out", str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    bank = pd.read_csv(out)
    assert set(bank["method"]) == {"envelope"} and list(bank.filter(like="p_").columns) == ["p_H", "p_O", "p_I"]
    assert {"t_O", "t_I", "peak_O", "band_lo_hz", "ood_score"} <= set(bank.columns)
    assert np.allclose(bank[["p_H", "p_O", "p_I"]].sum(axis=1), 1)
    assert np.mean(bank["pred"] == bank["state"]) >= 0.8
    # the decision layer reads it as it reads the CNN's
    from cbm_pomdp.observe.bank import PosteriorBank

    assert PosteriorBank.read(out).labels == ("H", "O", "I")


def test_a_recording_below_the_model_rate_is_refused(site, tmp_path):
    """A half-rate recording would have to be upsampled, inventing an empty band: refused."""
    from diagnostics.ingest import resample
    from simulator.io import load_signals

    b = load_signals(site / "test.npz")
    half = replace(b, signals=resample(b.signals, FS, FS / 2).astype(np.float32), fs_hz=FS / 2)
    half.write(tmp_path / "half.npz")
    out = tmp_path / "bank.csv"
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(tmp_path / "half.npz"), "--out", str(out)])
    one_line_error(res, "--fs", "12000", "lowest rate")
    assert not out.exists() and not list(tmp_path.glob("bank*"))


def test_a_recording_shorter_than_one_window_is_refused(site, tmp_path):
    np.save(tmp_path / "short.npy", np.zeros(1000, dtype=np.float32))
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(tmp_path / "short.npy"), "--fs", str(FS), "--rpm", "1500",
                              "--out", str(tmp_path / "b.csv")])
    one_line_error(res, "shorter than the model window")
    assert not (tmp_path / "b.csv").exists()


def test_a_speed_that_puts_bpfi_above_the_band_is_refused(site, tmp_path):
    rng = np.random.default_rng(0)
    np.save(tmp_path / "fast.npy", rng.standard_normal(int(FS)).astype(np.float32))
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--data", str(tmp_path / "fast.npy"), "--fs", str(FS), "--rpm", "60000",
                              "--out", str(tmp_path / "b.csv")])
    one_line_error(res, "band_min_hz", "Nyquist")
    assert not (tmp_path / "b.csv").exists()


def test_a_ball_larger_than_the_pitch_circle_is_refused(site, tmp_path):
    (tmp_path / "bad.toml").write_text("[bearing]\npitch_diameter_m = 0.02\nball_diameter_m = 0.03\n")
    out = tmp_path / "m.toml"
    res = runner.invoke(app, ["calibrate", "--healthy", str(site / "healthy.npz"), "--config",
                              str(tmp_path / "bad.toml"), "--out", str(out)])
    one_line_error(res, "ball_diameter")
    assert not out.exists() and not (tmp_path / "m_envelope_ood.npz").exists()


def test_a_manifest_row_whose_rate_cannot_be_read_is_refused(site, tmp_path):
    np.save(tmp_path / "r.npy", np.zeros(int(FS), dtype=np.float32))
    (tmp_path / "m.csv").write_text("path,fs,rpm\nr.npy,24 kHz,1500\n")
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(site / "machine.toml"),
                              "--manifest", str(tmp_path / "m.csv"), "--out", str(tmp_path / "b.csv")])
    one_line_error(res, "manifest row 0.fs", "24 kHz")
    res = runner.invoke(app, ["calibrate", "--manifest", str(tmp_path / "m.csv"), "--out", str(tmp_path / "x.toml")])
    one_line_error(res, "manifest row 0.fs")
    assert not (tmp_path / "b.csv").exists() and not (tmp_path / "x.toml").exists()


def test_the_envelope_method_needs_its_machine_file(site, tmp_path):
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--data", str(site / "test.npz"),
                              "--out", str(tmp_path / "b.csv")])
    one_line_error(res, "--config")
    (tmp_path / "plain.toml").write_text("[operation]\nfs_hz = 24000.0\n")
    res = runner.invoke(app, ["diagnose", "--method", "envelope", "--config", str(tmp_path / "plain.toml"),
                              "--data", str(site / "test.npz"), "--out", str(tmp_path / "b.csv")])
    one_line_error(res, "[diagnosis]")


def test_config_show_checks_a_calibrated_machine_and_prints_its_diagnosis(site, tmp_path):
    """``cbm config show`` reads [diagnosis] as ``cbm diagnose`` does: printed as written when it reads,
    one line naming the key when a value is broken or the OOD file it names is missing."""
    import shutil
    import tomllib

    res = runner.invoke(app, ["config", "show", "--config", str(site / "machine.toml")])
    assert res.exit_code == 0, res.output
    shown = tomllib.loads(res.stdout)
    assert shown["diagnosis"] == tomllib.loads((site / "machine.toml").read_text())["diagnosis"]
    lone = tmp_path / "machine.toml"
    shutil.copy(site / "machine.toml", lone)  # without its OOD file beside it
    res = runner.invoke(app, ["config", "show", "--config", str(lone)])
    one_line_error(res, "diagnosis.ood", "file not found", "machine_envelope_ood.npz")
    (tmp_path / "typo.toml").write_text((site / "machine.toml").read_text().replace("n_harmonics", "n_harmonic"))
    res = runner.invoke(app, ["config", "show", "--config", str(tmp_path / "typo.toml")])
    one_line_error(res, "diagnosis", "n_harmonic")


def test_a_manifest_with_every_speed_is_diagnosed_in_chunks_with_the_same_bank(site, tmp_path, monkeypatch):
    """Every row giving its rpm, the fastest speed (which sets the bands read) is known up front: chunks of one
    recording give the bank, and the report's spectra, of one piece."""
    from diagnostics import predict
    from diagnostics.envelope import load_envelope
    from diagnostics.ingest import read_manifest
    from simulator import load_signals

    bank = load_signals(site / "test.npz")
    rows = []
    for i, rpm in enumerate((1480.0, 1530.0, 1500.0)):
        part = tmp_path / f"r{i}.npy"
        np.save(part, bank.signals[i, :1].astype(np.float64))  # one signal, one channel: two windows of 0.5 s
        rows.append(f"{part.name},{FS},{rpm}")
    (tmp_path / "m.csv").write_text("path,fs,rpm\n" + "\n".join(rows) + "\n")
    model, entries = load_envelope(site / "machine.toml"), read_manifest(tmp_path / "m.csv")
    whole = predict.diagnose(model, entries, method="envelope", keep_spectra=True)
    monkeypatch.setattr(predict, "CHUNK_SAMPLES", 1)
    chunked = predict.diagnose(model, entries, method="envelope", keep_spectra=True)
    pd.testing.assert_frame_equal(chunked, whole)
    assert chunked["recording"].tolist() == [0, 0, 1, 1, 2, 2]
    np.testing.assert_array_equal(chunked.attrs["spectra"][0], whole.attrs["spectra"][0])
