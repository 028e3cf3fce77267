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
    with pytest.raises(InputError, match="var"):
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
    with pytest.raises(InputError, match="fs_hz"):
        read_recordings(_npy_tmp(), fs_hz=None)
    with pytest.raises(InputError, match="fs_hz"):
        read_recordings(_npy_tmp(), fs_hz=-5)
    rec = read_recordings(_npy_tmp(), fs_hz=3000.0)  # Nyquist 1500 Hz < cut-off 2000 Hz
    with pytest.raises(InputError, match="Nyquist"):
        to_model_windows(rec, spec)
    with pytest.raises(InputError, match="fs_hz"):  # 1 GHz: the rate ratio rounds to 0 (was a bare scipy error)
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


@pytest.mark.parametrize("ids, got", [([np.nan, 1.0, 2.0], "nan"), ([1.5, 2.0, 3.0], "1.5"),
                                       (["a", "b", "c"], "'a'"), ([True, False, True], "True")])
def test_defect_ids_that_are_not_whole_numbers_are_refused(tmp_path, ids, got):
    # a cast would truncate 1.5 to 1 (merging two defects' validation groups) and turn NaN into -2**63
    np.savez(tmp_path / "ids.npz", signals=np.zeros((3, 1, 64)), fs=np.float64(1000.0), defect_id=np.array(ids))
    with pytest.raises(InputError, match=r"defect_id: .*whole numbers") as err:
        read_recordings(tmp_path / "ids.npz")
    assert f"(got {got})" in str(err.value) and "\n" not in str(err.value)


def test_whole_float_defect_ids_are_read_as_integers(tmp_path):
    np.savez(tmp_path / "ids.npz", signals=np.zeros((3, 1, 64)), fs=np.float64(1000.0),
             defect_id=np.array([4.0, -1.0, 4.0]))
    rec = read_recordings(tmp_path / "ids.npz")
    assert rec.defect_ids.dtype == np.int64 and rec.defect_ids.tolist() == [4, -1, 4]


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


# ---------------------------------------------------------------------- real-machine ingest
def test_mat_struct_path_and_rate_field(tmp_path):
    x = np.random.default_rng(1).normal(size=4000)
    savemat(tmp_path / "rig.mat", {"bearing": {"gs": x[:, None], "sr": 48000.0, "rpm": 1750.0}})
    rec = read_recordings(tmp_path / "rig.mat", var="bearing.gs", fs_var="bearing.sr")
    assert rec.fs_hz == 48000.0 and rec.signals.shape == (1, 1, 4000)
    np.testing.assert_allclose(rec.signals[0, 0], x, rtol=1e-6)
    with pytest.raises(InputError, match="no field 'gz'") as e:
        read_recordings(tmp_path / "rig.mat", var="bearing.gz", fs_var="bearing.sr")
    assert "gs" in str(e.value)  # the message lists what is there
    with pytest.raises(InputError, match="is a struct"):
        read_recordings(tmp_path / "rig.mat", var="bearing", fs_hz=1000.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from(["a", "b", "sig", "x1"]), min_size=1, max_size=3))
def test_mat_struct_paths_property(tmp_path_factory, names):
    """Any nesting depth: the leaf named by the dotted path is returned; a wrong leaf name is an InputError."""
    tmp = tmp_path_factory.mktemp("mat")
    x = np.arange(64, dtype=float)
    tree = x
    for name in reversed(names):
        tree = {name: tree}
    savemat(tmp / "n.mat", tree if isinstance(tree, dict) else {"v": tree})
    rec = read_recordings(tmp / "n.mat", fs_hz=100.0, var=".".join(names))
    np.testing.assert_array_equal(rec.signals[0, 0], x)
    with pytest.raises(InputError):
        read_recordings(tmp / "n.mat", fs_hz=100.0, var=".".join([*names[:-1], "zz"]))


def test_units_g_is_converted_to_m_s2(tmp_path):
    np.save(tmp_path / "r.npy", X)
    g = read_recordings(tmp_path / "r.npy", fs_hz=1000.0, unit="g")
    si = read_recordings(tmp_path / "r.npy", fs_hz=1000.0)
    assert g.unit == "g" and si.unit == "m/s2"
    np.testing.assert_allclose(g.signals, si.signals * 9.80665, rtol=1e-6)  # standard gravity, exact by definition
    for bad in ("mm/s", "furlong"):
        with pytest.raises(InputError, match="unit"):
            read_recordings(tmp_path / "r.npy", fs_hz=1000.0, unit=bad)


def test_one_channel_csv_and_npy(tmp_path):
    p = tmp_path / "one.csv"
    p.write_text("t,a_x\n" + "\n".join(f"{i / 1000},{float(X[0, i])!r}" for i in range(500)))
    rec = read_recordings(p, fs_hz=1000.0)
    assert rec.signals.shape == (1, 1, 500) and rec.channel_names == ("a_x",)
    np.save(tmp_path / "one.npy", X[0])
    assert read_recordings(tmp_path / "one.npy", fs_hz=1000.0).signals.shape == (1, 1, 500)


