"""Signal bank files: round trip, no pickles, schema checks, atomic writes."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.io import SCHEMA_VERSION, load_signals


@pytest.fixture(scope="module")
def bank():
    return simulate("random", n=6, seed=2, operation=Operation(duration_s=0.01, settle_s=0.005))


def test_round_trip(bank, tmp_path):
    path = bank.write(tmp_path / "b.npz")
    z = np.load(path, allow_pickle=False)
    assert int(z["schema_version"]) == SCHEMA_VERSION
    assert z["signals"].dtype == np.float32 and z["signals"].shape == (6, 2, 200)
    assert z["labels"].dtype == np.dtype("<U1") and set(z["labels"]) <= set("HOIB")
    assert float(z["fs"]) == 20000.0
    for key in ("defect", "width_mm", "position_deg", "depth_m", "defect_id", "speed_rpm", "load_x_n",
                "load_y_n", "seed"):
        assert z[key].shape == (6,) and z[key].dtype != object
    back = load_signals(path)
    assert np.array_equal(back.signals, bank.signals) and back.fs_hz == bank.fs_hz
    assert back.meta.astype({"label": object, "defect": object}).equals(
        bank.meta.astype({"label": object, "defect": object}))
    assert back.header == bank.header


def test_schema_checks(bank, tmp_path):
    path = bank.write(tmp_path / "b.npz")
    data = dict(np.load(path, allow_pickle=False))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**data, "schema_version": np.int64(99)})
    with pytest.raises(InputError, match="schema_version"):
        load_signals(bad)
    np.savez(bad, **{k: v for k, v in data.items() if k != "labels"})
    with pytest.raises(InputError, match="labels"):
        load_signals(bad)
    np.savez(bad, **{**data, "signals": data["signals"].astype(np.float64)})
    with pytest.raises(InputError, match="float32"):
        load_signals(bad)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not an .npz archive"):
        load_signals(tmp_path / "junk.npz")
    with pytest.raises(InputError, match="not found"):
        load_signals(tmp_path / "none.npz")


def test_failed_write_leaves_nothing(bank, tmp_path, monkeypatch):
    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError):
        bank.write(tmp_path / "b.npz")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("change, match", [
    ({"schema_version": np.int64(99)}, "schema_version"),
    ({"header": np.str_("{not json")}, "header"),
    ({"header": np.str_("[1, 2]")}, "header"),
    ({"fs": np.array([20000.0, 1.0])}, "fs"),
    ({"signals": np.zeros((6, 2, 200), dtype=np.complex64)}, "signals"),
])
def test_nonsense_in_a_bank_is_refused_by_both_readers(bank, tmp_path, change, match):
    from diagnostics.ingest import read_recordings

    data = dict(np.load(bank.write(tmp_path / "b.npz"), allow_pickle=False))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**data, **change})
    with pytest.raises(InputError, match=match):
        load_signals(bad)
    with pytest.raises(InputError, match=match):
        read_recordings(bad)


def test_one_channel_bank_round_trip(tmp_path):
    one = simulate("random", n=4, seed=2, channels=1, operation=Operation(duration_s=0.01, settle_s=0.005))
    back = load_signals(one.write(tmp_path / "one.npz"))
    assert back.signals.shape == (4, 1, 200) and back.header["channels"] == ["a_x"]
