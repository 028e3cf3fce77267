"""Fuzz: whatever an .npz signal bank or a model directory's config.json holds, the
readers end in a result or an InputError, never another exception, and quickly."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from diagnostics.ingest import read_recordings
from diagnostics.modeldir import load_model, save_model
from diagnostics.train import TrainConfig, fit

from ._synth import synth_recordings

ARRAYS = st.one_of(
    st.just(np.int64(1)), st.just(np.int64(99)), st.just(np.float64(4000.0)), st.just(np.array([4000.0, 1.0])),
    st.just(np.str_("{}")), st.just(np.str_("not json")), st.just(np.zeros((3, 2, 64), dtype=np.float32)),
    st.just(np.zeros((3, 2, 64), dtype=np.complex64)), st.just(np.zeros((3, 5, 64))),
    st.just(np.array(["H", "X", "O"])),
    st.just(np.zeros(3)), st.just(np.array([], dtype=np.float32)), st.just(np.full((3, 1, 64), np.nan, np.float32)),
)
KEYS = st.sampled_from(["schema_version", "signals", "fs", "header", "labels", "defect_id", "speed_rpm", "x"])


@settings(max_examples=80, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(KEYS, ARRAYS, max_size=6))
def test_npz_reader_gives_recordings_or_an_input_error(tmp_path_factory, arrays):
    p = tmp_path_factory.mktemp("npz") / "f.npz"
    np.savez(p, **arrays)
    try:
        rec = read_recordings(p)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    assert rec.signals.ndim == 3 and rec.signals.shape[1] in (1, 2) and np.all(np.isfinite(rec.signals))
    assert rec.fs_hz > 0


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    rec = synth_recordings(n_healthy=6, n_defects=2, per_defect=3, duration=0.25)
    m = fit(rec, TrainConfig(f_cutoff_hz=500.0, max_epochs=2, patience=2))
    return save_model(m, tmp_path_factory.mktemp("model") / "m")


JSON = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=True),
                              st.text(max_size=4)),
                    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner,
                                                                                         max_size=3)), max_leaves=8)
FIELDS = st.sampled_from(["schema_version", "features", "dropout", "temperature", "classes", "channels", "n_members",
                          "train", "rpm_nominal"])


@settings(max_examples=60, deadline=4000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(FIELDS, JSON)
def test_model_config_fuzz(model_dir, key, value):
    cfg_path = model_dir / "config.json"
    original = cfg_path.read_text()
    cfg = json.loads(original)
    cfg[key] = value
    try:
        cfg_path.write_text(json.dumps(cfg))
        try:
            load_model(model_dir, device="cpu")
        except InputError as exc:
            assert "\n" not in str(exc)
    finally:
        cfg_path.write_text(original)


# ---------------------------------------------------------------------- manifests
MANIFEST_NAMES = st.sampled_from(["path", "var", "fs", "fs_var", "rpm", "unit", "label", "Path", "path ", " fs",
                                  "speed", "path", "", "fs_hz", "labels", "é"])
MANIFEST_CELLS = st.one_of(
    st.sampled_from(["r0.npy", "r1.npy", "./r0.npy", "missing.npy", "r0.csv", "", "1000", "2e4", "-5", "0", "nan",
                     "inf", "1e308", "x", "g", "G", "m/s2", "mm/s", "H", "o", "Z", '"a,b"', "s.x", "..", "/"]),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6))


@st.composite
def manifest_bytes(draw):
    """A manifest near a valid one (header path,fs,label and rows of two small recordings), with names and
    cells replaced by fuzz, or raw bytes that are no text at all."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    head = ["path", "fs", "label"]
    rows = [[f"r{i}.npy", "1000", "H"] for i in range(draw(st.integers(0, 3)))]
    for _ in range(draw(st.integers(0, 4))):
        if rows and draw(st.booleans()):
            rows[draw(st.integers(0, len(rows) - 1))][draw(st.integers(0, 2))] = draw(MANIFEST_CELLS)
        else:
            head[draw(st.integers(0, 2))] = draw(MANIFEST_NAMES)
    text = "\n".join(",".join(r) for r in [head, *rows]) + "\n"
    return text.encode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")


@pytest.mark.filterwarnings("error")
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(manifest_bytes())
def test_manifest_reader_gives_entries_or_one_input_error_never_a_warning(tmp_path_factory, raw):
    from cbm_common.labels import DIAGNOSTIC_LABELS
    from diagnostics.ingest import read_manifest

    tmp = tmp_path_factory.mktemp("man")
    for i in range(2):
        np.save(tmp / f"r{i}.npy", np.random.default_rng(i).normal(size=(1, 400)))
    (tmp / "m.csv").write_bytes(raw)
    try:
        entries = read_manifest(tmp / "m.csv")
    except InputError as exc:
        assert "\n" not in str(exc) and str(exc).strip()
        return
    assert entries
    keys = [(str(e.path.resolve()), e.var) for e in entries]
    assert len(set(keys)) == len(keys)  # one recording listed once
    for e in entries:
        assert e.fs_hz is None or (np.isfinite(e.fs_hz) and e.fs_hz > 0)
        assert e.label is None or e.label in DIAGNOSTIC_LABELS
        try:
            rec = e.read()
        except InputError as exc:
            assert str(exc).startswith(f"manifest row {e.row}") and "\n" not in str(exc)
            continue
        assert rec.signals.ndim == 3 and np.all(np.isfinite(rec.signals))
