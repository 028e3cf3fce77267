"""Faults as quiet as real ones: each faulty signal's dent depth is set so that its RMS over its
healthy twin's (the same seed without the dent) is the drawn severity."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from simulator.config import Operation
from simulator.dataset import simulate
from simulator.defects import depth_cap
from simulator.geometry import BearingGeometry
from simulator.io import load_signals
from simulator.machine import Background, Resonance, TransferPath

OP = Operation(fs_hz=20000.0, duration_s=0.25, noise_std_m_s2=0.5)
MACHINE = {"transfer": TransferPath((Resonance(6000.0, 0.04, 8.0),)), "background": Background(1.0, (0.3,), 0.2)}


@pytest.fixture(scope="module")
def bank():
    return simulate("random", n=12, mix=(0.25, 0.25, 0.25, 0.25), signals_per_defect=1, seed=4, operation=OP,
                    channels=1, position_range_deg=(-120.0, -60.0), severity_range=(1.1, 2.0), **MACHINE)


def _rms(x):
    x = np.asarray(x, dtype=np.float64)
    return np.sqrt(np.mean((x - x.mean(axis=-1, keepdims=True)) ** 2, axis=(1, 2)))


def test_reached_severity_is_the_measured_rms_ratio(bank):
    twins = simulate(None, n=1, seed=4, operation=OP, channels=1, **MACHINE)  # shape only
    assert twins.signals.shape[1:] == bank.signals.shape[1:]
    m = bank.meta
    faulty = m["label"] != "H"
    assert np.all(m.loc[~faulty, "severity"] == 1.0)
    # independent check: the healthy twin of each faulty row, simulated by seed alone
    from simulator.defects import Defect
    from simulator.signal import simulate_batch

    seeds = m.loc[faulty, "seed"].to_list()
    twin, _ = simulate_batch([Defect()] * len(seeds), seeds, BearingGeometry(), OP, channels=1, **MACHINE)
    ratio = _rms(bank.signals[faulty.to_numpy()]) / _rms(twin)
    assert ratio == pytest.approx(m.loc[faulty, "severity"].to_numpy(), rel=1e-6)


def test_targets_in_range_are_reached_with_depths_below_the_cap(bank):
    m = bank.meta[bank.meta["label"] != "H"]
    sev = m["severity"].to_numpy()
    caps = np.array([depth_cap(w * 1e-3, BearingGeometry().ball_diameter_m) for w in m["width_mm"]])
    reachable = m["depth_m"].to_numpy() < caps * (1 - 1e-9)
    assert reachable.sum() >= len(m) - 1
    assert np.all((sev[reachable] > 1.1 * 0.99) & (sev[reachable] < 2.0 * 1.01))
    assert np.all(m["depth_m"] > 0) and np.all(m["depth_m"] <= caps * (1 + 1e-12))


def test_a_barely_visible_fault_has_a_sub_micron_dent():
    b = simulate("random", n=3, mix=(0, 1, 0, 0), signals_per_defect=1, seed=5, operation=OP, channels=1,
                 position_range_deg=(-100.0, -80.0), severity_range=(1.03, 1.05), **MACHINE)
    assert np.all(b.meta["depth_m"] < 1e-6)
    assert np.all(np.abs(b.meta["severity"] - 1.04) < 0.025)


def test_an_unloaded_outer_race_dent_keeps_the_cap_and_says_so():
    """Outside the load zone no depth makes a vibration: the cap is kept and the severity reported is
    the one reached (about 1), never the target."""
    b = simulate("random", n=2, mix=(0, 1, 0, 0), signals_per_defect=1, seed=6, operation=OP, channels=1,
                 position_range_deg=(80.0, 90.0), severity_range=(2.0, 3.0), **MACHINE)
    caps = [depth_cap(w * 1e-3, BearingGeometry().ball_diameter_m) for w in b.meta["width_mm"]]
    assert b.meta["depth_m"].to_numpy() == pytest.approx(caps)
    assert np.all(b.meta["severity"] < 1.05)


def test_severity_round_trips_and_is_reproducible(bank, tmp_path):
    bank.write(tmp_path / "b.npz")
    back = load_signals(tmp_path / "b.npz")
    assert np.array_equal(back.meta["severity"], bank.meta["severity"])
    assert back.header["severity_range"] == [1.1, 2.0]
    again = simulate("random", n=12, mix=(0.25, 0.25, 0.25, 0.25), signals_per_defect=1, seed=4, operation=OP,
                     channels=1, position_range_deg=(-120.0, -60.0), severity_range=(1.1, 2.0), workers=1, **MACHINE)
    assert np.array_equal(again.signals, bank.signals)


def test_defaults_are_unchanged_and_bad_ranges_are_refused():
    plain = simulate("random", n=4, seed=4, operation=OP, channels=1)
    assert "severity" not in plain.meta.columns and "severity_range" not in plain.header
    for bad in ((0.9, 2.0), (2.0, 1.5), (1.0, float("inf"))):
        with pytest.raises(InputError, match="severity_range"):
            simulate("random", n=4, seed=4, operation=OP, channels=1, severity_range=bad)
