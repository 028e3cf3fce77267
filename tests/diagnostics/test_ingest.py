"""Reading recordings (CSV/NPY/MAT/NPZ) and the one-line errors for bad shapes and rates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.io import savemat

from cbm_common import InputError
from diagnostics.features import FeatureSpec
from diagnostics.ingest import encode_labels, read_recordings, resample, to_model_windows

from ._synth import synth_recordings, write_signal_bank

X = np.random.default_rng(0).normal(size=(2, 500))


def test_csv_with_header_and_extra_columns(tmp_path):
    p = tmp_path / "rec.csv"
    lines = ["t,A_Y,a_x"] + [f"{i / 1000},{float(X[1, i])!r},{float(X[0, i])!r}" for i in range(500)]
    p.write_text("\n".join(lines))
    rec = read_recordings(p, fs_hz=1000.0)
    assert rec.signals.shape == (1, 2, 500) and rec.labels is None
    np.testing.assert_allclose(rec.signals[0], X, rtol=1e-6)


def test_csv_without_header(tmp_path):
    p = tmp_path / "rec.csv"
    np.savetxt(p, X.T, delimiter=",")
    rec = read_recordings(p, fs_hz=1000.0)
    np.testing.assert_allclose(rec.signals[0], X, rtol=1e-6)


@pytest.mark.parametrize("arr", [X.T, X, np.stack([X, X, X])])
def test_npy_shapes(tmp_path, arr):
    np.save(tmp_path / "r.npy", arr)
    rec = read_recordings(tmp_path / "r.npy", fs_hz=1000.0)
    assert rec.signals.shape[1:] == (2, 500)
    np.testing.assert_allclose(rec.signals[-1], X, rtol=1e-6)


def test_mat_file(tmp_path):
    savemat(tmp_path / "r.mat", {"acc": X.T, "note": np.array([1.0])})
    rec = read_recordings(tmp_path / "r.mat", fs_hz=1000.0)
    np.testing.assert_allclose(rec.signals[0], X, rtol=1e-6)
    savemat(tmp_path / "two.mat", {"a": X.T, "b": X.T})
    with pytest.raises(InputError, match="--var"):
        read_recordings(tmp_path / "two.mat", fs_hz=1000.0)
    assert read_recordings(tmp_path / "two.mat", fs_hz=1000.0, var="b").n == 1


def test_simulator_format_npz(tmp_path):
    rec = synth_recordings(n_healthy=2, n_defects=1, per_defect=2, duration=0.1)
    write_signal_bank(rec, tmp_path / "s.npz")
    back = read_recordings(tmp_path / "s.npz")
    assert back.n == rec.n and back.fs_hz == rec.fs_hz
    np.testing.assert_array_equal(back.labels, rec.labels)
    np.testing.assert_array_equal(back.defect_ids, rec.defect_ids)
    assert "speed_rpm" in back.meta.columns


@pytest.mark.parametrize(
    "arr,match",
    [(np.zeros((500, 3)), "shape"), (np.zeros((2, 3, 4, 500)), "shape"), (np.zeros((4, 3, 500)), "shape")],
)
def test_wrong_shapes_are_input_errors(tmp_path, arr, match):
    np.save(tmp_path / "bad.npy", arr)
    with pytest.raises(InputError, match=match) as e:
        read_recordings(tmp_path / "bad.npy", fs_hz=1000.0)
    assert "\n" not in str(e.value)


def test_missing_or_impossible_rates():
    spec = FeatureSpec(20000.0, 20000, 2000.0)
    with pytest.raises(InputError, match="--fs"):
        read_recordings(_npy_tmp(), fs_hz=None)
    with pytest.raises(InputError, match="--fs"):
        read_recordings(_npy_tmp(), fs_hz=-5)
    rec = read_recordings(_npy_tmp(), fs_hz=3000.0)  # Nyquist 1500 Hz < cut-off 2000 Hz
    with pytest.raises(InputError, match="Nyquist"):
        to_model_windows(rec, spec)
    with pytest.raises(InputError, match="--fs"):  # 1 GHz: the rate ratio rounds to 0 (was a bare scipy error)
        resample(np.zeros((2, 100)), 1e9, 20000.0)
    short = read_recordings(_npy_tmp(), fs_hz=48000.0)  # 500 samples = 10 ms < 1 s window
    with pytest.raises(InputError, match="shorter"):
        to_model_windows(short, spec)


def _npy_tmp(_cache={}):  # noqa: B006 - one temporary file for the module
    if "p" not in _cache:
        import tempfile

        d = tempfile.mkdtemp()
        _cache["p"] = f"{d}/x.npy"
        np.save(_cache["p"], X.T)
    return _cache["p"]


def test_resample_keeps_frequency_and_amplitude():
    fs_in, fs_out = 44100.0, 20000.0
    t = np.arange(44100) / fs_in
    y = resample(np.sin(2 * np.pi * 123.0 * t)[None], fs_in, fs_out)[0]
    assert y.shape == (20000,)
    ref = np.sin(2 * np.pi * 123.0 * np.arange(20000) / fs_out)
    np.testing.assert_allclose(y[200:-200], ref[200:-200], atol=5e-3)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from(["H", "O", "I", "B", "h", " b"]), min_size=1, max_size=20))
def test_label_encoding_roundtrip(labels):
    enc = encode_labels(labels)
    assert ["HOIB"[i] for i in enc] == [s.strip().upper() for s in labels]


@settings(max_examples=30, deadline=None)
@given(st.text(min_size=1, max_size=3).filter(lambda s: s.strip().upper() not in ("H", "O", "I", "B")))
def test_unknown_labels_rejected(label):
    with pytest.raises(InputError, match="labels"):
        encode_labels([label])


def test_plain_npz_and_broken_npz(tmp_path):
    np.savez(tmp_path / "plain.npz", signals=np.zeros((3, 2, 100), dtype=np.float32), fs=np.float64(1000.0))
    rec = read_recordings(tmp_path / "plain.npz")
    assert rec.n == 3 and rec.labels is None and rec.fs_hz == 1000.0
    np.savez(tmp_path / "broken.npz", x=np.zeros(3))
    with pytest.raises(InputError):
        read_recordings(tmp_path / "broken.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not an .npz archive"):
        read_recordings(tmp_path / "text.npz")


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 40), st.booleans(), st.booleans(), st.integers(0, 10_000))
def test_csv_reader_property(n_rows, header, swap, seed):
    """Any two-column recording written as CSV (header or not, columns in any order) reads back exactly."""
    import tempfile
    from pathlib import Path

    x = np.random.default_rng(seed).normal(scale=10.0, size=(n_rows, 2))
    cols = ["a_y", "a_x"] if swap else ["a_x", "a_y"]
    table = x[:, ::-1] if swap else x
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "r.csv"
        lines = ([",".join(cols)] if header else []) + [f"{a!r},{b!r}" for a, b in table.tolist()]
        p.write_text("\n".join(lines) + "\n")
        rec = read_recordings(p, fs_hz=100.0)
    expect = x if (header or not swap) else table
    np.testing.assert_array_equal(rec.signals[0], expect.T.astype(np.float32))