def test_overlapping_windows_start_every_hop():
    from diagnostics.ingest import Recordings, model_windows

    fs, n = 1000.0, 200
    spec = FeatureSpec(fs, n, 400.0)
    t = np.arange(1000) / fs
    rec = Recordings(np.stack([t, t])[None].astype(np.float32), fs)
    w = model_windows(rec, spec, hop_s=0.05)
    # windows of 0.2 s every 0.05 s in 1 s: starts 0, 0.05, ..., 0.8 -> 17 windows
    assert len(w.x) == 17
    np.testing.assert_allclose(w.start_s, np.arange(17) * 0.05)
    np.testing.assert_allclose(w.x[:, 0, 0], w.start_s, atol=1e-6)  # each window begins at its start time
    with pytest.raises(InputError, match="channel"):
        model_windows(Recordings(rec.signals[:, :1], fs), spec)


def _manifest_text(rows):
    return "path,var,fs,rpm,unit,label\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n"


def test_manifest_rows_read_with_their_own_settings(tmp_path):
    from diagnostics.ingest import read_manifest

    np.save(tmp_path / "a.npy", X)
    savemat(tmp_path / "b.mat", {"s": {"x": X.T}})
    (tmp_path / "m.csv").write_text(_manifest_text([("a.npy", "", 1000, 1750, "g", "H"),
                                                    ("b.mat", "s.x", 2000, "", "", "o")]))
    e = read_manifest(tmp_path / "m.csv")
    assert [x.label for x in e] == ["H", "O"] and e[0].rpm == 1750.0 and e[1].rpm is None
    a, b = e[0].read(), e[1].read()
    assert a.unit == "g" and b.fs_hz == 2000.0 and b.n_channels == 2
    (tmp_path / "bad.csv").write_text(_manifest_text([("a.npy", "", "fast", "", "", "")]))
    with pytest.raises(InputError, match="manifest row 0.fs"):
        read_manifest(tmp_path / "bad.csv")
    (tmp_path / "bad2.csv").write_text("path,speed\na.npy,3\n")
    with pytest.raises(InputError, match="unknown column"):
        read_manifest(tmp_path / "bad2.csv")


def test_a_manifest_listing_one_recording_twice_is_refused_naming_the_row(tmp_path):
    from diagnostics.ingest import read_manifest

    np.save(tmp_path / "a.npy", X)
    savemat(tmp_path / "b.mat", {"x": X.T, "y": X.T})
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.npy").symlink_to(tmp_path / "a.npy")
    for twice in ("a.npy", "./a.npy", "sub/../a.npy", str(tmp_path / "a.npy"), "link.npy"):
        rows = [("a.npy", "", 1000, "", "", ""), ("b.mat", "x", 1000, "", "", ""), (twice, "", 1000, "", "", "")]
        (tmp_path / "m.csv").write_text(_manifest_text(rows))
        with pytest.raises(InputError, match="manifest row 2.path.*same recording as row 0"):
            read_manifest(tmp_path / "m.csv")
    # two variables of one .mat file are two recordings
    rows = [("b.mat", "x", 1000, "", "", ""), ("b.mat", "y", 1000, "", "", "")]
    (tmp_path / "m.csv").write_text(_manifest_text(rows))
    assert [e.name for e in read_manifest(tmp_path / "m.csv")] == ["b.mat:x", "b.mat:y"]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["", "1000", "-5", "nan", "x", "2e4"]),
                          st.sampled_from(["", "1750", "0", "abc"]),
                          st.sampled_from(["", "g", "m/s2", "mm/s", "G", "?"]),
                          st.sampled_from(["", "H", "o", "B", "Z"])), min_size=1, max_size=4))
def test_manifest_parser_property(tmp_path_factory, rows):
    """Every manifest parses to entries with valid values or raises an InputError naming its row."""
    from diagnostics.ingest import read_manifest

    tmp = tmp_path_factory.mktemp("man")
    (tmp / "m.csv").write_text(_manifest_text([(f"r{i}.npy", "", fs, rpm, unit, lab)
                                               for i, (fs, rpm, unit, lab) in enumerate(rows)]))
    try:
        entries = read_manifest(tmp / "m.csv")
    except InputError as exc:
        assert "manifest row" in str(exc) and "\n" not in str(exc)
        return
    for e in entries:
        assert e.fs_hz is None or e.fs_hz > 0
        assert e.rpm is None or e.rpm > 0
        assert e.unit in ("g", "m/s2") and e.label in (None, "H", "O", "I", "B")


@pytest.mark.filterwarnings("error")
def test_samples_beyond_float32_are_refused_by_name_without_an_overflow_warning(tmp_path):
    np.save(tmp_path / "big.npy", np.full((2, 500), 1e300))
    with pytest.raises(InputError, match=r"^signals: samples beyond the float32 range \(\|x\| up to 1e\+300"):
        read_recordings(tmp_path / "big.npy", fs_hz=1000.0)
    np.save(tmp_path / "ok.npy", np.full((2, 500), 3e38))  # just inside float32: read as it is
    assert np.all(read_recordings(tmp_path / "ok.npy", fs_hz=1000.0).signals == np.float32(3e38))
