"""Labelled datasets: the paper's training and test protocols and random defect-persistent sets.

Section 4.1 of the paper:

* ``paper-train``: 135 healthy signals and 45 defects (types O, I, B x widths 0.3, 0.5, 0.8 mm x
  positions −90, −45, 0, 45, 90°) with 3 signals each (270 signals);
* ``paper-test``: 15 healthy signals and 45 faulty ones (15 per type), each its own defect, with
  widths ~ U(0.3, 0.8) mm and positions ~ U(−90°, 90°) (the paper says "random sizes and positions";
  the ranges are those of the training grid);
* ``random``: N signals whose states follow a mix (default equal shares of H, O, I, B), with several
  signals per defect (default 3) for defect-persistent posterior banks.

Each signal gets its own child of ``SeedSequence(seed)`` (``SeedSequence.spawn``), which fixes its
operating conditions and noise; random defect sizes and positions come from one more child. So the
same seed gives the same dataset for any number of workers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cbm_common import InputError, as_seed_sequence
from simulator.config import Operation
from simulator.defects import Defect
from simulator.geometry import BearingGeometry
from simulator.io import SignalBank
from simulator.signal import simulate_batch

__all__ = ["PAPER_POSITIONS_DEG", "PAPER_WIDTHS_MM", "PROTOCOLS", "DefectPlan", "plan", "simulate"]

PROTOCOLS = ("paper-train", "paper-test", "random")
PAPER_WIDTHS_MM = (0.3, 0.5, 0.8)
PAPER_POSITIONS_DEG = (-90.0, -45.0, 0.0, 45.0, 90.0)
_FAULTS = ("outer", "inner", "ball")


@dataclass(frozen=True)
class DefectPlan:
    """The signals of a dataset before simulation: one defect and defect id per signal."""

    defects: tuple[Defect, ...]
    defect_ids: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.defects)


def _largest_remainder(n: int, mix: np.ndarray) -> np.ndarray:
    raw = mix * n
    counts = np.floor(raw).astype(int)
    rest = n - counts.sum()
    order = np.argsort(-(raw - counts), kind="stable")
    counts[order[:rest]] += 1
    return counts


def _check_mix(mix: Sequence[float]) -> np.ndarray:
    arr = np.asarray(mix, dtype=float)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or arr.sum() <= 0:
        raise InputError("mix", list(mix), "must be 4 non-negative shares of H, O, I, B with a positive sum")
    return arr / arr.sum()


def plan(
    protocol: str,
    *,
    n: int | None = None,
    mix: Sequence[float] = (0.25, 0.25, 0.25, 0.25),
    signals_per_defect: int = 3,
    width_range_mm: tuple[float, float] = (0.3, 0.8),
    position_range_deg: tuple[float, float] = (-90.0, 90.0),
    depth_m: float | None = None,
    rng: np.random.Generator | None = None,
) -> DefectPlan:
    """List the defects of a protocol (see the module docstring), one per signal, before simulation.

    Parameters
    ----------
    protocol:
        ``"paper-train"``, ``"paper-test"`` or ``"random"``.
    n:
        Number of signals: required for ``random``; for a paper protocol it must equal its size.
    mix, signals_per_defect:
        ``random`` only: shares of H, O, I, B (normalised) and signals per defect.
    width_range_mm, position_range_deg:
        Uniform ranges of the random widths (mm) and positions (deg, −90 = mean load direction).
    depth_m:
        Nominal dent depth (m); ``None`` takes the operation's default at simulation time.
    rng:
        Draws the random widths and positions (default ``default_rng(0)``).

    Returns
    -------
    DefectPlan
        ``defects`` and ``defect_ids`` (−1 for healthy signals), in signal order.
    """
    rng = rng or np.random.default_rng(0)
    lo, hi = width_range_mm
    if not (0 < lo <= hi):
        raise InputError("width_range_mm", width_range_mm, "must satisfy 0 < low <= high")
    plo, phi = position_range_deg
    if not plo <= phi:
        raise InputError("position_range_deg", position_range_deg, "must satisfy low <= high")
    defects: list[Defect] = []
    ids: list[int] = []

    def add(d: Defect, k: int, did: int) -> None:
        defects.extend([d] * k)
        ids.extend([did if d.kind != "none" else -1] * k)

    if protocol == "paper-train":
        add(Defect(), 135, -1)
        did = 0
        for kind in _FAULTS:
            for w in PAPER_WIDTHS_MM:
                for pos in PAPER_POSITIONS_DEG:
                    add(Defect(kind, w, pos, depth_m), 3, did)
                    did += 1
    elif protocol == "paper-test":
        add(Defect(), 15, -1)
        did = 0
        for kind in _FAULTS:
            for _ in range(15):
                add(Defect(kind, float(rng.uniform(lo, hi)), float(rng.uniform(plo, phi)), depth_m), 1, did)
                did += 1
    elif protocol == "random":
        if n is None or isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError("--n", n, "the random protocol needs a number of signals >= 1")
        if not isinstance(signals_per_defect, (int, np.integer)) or signals_per_defect < 1:
            raise InputError("signals_per_defect", signals_per_defect, "must be an integer >= 1")
        counts = _largest_remainder(int(n), _check_mix(mix))
        add(Defect(), int(counts[0]), -1)
        did = 0
        for kind, count in zip(_FAULTS, counts[1:], strict=True):
            left = int(count)
            while left > 0:
                k = min(signals_per_defect, left)
                add(Defect(kind, float(rng.uniform(lo, hi)), float(rng.uniform(plo, phi)), depth_m), k, did)
                did += 1
                left -= k
    else:
        raise InputError("--protocol", protocol, f"unknown protocol (allowed: {', '.join(PROTOCOLS)})")
    if protocol != "random" and n is not None and n != len(defects):
        raise InputError("--n", n, f"protocol {protocol} has a fixed size of {len(defects)} signals")
    return DefectPlan(tuple(defects), tuple(ids))


def simulate(
    protocol: str | None = None,
    *,
    n: int | None = None,
    defect: Defect | None = None,
    geometry: BearingGeometry | None = None,
    operation: Operation | None = None,
    seed: int | np.random.SeedSequence | None = 0,
    workers: int | None = None,
    mix: Sequence[float] = (0.25, 0.25, 0.25, 0.25),
    signals_per_defect: int = 3,
    width_range_mm: tuple[float, float] = (0.3, 0.8),
    position_range_deg: tuple[float, float] = (-90.0, 90.0),
    progress: bool = False,
    noise: bool = True,
) -> SignalBank:
    """Simulate a dataset (the Python form of ``cbm simulate``).

    Parameters
    ----------
    protocol:
        ``"paper-train"``, ``"paper-test"`` or ``"random"``; ``None`` simulates ``n`` (default 1)
        signals of the single ``defect`` (default healthy), which share one defect id.
    n:
        Number of signals (``random`` and single-defect runs; must match a paper protocol's size).
    defect:
        The defect of a single-defect run (not allowed together with ``protocol``).
    geometry, operation:
        Bearing and operating conditions (defaults: Table 1 and :class:`Operation`).
    seed:
        Root seed. Child 0 of ``SeedSequence(seed)`` draws the random defect sizes and positions,
        child i + 1 fixes signal i (its ``seed`` column is derived from that child).
    workers:
        Numba threads; the result does not depend on it.
    mix, signals_per_defect, width_range_mm, position_range_deg:
        Settings of the ``random`` protocol (the widths and positions also of ``paper-test``).
    progress:
        Show a tqdm progress bar on stderr.
    noise:
        Add the sensor noise.

    Returns
    -------
    SignalBank
        ``signals`` (N, 2, T) float32, ``fs_hz``, ``meta`` (DataFrame, one row per signal) and
        ``header``; :meth:`SignalBank.write` saves it as ``.npz``.
    """
    geometry = geometry or BearingGeometry()
    operation = operation or Operation()
    root = as_seed_sequence(seed)
    # child 0: defect sizes and positions (independent of N); children 1..N: one per signal
    draws = np.random.default_rng(root.spawn(1)[0])
    if protocol is None:
        count = 1 if n is None else n
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise InputError("--n", n, "must be an integer >= 1")
        d = defect or Defect()
        d.check(geometry)
        dplan = DefectPlan((d,) * int(count), ((0 if d.kind != "none" else -1),) * int(count))
    else:
        if defect is not None:
            raise InputError("--defect", defect.kind, "give either a protocol or a single defect, not both")
        dplan = plan(protocol, n=n, mix=mix, signals_per_defect=signals_per_defect, width_range_mm=width_range_mm,
                     position_range_deg=position_range_deg, rng=draws)
    for d in set(dplan.defects):
        d.check(geometry)
    children = root.spawn(len(dplan))
    seeds = [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]
    signals, meta = simulate_batch(dplan.defects, seeds, geometry, operation, dplan.defect_ids, workers=workers,
                                   progress=progress, noise=noise)
    header = {
        "protocol": protocol or "single",
        "root_seed": int(root.entropy) if isinstance(root.entropy, int) else str(root.entropy),
        "bearing": geometry.to_dict(),
        "operation": operation.to_dict(),
        "noise": bool(noise),
        "signals_per_defect": int(signals_per_defect),
        "mix": [float(v) for v in mix],
    }
    return SignalBank(signals, float(operation.fs_hz), meta, header)
