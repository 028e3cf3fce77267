"""``cbm train`` / ``cbm diagnose``: files written, JSON equals the library, one-line errors (exit 2)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from analysis.cli.app import app

FS, T = 4000.0, 1000
LINES = {"H": None, "O": 51.818, "I": 88.182, "B": 71.806}


def _bank(path, seed):
    """A small signal bank in the simulator's format: class-specific harmonic lines in noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / FS
    sig, lab, ids = [], [], []
    did = 0
    for c, f in LINES.items():
        for _ in range(4 if c != "H" else 12):
            amp = rng.uniform(1.0, 2.0)
            for _rep in range(3 if c != "H" else 1):
                x = rng.standard_normal((2, T))
                if f is not None:
                    x += sum(amp / h * np.sin(2 * np.pi * h * f * t) for h in (1, 2, 3))
                sig.append(x)
                lab.append(c)
                ids.append(-1 if c == "H" else did)
            did += c != "H"
    n = len(sig)
    np.savez(path, schema_version=np.int64(1), signals=np.asarray(sig, dtype=np.float32), fs=np.float64(FS),
             header=np.str_("{}"), labels=np.array(lab, dtype="<U1"),
             defect=np.array([{"H": "none", "O": "outer", "I": "inner", "B": "ball"}[s] for s in lab], dtype="<U5"),
             width_mm=np.full(n, 0.5), position_deg=np.zeros(n), depth_m=np.zeros(n),
             defect_id=np.array(ids, dtype=np.int64), speed_rpm=np.full(n, 1200.0), load_x_n=np.full(n, -100.0),
             load_y_n=np.zeros(n), seed=np.arange(n, dtype=np.int64))
    return path


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    train = _bank(d / "train.npz", 0)
    res = CliRunner().invoke(app, ["train", "--data", str(train), "--out", str(d / "model"), "--f-cutoff", "500",
                                   "--epochs", "8", "--ensemble", "1", "--threads", "1", "--format", "json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["n_members"] == 1 and summary["n_train"] + summary["n_val"] == 48
    return d / "model"


def test_train_writes_the_model_directory(model_dir):
    for name in ("config.json", "weights.pt", "normalization.npz", "metrics.json", "members/member_0.pt"):
        assert (model_dir / name).is_file(), name
    cfg = json.loads((model_dir / "config.json").read_text())
    assert cfg["schema_version"] == 1 and cfg["features"]["fs_hz"] == FS


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_diagnose_writes_bank_and_figures_matching_the_library(model_dir, tmp_path, suffix):
    from diagnostics.predict import diagnose

    data = _bank(tmp_path / "test.npz", 1)
    out = tmp_path / f"bank{suffix}"
    res = CliRunner().invoke(app, ["diagnose", "--model", str(model_dir), "--data", str(data), "--out", str(out),
                                   "--mc", "20", "--format", "json"])
    assert res.exit_code == 0, res.output
    for extra in ("_confusion.png", "_posteriors.png", "_reliability.png", "_metrics.json"):
        assert (tmp_path / f"bank{extra}").is_file(), extra
    frame = pd.read_csv(out) if suffix == ".csv" else pd.read_parquet(out)
    lib = diagnose(model_dir, data, k=20, seed=0)
    np.testing.assert_allclose(frame[["p_H", "p_O", "p_I", "p_B"]], lib[["p_H", "p_O", "p_I", "p_B"]], atol=1e-9)
    assert json.loads(res.stdout)["accuracy"] == pytest.approx(np.mean(lib["pred"] == lib["state"]))


def test_diagnose_user_recording_with_resampling(model_dir, tmp_path):
    t = np.arange(int(6000 * 0.6)) / 6000.0  # 0.6 s at 6 kHz -> two 0.25 s windows at 4 kHz
    rec = np.stack([np.sin(2 * np.pi * 88.182 * t), np.cos(2 * np.pi * 88.182 * t)], axis=1)
    np.savetxt(tmp_path / "rec.csv", rec, delimiter=",", header="a_x,a_y", comments="")
    out = tmp_path / "user.csv"
    res = CliRunner().invoke(app, ["diagnose", "--model", str(model_dir), "--data", str(tmp_path / "rec.csv"),
                                   "--fs", "6000", "--out", str(out), "--mc", "5"])
    assert res.exit_code == 0, res.output
    frame = pd.read_csv(out)
    assert len(frame) == 2 and "state" not in frame.columns and frame["recording"].tolist() == [0, 0]
    assert (tmp_path / "user_posteriors.png").is_file() and not (tmp_path / "user_confusion.png").exists()


@pytest.mark.parametrize(
    "args,match",
    [
        (["--fs", "-3"], "--fs"),
        (["--fs", "600"], "Nyquist"),
        ([], "--fs"),
        (["--fs", "6000", "--method", "bayes"], "--method"),
    ],
)
def test_diagnose_bad_input_is_one_line_exit_2_without_output(model_dir, tmp_path, args, match):
    np.save(tmp_path / "rec.npy", np.zeros((5000, 2)))
    out = tmp_path / "bank.csv"
    res = CliRunner().invoke(app, ["diagnose", "--model", str(model_dir), "--data", str(tmp_path / "rec.npy"),
                                   "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    assert match in res.stderr and res.stderr.count("\n") == 1 and "Traceback" not in res.output
    assert not out.exists() and not (tmp_path / "bank_posteriors.png").exists()


def test_wrong_shape_and_missing_model(model_dir, tmp_path):
    np.save(tmp_path / "bad.npy", np.zeros((5000, 3)))
    res = CliRunner().invoke(app, ["diagnose", "--model", str(model_dir), "--data", str(tmp_path / "bad.npy"),
                                   "--fs", "4000", "--out", str(tmp_path / "b.csv")])
    assert res.exit_code == 2 and "shape" in res.stderr
    res = CliRunner().invoke(app, ["diagnose", "--model", str(tmp_path), "--data", str(tmp_path / "bad.npy"),
                                   "--fs", "4000", "--out", str(tmp_path / "b.csv")])
    assert res.exit_code == 2 and "config.json" in res.stderr


@pytest.mark.parametrize(
    "args, match",
    [
        (["--f-cutoff", "5000"], "f_cutoff_hz"),  # above the bank's Nyquist frequency (2 kHz)
        (["--out", "train.npz/model"], "not a directory"),  # a parent that is a file
        (["--dropout", "1.5"], "dropout"),
    ],
)
def test_train_bad_input_is_one_line_before_any_training(tmp_path, args, match):
    data = _bank(tmp_path / "train.npz", 0)
    argv = ["train", "--data", str(data), "--out", str(tmp_path / "model"), "--epochs", "1", *args]
    argv = [str(tmp_path / a) if a == "train.npz/model" else a for a in argv]
    res = CliRunner().invoke(app, argv)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:") and match in lines[0], res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train.npz"]


def test_cli_defaults_match_the_library():
    import inspect

    from analysis.cli.commands import train as train_cmd  # noqa: F401 - registered in app
    from diagnostics.train import TrainConfig

    cmd = next(c for c in app.registered_commands if c.name == "train")
    defaults = {p.name: p.default.default for p in inspect.signature(cmd.callback).parameters.values()}
    cfg = TrainConfig()
    assert defaults["f_cutoff"] == cfg.f_cutoff_hz and defaults["dropout"] == cfg.dropout
    assert defaults["lr"] == cfg.lr and defaults["epochs"] == cfg.max_epochs and defaults["patience"] == cfg.patience
    assert defaults["weight_decay"] == cfg.weight_decay and defaults["val_fraction"] == cfg.val_fraction
    assert defaults["threads"] == cfg.n_threads


def test_diagnose_mat_with_var(model_dir, tmp_path):
    from scipy.io import savemat

    rng = np.random.default_rng(0)
    savemat(tmp_path / "r.mat", {"acc": rng.normal(size=(4000, 2)), "other": rng.normal(size=(4000, 2))})
    out = tmp_path / "m.csv"
    args = ["diagnose", "--model", str(model_dir), "--data", str(tmp_path / "r.mat"), "--fs", "4000", "--out", str(out),
            "--mc", "5", "--label", "H", "--no-plots"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and "--var" in res.stderr and not out.exists()
    res = CliRunner().invoke(app, [*args, "--var", "acc"])
    assert res.exit_code == 0, res.output
    frame = pd.read_csv(out)
    assert len(frame) == 4 and (frame["state"] == "H").all()  # 4000 samples at 4 kHz: four 0.25 s windows


# ---------------------------------------------------------------------- real machines, bad input
def _invoke(args):
    res = CliRunner().invoke(app, [str(a) for a in args])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    return res, lines


def test_train_subset_into_missing_parents_and_diagnose_a_manifest(tmp_path):
    train = _bank(tmp_path / "train.npz", 3)
    out = tmp_path / "new" / "dir" / "model"
    res, _ = _invoke(["train", "--data", train, "--out", out, "--f-cutoff", "500", "--epochs", "3", "--classes",
                      "H,O,I", "--format", "json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["classes"] == "H,O,I"
    rng = np.random.default_rng(0)
    np.save(tmp_path / "a.npy", rng.normal(size=(2, 2 * T)) / 9.80665)  # 2 windows, in g
    from scipy.io import savemat

    savemat(tmp_path / "b.mat", {"rig": {"acc": rng.normal(size=(3 * T // 2, 2)), "sr": FS / 2}})
    (tmp_path / "m.csv").write_text(f"path,var,fs,rpm,unit,label\na.npy,,{FS},,g,H\nb.mat,rig.acc,{FS / 2},,,O\n")
    bank = tmp_path / "bank.csv"
    res, lines = _invoke(["diagnose", "--model", out, "--manifest", tmp_path / "m.csv", "--out", bank, "--mc", "3",
                          "--hop", str(T / FS / 2), "--no-plots"])
    assert res.exit_code == 0, res.output
    frame = pd.read_csv(bank)
    assert [c for c in frame.columns if c.startswith("p_")] == ["p_H", "p_O", "p_I"]
    # a.npy: 0.5 s, windows of 0.25 s every 0.125 s -> 3; b.mat: 0.75 s at 2 kHz, resampled -> 5
    assert frame["recording_name"].tolist() == ["a.npy"] * 3 + ["b.mat:rig.acc"] * 5
    assert frame["window_start_s"].tolist()[:3] == [0.0, 0.125, 0.25]
    assert frame["unit"].tolist() == ["g"] * 3 + ["m/s2"] * 5
    assert frame["state"].tolist() == ["H"] * 3 + ["O"] * 5 and "ood_score" in frame.columns
    assert (frame["schema_version"] == 2).all()


def test_diagnose_reject_marks_unknown(model_dir, tmp_path):
    rng = np.random.default_rng(1)
    np.save(tmp_path / "far.npy", 50.0 * rng.standard_normal((2, 4 * T)))
    res, _ = _invoke(["diagnose", "--model", model_dir, "--data", tmp_path / "far.npy", "--fs", FS, "--out",
                      tmp_path / "b.csv", "--mc", "3", "--reject", "1", "--no-plots", "--format", "json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["rejected"] == 4
    assert (pd.read_csv(tmp_path / "b.csv")["pred"] == "unknown").all()


@pytest.mark.parametrize("extra, match", [
    (["--device", "tpu"], "--device"),
    (["--unit", "furlong"], "--unit"),
    (["--var", "x"], "--var"),
    (["--reject", "-1"], "--reject"),
])
def test_diagnose_bad_options_leave_nothing(model_dir, tmp_path, extra, match):
    np.save(tmp_path / "r.npy", np.zeros((2, T)))
    out = tmp_path / "b.csv"
    res, lines = _invoke(["diagnose", "--model", model_dir, "--data", tmp_path / "r.npy", "--fs", FS, "--out", out,
                          "--mc", "2", "--label", "H", *extra])
    assert res.exit_code == 2 and len(lines) == 1 and match in lines[0], res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.npy"]


def test_broken_model_leaves_no_bank_or_metrics(model_dir, tmp_path):
    import shutil

    import torch

    bad = tmp_path / "bad_model"
    shutil.copytree(model_dir, bad)
    state = torch.load(bad / "weights.pt", weights_only=True)
    torch.save({k: v * float("nan") for k, v in state.items()}, bad / "weights.pt")
    data = _bank(tmp_path / "t.npz", 5)
    res, lines = _invoke(["diagnose", "--model", bad, "--data", data, "--out", tmp_path / "bank.csv", "--mc", "2"])
    assert res.exit_code == 2 and len(lines) == 1 and "not finite" in lines[0]
    assert not any(p.name.startswith("bank") for p in tmp_path.iterdir())


def test_one_channel_model_refuses_two_channel_data(tmp_path):
    one = tmp_path / "one.npz"
    z = dict(np.load(_bank(tmp_path / "two.npz", 6)))
    z["signals"] = z["signals"][:, :1].copy()
    np.savez(one, **z)
    res, _ = _invoke(["train", "--data", one, "--out", tmp_path / "m1", "--f-cutoff", "500", "--epochs", "2"])
    assert res.exit_code == 0, res.output
    res, lines = _invoke(["diagnose", "--model", tmp_path / "m1", "--data", tmp_path / "two.npz", "--out",
                          tmp_path / "b.csv", "--mc", "2"])
    assert res.exit_code == 2 and len(lines) == 1 and "1 channel" in lines[0]


def test_a_manifest_is_diagnosed_chunk_by_chunk_with_the_same_bank(model_dir, tmp_path, monkeypatch):
    """Chunks of one recording give the bank of one chunk for all; while they run, at most the current and the
    last chunk's recordings are alive (not the whole manifest's)."""
    import gc
    import weakref

    from diagnostics import predict
    from diagnostics.ingest import ManifestEntry, read_manifest
    from diagnostics.modeldir import load_model

    rng = np.random.default_rng(4)
    rows = []
    for i in range(6):
        np.save(tmp_path / f"r{i}.npy", rng.normal(size=(2, (i + 1) * T)))
        rows.append(f"r{i}.npy,{FS},{'HO'[i % 2]}")
    (tmp_path / "m.csv").write_text("path,fs,label\n" + "\n".join(rows) + "\n")
    tm, entries = load_model(model_dir), read_manifest(tmp_path / "m.csv")
    whole = predict.diagnose(tm, entries, k=5, seed=2)
    alive, most = weakref.WeakSet(), [0]
    read = ManifestEntry.read

    def counted(self):
        gc.collect()
        most[0] = max(most[0], len(alive))
        rec = read(self)
        alive.add(rec)
        return rec

    monkeypatch.setattr(ManifestEntry, "read", counted)
    monkeypatch.setattr(predict, "CHUNK_SAMPLES", 1)
    chunked = predict.diagnose(tm, entries, k=5, seed=2)
    assert most[0] <= 2  # before the 6th read: the 5th chunk's recording and perhaps the 4th's
    pd.testing.assert_frame_equal(chunked, whole)
    assert chunked["recording"].tolist() == [i for i in range(6) for _ in range(i + 1)]


@pytest.mark.parametrize("args, needle", [(["--mc", "100000000"], "--mc"), (["--threads", "100000"], "--threads"),
                                          (["--mc", "1000", "--max-memory", "0.0001"], "--mc")])
def test_diagnose_sizes_beyond_the_limits_are_refused_before_work(model_dir, tmp_path, args, needle):
    from tests.analysis.cli._cli import one_line_error

    np.save(tmp_path / "x.npy", np.random.default_rng(0).normal(size=(2, 4 * T)))
    out = tmp_path / "b.csv"
    res, _ = _invoke(["diagnose", "--model", model_dir, "--data", tmp_path / "x.npy", "--fs", FS, "--out", out,
                      "--no-plots", *args])
    one_line_error(res, needle)
    assert not out.exists()
