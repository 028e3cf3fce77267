"""Dataset protocols (paper section 4.1), defect ids, seeding independent of workers."""

from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError
from simulator.config import Operation
from simulator.dataset import PAPER_POSITIONS_DEG, PAPER_WIDTHS_MM, plan, simulate
from simulator.defects import Defect

SHORT = Operation(duration_s=0.01, settle_s=0.005)


def test_paper_train_plan():
    p = plan("paper-train")
    kinds = np.array([d.kind for d in p.defects])
    ids = np.array(p.defect_ids)
    assert len(p) == 270 and (kinds == "none").sum() == 135
    assert np.all(ids[kinds == "none"] == -1)
    faulty = [(d.kind, d.width_mm, d.position_deg) for d in p.defects if d.kind != "none"]
    assert set(faulty) == {(k, w, pos) for k in ("outer", "inner", "ball") for w in PAPER_WIDTHS_MM
                           for pos in PAPER_POSITIONS_DEG}
    # 45 defects x 3 signals; a defect's signals share one id, ids unique across defects
    _, counts = np.unique(ids[ids >= 0], return_counts=True)
    assert len(counts) == 45 and np.all(counts == 3)
    for i in np.unique(ids[ids >= 0]):
        assert len({p.defects[k] for k in np.flatnonzero(ids == i)}) == 1


def test_paper_test_plan():
    p = plan("paper-test", rng=np.random.default_rng(4))
    kinds = [d.kind for d in p.defects]
    assert len(p) == 60 and kinds.count("none") == 15
    assert kinds.count("outer") == kinds.count("inner") == kinds.count("ball") == 15
    faulty = [d for d in p.defects if d.kind != "none"]
    assert all(0.3 <= d.width_mm <= 0.8 and -90 <= d.position_deg <= 90 for d in faulty)
    assert len(set(i for i in p.defect_ids if i >= 0)) == 45
    with pytest.raises(InputError, match="fixed size"):
        plan("paper-test", n=10)


def test_random_plan_mix_and_signals_per_defect():
    p = plan("random", n=103, mix=(0.4, 0.2, 0.2, 0.2), signals_per_defect=4, rng=np.random.default_rng(1))
    kinds = [d.kind for d in p.defects]
    assert len(p) == 103 and kinds.count("none") == 41
    ids = np.array(p.defect_ids)
    _, counts = np.unique(ids[ids >= 0], return_counts=True)
    assert counts.max() == 4 and counts.sum() == 62
    with pytest.raises(InputError):
        plan("random")
    with pytest.raises(InputError, match="mix"):
        plan("random", n=5, mix=(1, -1, 0, 0))
    with pytest.raises(InputError, match="protocol"):
        plan("paper")


def test_same_seed_same_signals_for_any_workers():
    a = simulate("random", n=10, seed=7, operation=SHORT, workers=1)
    b = simulate("random", n=10, seed=7, operation=SHORT, workers=2)
    c = simulate("random", n=10, seed=8, operation=SHORT)
    assert np.array_equal(a.signals, b.signals) and a.meta.equals(b.meta)
    assert not np.array_equal(a.signals, c.signals)
    assert a.signals.dtype == np.float32 and a.signals.shape == (10, 2, 200)


def test_per_signal_seed_reproduces_the_row():
    from simulator.signal import simulate_signal

    bank = simulate("paper-test", seed=3, operation=SHORT)
    row = bank.meta.iloc[20]
    one = simulate_signal(Defect(row.defect, row.width_mm, row.position_deg), seed=int(row.seed), operation=SHORT)
    assert np.array_equal(one.data, bank.signals[20])
    # the operating conditions were drawn per signal
    assert bank.meta["speed_rpm"].std() > 5 and bank.meta["load_x_n"].std() > 5


def test_single_defect_run():
    bank = simulate(n=3, defect=Defect("inner", 0.5, 0), operation=SHORT, seed=1)
    assert list(bank.meta["label"]) == ["I"] * 3 and set(bank.meta["defect_id"]) == {0}
    assert bank.header["protocol"] == "single"
    with pytest.raises(InputError):
        simulate("random", n=3, defect=Defect("inner", 0.5, 0))
    with pytest.raises(InputError, match="ball diameter"):
        simulate(defect=Defect("outer", 12.0, 0))


def test_protocol_ranges_position_width_and_log_uniform_depth():
    from simulator.dataset import plan

    p = plan("random", n=600, signals_per_defect=1, position_range_deg=(-120.0, -60.0), width_range_mm=(0.4, 0.6),
             depth_range_m=(1e-6, 1e-4), rng=np.random.default_rng(0))
    faults = [d for d in p.defects if d.kind != "none"]
    pos = np.array([d.position_deg for d in faults])
    depth = np.array([d.depth_m for d in faults])
    assert pos.min() >= -120 and pos.max() <= -60
    assert all(0.4 <= d.width_mm <= 0.6 for d in faults)
    assert depth.min() >= 1e-6 and depth.max() <= 1e-4
    # log-uniform: log10(depth) is uniform on [-6, -4], so its mean is -5 and half lies below 1e-5
    assert np.mean(np.log10(depth)) == pytest.approx(-5.0, abs=0.1)
    assert np.mean(depth < 1e-5) == pytest.approx(0.5, abs=0.08)
    # each dent draws its depth after its width and position: the first dent's width and position are
    # those of a plan without a depth range
    q = plan("random", n=600, signals_per_defect=1, position_range_deg=(-120.0, -60.0), width_range_mm=(0.4, 0.6),
             rng=np.random.default_rng(0))
    first = next(i for i, d in enumerate(q.defects) if d.kind != "none")
    assert (q.defects[first].width_mm, q.defects[first].position_deg) == (faults[0].width_mm, faults[0].position_deg)


def test_merge_keeps_defect_ids_distinct():
    from simulator.dataset import merge

    op = Operation(duration_s=0.01, settle_s=0.005)
    a = simulate("random", n=8, seed=1, operation=op)
    b = simulate("random", n=8, seed=2, operation=op)
    m = merge([a, b], ["a", "b"])
    assert len(m) == 16 and m.header["protocol"] == "merged"
    ids_a = set(m.meta["defect_id"][:8]) - {-1}
    ids_b = set(m.meta["defect_id"][8:]) - {-1}
    assert ids_a and ids_b and not ids_a & ids_b
    with pytest.raises(InputError, match="channel"):
        merge([a, simulate("random", n=4, seed=3, operation=op, channels=1)], ["a", "c"])


def test_huge_requests_are_refused_before_allocating():
    with pytest.raises(InputError, match="GB"):
        simulate(None, operation=Operation(duration_s=1e6))
    with pytest.raises(InputError, match="GB"):
        simulate("random", n=10**9)
    with pytest.raises(InputError, match="speed_rpm"):
        simulate(None, operation=Operation(speed_rpm=1e9))
