"""Real machines on the diagnostics side: training on a label subset and on one channel, the model's
channel layout enforced, the OOD score ranking shifted windows above in-domain ones, and a model
directory that is not what it should be refused with one line before anything is written."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from cbm_common import InputError
from diagnostics.ingest import Recordings
from diagnostics.modeldir import load_model, save_model
from diagnostics.predict import diagnose
from diagnostics.train import TrainConfig, fit

from ._synth import synth_recordings

CFG = TrainConfig(f_cutoff_hz=500.0, max_epochs=15, patience=15, seed=1, lr=0.01)


@pytest.fixture(scope="module")
def three_class_one_channel():
    rec = synth_recordings(n_healthy=12, n_defects=4, per_defect=3, duration=0.25, amp=1.5, seed=2)
    keep = np.flatnonzero(rec.labels != 3)  # no ball faults, as on a rig that has none
    rec = rec.subset(keep)
    return Recordings(rec.signals[:, :1], rec.fs_hz, rec.labels, rec.defect_ids, None, "synthetic")


@pytest.fixture(scope="module")
def model(three_class_one_channel):
    return fit(three_class_one_channel, CFG)


def test_subset_and_one_channel_model(model, three_class_one_channel, tmp_path):
    assert model.classes == ("H", "O", "I") and model.channels == ("a_x",)
    frame = diagnose(model, three_class_one_channel, k=5)
    assert [c for c in frame.columns if c.startswith("p_")] == ["p_H", "p_O", "p_I"]
    assert set(frame["state"]) == {"H", "O", "I"} and "ood_score" in frame.columns
    d = save_model(model, tmp_path / "a" / "b" / "model")  # missing parents are created
    back = load_model(d, device="cpu")
    assert back.classes == model.classes and back.spec.n_channels == 1
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["classes"] == ["H", "O", "I"] and cfg["channels"] == ["a_x"]
    two = Recordings(np.repeat(three_class_one_channel.signals[:3], 2, axis=1), 4000.0)
    with pytest.raises(InputError, match="channel"):
        diagnose(back, two, k=2)


def test_classes_option_leaves_other_rows_out():
    rec = synth_recordings(n_healthy=9, n_defects=3, per_defect=3, duration=0.25, amp=1.5, seed=3)
    m = fit(rec, TrainConfig(f_cutoff_hz=500.0, max_epochs=3, patience=3, classes=("H", "I")))
    assert m.classes == ("H", "I") and m.metrics["n_left_out"] == int(np.sum((rec.labels == 1) | (rec.labels == 3)))
    with pytest.raises(InputError, match="classes"):
        TrainConfig(classes=("H", "X"))


def test_ood_score_ranks_shifted_windows_above_in_domain(model, three_class_one_channel):
    rng = np.random.default_rng(5)
    x = three_class_one_channel.signals
    shifted = Recordings((6.0 * x + 4.0 * rng.standard_normal(x.shape)).astype(np.float32), 4000.0)
    own = diagnose(model, three_class_one_channel, k=3)["ood_score"].to_numpy()
    far = diagnose(model, shifted, k=3)["ood_score"].to_numpy()
    assert np.median(far) > 3 * np.quantile(own, 0.9)
    rejected = diagnose(model, shifted, k=3, reject=1.0)
    assert (rejected["pred"] == "unknown").mean() > 0.9


class Planted:
    """A pickle that would run code when unpickled without weights_only."""

    def __reduce__(self):
        return (print, ("planted pickle ran",))


@pytest.fixture
def model_dir(model, tmp_path):
    return save_model(model, tmp_path / "m")


def _edit_config(d, fn):
    cfg = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps(fn(cfg)))


@pytest.mark.parametrize("breaker, match", [
    (lambda d: (d / "weights.pt").write_bytes(pickle.dumps(Planted())), "not a weights file"),
    (lambda d: (d / "config.json").write_text("[1, 2]"), "JSON object"),
    (lambda d: _edit_config(d, lambda c: {k: v for k, v in c.items() if k != "features"}), "features"),
    (lambda d: _edit_config(d, lambda c: {**c, "temperature": -1}), "temperature"),
    (lambda d: (d / "config.json").write_text((d / "config.json").read_text().replace(
        '"temperature": ', '"temperature": NaN, "x": ')), "temperature"),
    (lambda d: torch.save({k: v * float("nan") for k, v in torch.load(d / "weights.pt", weights_only=True).items()},
                          d / "weights.pt"), "not finite"),
    (lambda d: (d / "normalization.npz").write_bytes(b"garbage"), "normalization"),
])
def test_broken_model_directories_are_one_line_input_errors(model_dir, breaker, match):
    breaker(model_dir)
    with pytest.raises(InputError, match=match) as e:
        load_model(model_dir, device="cpu")
    assert "\n" not in str(e.value)


def test_bad_device_is_an_input_error(model_dir):
    with pytest.raises(InputError, match="device"):
        load_model(model_dir, device="tpu")
