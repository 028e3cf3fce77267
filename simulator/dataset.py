"""Labelled datasets: the paper's training and test protocols and random defect-persistent sets.

Section 4.1 of the paper:

* ``paper-train``: 135 healthy signals and 45 defects (types O, I, B x widths 0.3, 0.5, 0.8 mm x
  positions −90, −45, 0, 45, 90°) with 3 signals each (270 signals);
* ``paper-test``: 15 healthy signals and 45 faulty ones (15 per type), each its own defect, with
  widths ~ U(0.3, 0.8) mm and positions ~ U(−90°, 90°) (the paper says "random sizes and positions";
  the ranges are those of the training grid);
* ``random``: N signals whose states follow a mix (default equal shares of H, O, I, B), with several
  signals per defect (default 3) for defect-persistent posterior banks.

Protocol controls (every protocol with random defects): the width range (uniform, mm), the position
range (uniform, degrees; e.g. ``(-120, -60)`` keeps outer-race dents in the load zone) and the depth
range (log-uniform, m; default: the operation's nominal depth). The load is the operation's
(``[operation] load_x_n`` ...). :func:`merge` joins datasets into one (defect ids kept distinct).

Each signal gets its own child of ``SeedSequence(seed)`` (``SeedSequence.spawn``), which fixes its
operating conditions and noise; random defect sizes and positions come from one more child. So the
same seed gives the same dataset for any number of workers.

Before any allocation the memory a dataset needs is estimated (:func:`memory_bytes`) and refused
above ``max_memory_bytes`` (default :data:`DEFAULT_MAX_MEMORY`) with the size and the limit.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from cbm_common import InputError, as_seed_sequence
from simulator.config import Operation
from simulator.defects import Defect
from simulator.geometry import BearingGeometry
from simulator.io import SignalBank
from simulator.machine import Background, TransferPath
from simulator.signal import _CHUNK, check_speed, half_taps, simulate_batch

__all__ = ["DEFAULT_MAX_MEMORY", "PAPER_POSITIONS_DEG", "PAPER_WIDTHS_MM", "PROTOCOLS", "DefectPlan", "memory_bytes",
           "merge", "plan", "simulate"]

#: Default memory limit of one simulation (bytes); ``max_memory_bytes`` / ``cbm simulate --max-memory`` raise it.
DEFAULT_MAX_MEMORY = 4 * 2**30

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
    depth_range_m: tuple[float, float] | None = None,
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
    depth_range_m:
        ``(low, high)``: each random defect draws its nominal depth log-uniformly in it (m), after its
        width and position (``None``: ``depth_m`` for all, and no draw, so the dataset is the one
        earlier versions gave).

    Returns
    -------
    DefectPlan
        ``defects`` and ``defect_ids`` (−1 for healthy signals), in signal order.
    """
    rng = rng or np.random.default_rng(0)
    lo, hi = width_range_mm
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise InputError("width_range_mm", width_range_mm, "must satisfy 0 < low <= high, finite (mm)")
    plo, phi = position_range_deg
    if not (plo <= phi and math.isfinite(plo) and math.isfinite(phi)):
        raise InputError("position_range_deg", position_range_deg, "must satisfy low <= high, both finite (deg)")
    if protocol == "paper-train":  # the paper's grid of widths and positions: a range would be ignored
        for name, value, default in (("width_range_mm", width_range_mm, (0.3, 0.8)),
                                     ("position_range_deg", position_range_deg, (-90.0, 90.0)),
                                     ("depth_range_m", depth_range_m, None)):
            if (None if value is None else tuple(float(v) for v in value)) != default:
                raise InputError(name, value, "paper-train puts its dents on the paper's grid of widths "
                                 f"{PAPER_WIDTHS_MM} mm and positions {PAPER_POSITIONS_DEG} deg; random ranges "
                                 "apply to paper-test and random")
    if depth_range_m is not None:
        dlo, dhi = depth_range_m
        if not (0 < dlo <= dhi and np.isfinite(dhi)):
            raise InputError("depth_range_m", depth_range_m, "must satisfy 0 < low <= high (m)")

    def dent(kind: str) -> Defect:
        w = float(rng.uniform(lo, hi))
        pos = float(rng.uniform(plo, phi))
        depth = depth_m if depth_range_m is None else float(np.exp(rng.uniform(np.log(dlo), np.log(dhi))))
        return Defect(kind, w, pos, depth)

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
                add(dent(kind), 1, did)
                did += 1
    elif protocol == "random":
        if n is None or isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError("n", n, "the random protocol needs a number of signals >= 1")
        if not isinstance(signals_per_defect, (int, np.integer)) or signals_per_defect < 1:
            raise InputError("signals_per_defect", signals_per_defect, "must be an integer >= 1")
        counts = _largest_remainder(int(n), _check_mix(mix))
        add(Defect(), int(counts[0]), -1)
        did = 0
        for kind, count in zip(_FAULTS, counts[1:], strict=True):
            left = int(count)
            while left > 0:
                k = min(signals_per_defect, left)
                add(dent(kind), k, did)
                did += 1
                left -= k
    else:
        raise InputError("protocol", protocol, f"unknown protocol (allowed: {', '.join(PROTOCOLS)})")
    if protocol != "random" and n is not None and n != len(defects):
        raise InputError("n", n, f"protocol {protocol} has a fixed size of {len(defects)} signals")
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
    depth_range_m: tuple[float, float] | None = None,
    transfer: TransferPath | None = None,
    background: Background | None = None,
    channels: int = 2,
    max_memory_bytes: float = DEFAULT_MAX_MEMORY,
    severity_range: tuple[float, float] | None = None,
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
    depth_range_m:
        Log-uniform range of the random defects' nominal depths (m); ``None``: the operation's depth.
    transfer, background:
        Structural transfer path and healthy background (:mod:`simulator.machine`); default none.
    channels:
        2 (a_x, a_y) or 1 (a_x).
    max_memory_bytes:
        Refuse a dataset whose estimated memory (:func:`memory_bytes`) exceeds it.
    severity_range:
        ``(low, high)``: every faulty signal draws its severity, its RMS over that of its healthy
        twin (:mod:`simulator.severity`), uniformly in it, and its dent depth is set to reach it
        (between 0.01 µm and the width's cap; the ``severity`` column holds the value reached).
        ``None``: the depths of ``depth_range_m`` or the operation's.

    Returns
    -------
    SignalBank
        ``signals`` (N, C, T) float32, ``fs_hz``, ``meta`` (DataFrame, one row per signal) and
        ``header``; :meth:`SignalBank.write` saves it as ``.npz``.
    """
    geometry = geometry or BearingGeometry()
    operation = operation or Operation()
    if channels not in (1, 2):
        raise InputError("channels", channels, "must be 1 or 2")
    check_speed(operation.speed_rpm, geometry, operation, "operation.speed_rpm")
    if transfer is not None:
        transfer.check(operation.fs_hz)
    root = as_seed_sequence(seed)
    # child 0: defect sizes and positions (independent of N); children 1..N: one per signal
    draws = np.random.default_rng(root.spawn(1)[0])
    if protocol is None:
        count = 1 if n is None else n
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise InputError("n", n, "must be an integer >= 1")
        d = defect or Defect()
        d.check(geometry)
        dplan = DefectPlan((d,) * int(count), ((0 if d.kind != "none" else -1),) * int(count))
    else:
        if defect is not None:
            raise InputError("defect", defect.kind, "give either a protocol or a single defect, not both")
        if protocol == "random" and isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1:
            _check_memory(int(n), operation, channels, max_memory_bytes)
        dplan = plan(protocol, n=n, mix=mix, signals_per_defect=signals_per_defect, width_range_mm=width_range_mm,
                     position_range_deg=position_range_deg, rng=draws, depth_range_m=depth_range_m)
    for d in set(dplan.defects):
        d.check(geometry)
    _check_memory(len(dplan), operation, channels, max_memory_bytes)
    children = root.spawn(len(dplan))
    seeds = [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]
    if severity_range is None:
        signals, meta = simulate_batch(dplan.defects, seeds, geometry, operation, dplan.defect_ids, workers=workers,
                                       progress=progress, noise=noise, transfer=transfer, background=background,
                                       channels=channels)
    else:
        slo, shi = _check_severity(severity_range)
        targets = draws.uniform(slo, shi, len(dplan))  # after the defect draws: they stay as without it

        def run(defs, sds, ids, bar=False):
            return simulate_batch(defs, sds, geometry, operation, ids, workers=workers, progress=bar, noise=noise,
                                  transfer=transfer, background=background, channels=channels)

        from simulator.severity import simulate_with_severity

        signals, meta = simulate_with_severity(dplan.defects, seeds, targets, geometry, operation, dplan.defect_ids,
                                               run=run, progress=progress)
    header = {
        "protocol": protocol or "single",
        "root_seed": int(root.entropy) if isinstance(root.entropy, int) else str(root.entropy),
        "bearing": geometry.to_dict(),
        "operation": operation.to_dict(),
        "noise": bool(noise),
        "signals_per_defect": int(signals_per_defect),
        "mix": [float(v) for v in mix],
    }
    # opt-in settings are recorded only when used, so default headers stay as they were
    if channels != 2:
        header["channels"] = ["a_x"]
    if transfer is not None:
        header["transfer"] = transfer.to_dict()
    if background is not None:
        header["background"] = background.to_dict()
    if severity_range is not None:
        header["severity_range"] = [float(v) for v in severity_range]
        header["severity"] = "fault RMS / RMS of the same signal without the dent"
    if depth_range_m is not None:
        header["depth_range_m"] = [float(v) for v in depth_range_m]
    if protocol is not None and (tuple(width_range_mm) != (0.3, 0.8) or tuple(position_range_deg) != (-90.0, 90.0)):
        header["width_range_mm"] = [float(v) for v in width_range_mm]
        header["position_range_deg"] = [float(v) for v in position_range_deg]
    return SignalBank(signals, float(operation.fs_hz), meta, header)


def _check_severity(severity_range) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in severity_range)
    except (TypeError, ValueError):
        raise InputError("severity_range", severity_range, "must be two numbers LOW,HIGH") from None
    if not (math.isfinite(hi) and 1.0 <= lo <= hi):
        raise InputError("severity_range", severity_range, "must satisfy 1 <= low <= high (fault RMS over healthy "
                         "RMS)")
    return lo, hi


def memory_bytes(n: int, operation: Operation, channels: int = 2) -> int:
    """Estimated peak memory (bytes) of simulating and writing ``n`` signals.

    The output (N, C, T) float32 twice (the array and the file buffer), each running kernel chunk's
    (chunk, 2, T) float32 and its threads' (2, n_steps) float64 full-rate buffers, where
    n_steps = q (T + settle samples) + L.
    """
    t = operation.n_samples
    q = operation.steps_per_sample
    n_steps = (t + int(np.ceil(operation.settle_s * operation.fs_hz))) * q + half_taps(q)

    threads = os.cpu_count() or 1
    return int(2 * n * channels * t * 4 + min(n, _CHUNK) * 2 * t * 8 + threads * 2 * n_steps * 8)


def _check_memory(n: int, operation: Operation, channels: int, limit: float) -> None:
    need = memory_bytes(n, operation, channels)
    if need > limit:
        raise InputError("size", f"{n} signals x {channels} x {operation.n_samples} samples",
                         f"needs about {need / 1e9:.3g} GB, above the limit of {limit / 1e9:.3g} GB "
                         "(shorten --duration, lower --fs or --n, or raise --max-memory)")


def merge(banks: Sequence[SignalBank], sources: Sequence[str] = ()) -> SignalBank:
    """Join signal banks of equal rate, length and channels into one; defect ids stay distinct.

    The ids of bank k are shifted past those of banks 0..k-1 (healthy rows keep -1); the header
    lists the parts' headers (and ``sources``, e.g. their file names).
    """
    if len(banks) < 1:
        raise InputError("merge", [], "needs at least one signal bank")
    first = banks[0]

    metas, offset = [], 0
    for k, b in enumerate(banks):
        name = sources[k] if k < len(sources) else str(k)
        if b.fs_hz != first.fs_hz or b.signals.shape[1:] != first.signals.shape[1:]:
            raise InputError("merge", name, f"has {b.signals.shape[1]} channel(s) x {b.signals.shape[2]} samples at "
                             f"{b.fs_hz:g} Hz; the first has {first.signals.shape[1]} x {first.signals.shape[2]} at "
                             f"{first.fs_hz:g} Hz")
        m = b.meta.copy()
        ids = m["defect_id"].to_numpy(dtype=np.int64)
        m["defect_id"] = np.where(ids >= 0, ids + offset, -1)
        offset = int(max(offset, m["defect_id"].max() + 1))
        metas.append(m)
    header = {"protocol": "merged", "parts": [b.header for b in banks], "sources": list(sources)}
    if first.signals.shape[1] == 1:
        header["channels"] = ["a_x"]
    return SignalBank(np.concatenate([b.signals for b in banks]), first.fs_hz,
                      pd.concat(metas, ignore_index=True), header)
