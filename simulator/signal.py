"""Simulate vibration signals: draw the operating conditions, integrate, decimate, add noise.

For every signal, with its own generator ``default_rng(seed)``:

1. draw the shaft speed, the loads L_X and L_Y (Gaussian, :class:`~simulator.config.Operation`),
   the initial cage angle and the spin phase of a ball dent (uniform), the slip jitter (Gaussian,
   one value per ball-pass period, only when ``slip_jitter > 0``);
2. start from the static equilibrium of the healthy bearing (:mod:`simulator.statics`) at
   t = −settle_s, and check the step against the linearised natural frequency;
3. integrate eq. (9) with the compiled fixed-step RK4 (:mod:`simulator._kernels`) on a grid q times
   finer than the output, in parallel over signals;
4. low-pass and decimate by q inside the same compiled loop with the FIR that
   :func:`scipy.signal.resample_poly` uses (``firwin``, Kaiser window, cut-off at the output Nyquist
   frequency; designed by :func:`antialias_taps`), drop the settling samples, and add Gaussian
   sensor noise (eq. 10). The integration runs L = 10 q steps past the recording so that the last
   samples are filtered like the others;
5. optionally (off by default) pass the acceleration through a structural transfer path and add a
   healthy-machine background before the sensor noise (:mod:`simulator.machine`), and keep one
   channel (a_x, along the mean load) instead of two.

The result depends only on (defect, geometry, operation, seed), never on the number of threads.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.signal import firwin, resample_poly

from cbm_common import InputError
from cbm_common.progress import progress_bar
from simulator import _kernels
from simulator.config import Operation
from simulator.defects import Defect, angular_width, position_to_frame
from simulator.geometry import BearingGeometry
from simulator.machine import Background, TransferPath, measured
from simulator.statics import check_step, static_equilibrium

__all__ = ["META_COLUMNS", "Signal", "check_speed", "prepare", "simulate_batch", "simulate_signal"]

#: Per-signal metadata columns (the NPZ holds one array per column).
META_COLUMNS = (
    "label", "defect", "width_mm", "position_deg", "depth_m", "defect_id",
    "speed_rpm", "load_x_n", "load_y_n", "seed",
)

_CHUNK = 16  # signals per kernel call (one progress-bar step); memory per running thread: 2 x n_steps x 8 B


@dataclass(frozen=True)
class Prepared:
    """Kernel inputs for a batch (see :func:`simulator._kernels.integrate_batch`) plus drawn values."""

    par: np.ndarray
    state0: np.ndarray
    tau: np.ndarray
    knot_t0: np.ndarray
    knot_h: np.ndarray
    t0: float
    dt: float
    n_steps: int
    n_settle: int
    meta: pd.DataFrame
    rngs: list = field(repr=False)


def _seed_int(seed: int | np.random.SeedSequence | None) -> int:
    if isinstance(seed, np.random.SeedSequence):
        return int(seed.generate_state(1, np.uint64)[0] >> np.uint64(1))
    if seed is None:
        return int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return int(seed)
    raise InputError("seed", seed, "must be a non-negative integer")


def check_speed(speed_rpm: float, geometry: BearingGeometry, operation: Operation, field: str) -> None:
    """Refuse a shaft speed whose ball-pass rate Z f_r reaches a quarter of the output rate.

    Above it the fault lines and their harmonics alias, and the number of kinematic knots (one per
    ball pass) grows without bound (a 1e9 rpm request would allocate for ever).
    """
    limit = 60.0 * operation.fs_hz / (4.0 * geometry.n_balls)
    if not speed_rpm < limit:
        raise InputError(field, speed_rpm, f"must stay below {limit:.6g} rpm at fs = {operation.fs_hz:g} Hz "
                         f"(ball-pass rate Z f_r below fs/4)")


def prepare(
    defects: Sequence[Defect],
    seeds: Sequence[int],
    geometry: BearingGeometry,
    operation: Operation,
    defect_ids: Sequence[int] | None = None,
) -> Prepared:
    """Draw the per-signal conditions and build the kernel inputs (validates everything)."""
    n = len(defects)
    if len(seeds) != n:
        raise ValueError("one seed per defect is needed")
    ids = list(range(n)) if defect_ids is None else list(defect_ids)
    fs = operation.fs_hz
    q = operation.steps_per_sample
    dt = operation.step_s
    n_settle = int(math.ceil(operation.settle_s * fs))
    n_out = n_settle + operation.n_samples
    # the anti-alias FIR reaches half_taps(q) full-rate samples past the last output sample
    n_steps = n_out * q + half_taps(q)
    t0 = -n_settle / fs
    t_end = t0 + n_steps * dt
    r = geometry.ratio
    ratio_c = 0.5 * (1.0 - r)

    par = np.zeros((n, _kernels.N_PAR))
    state0 = np.zeros((n, 4))
    knot_t0 = np.zeros(n)
    knot_h = np.zeros(n)
    taus = []
    rows = []
    rngs = []
    for i, (d, s) in enumerate(zip(defects, seeds, strict=True)):
        d.check(geometry)
        seed = _seed_int(s)
        rng = np.random.default_rng(seed)
        speed = operation.speed_rpm + operation.speed_std_rpm * rng.standard_normal()
        lx = operation.load_x_n + operation.load_x_std_n * rng.standard_normal()
        ly = operation.load_y_n + operation.load_y_std_n * rng.standard_normal()
        u_cage, u_spin = rng.random(2)
        if speed <= 0:
            raise InputError("operation.speed_rpm", speed, "drawn shaft speed is not positive (lower speed_std_rpm)")
        check_speed(speed, geometry, operation, "operation.speed_rpm")
        omega_i = speed * 2.0 * math.pi / 60.0
        omega_c = ratio_c * omega_i
        # kinematic-time knots, one per ball-pass period, with a knot at t = 0
        h = 2.0 * math.pi / (geometry.n_balls * omega_c)
        n_pre = int(math.ceil(-t0 / h)) + 1
        n_knots = n_pre + int(math.ceil(t_end / h)) + 2
        tk = (np.arange(n_knots) - n_pre) * h
        if operation.slip_jitter > 0:
            rate = 1.0 + operation.slip_jitter * rng.standard_normal(n_knots - 1)
            rate = np.clip(rate, 0.5, 1.5)
            tau = np.concatenate([[0.0], np.cumsum(rate * h)])
            tau -= tau[n_pre]
        else:
            tau = tk.copy()
        theta0 = 2.0 * math.pi * u_cage
        phi0 = 0.0
        if d.kind in ("outer", "inner"):  # dent centre (inner race: at t = 0)
            phi0 = position_to_frame(d.position_deg)
        elif d.kind == "ball":  # the faulty ball's cage angle at t = 0; random spin phase of the dent
            theta0 = position_to_frame(d.position_deg)
            phi0 = 2.0 * math.pi * u_spin
        depth = d.effective_depth(geometry, operation.defect_depth_m)
        par[i] = (omega_i, lx, ly, theta0, d.code, phi0, angular_width(d.kind, d.width_mm * 1e-3, geometry), depth,
                  0 if operation.profile == "cosine" else 1, 0 if operation.ball_kinematics == "physical" else 1)
        tau_start = np.interp(t0, tk, tau)
        cage_start = theta0 + omega_c * tau_start
        xy = static_equilibrium(geometry, lx, ly, cage_start)
        check_step(geometry, operation.mass_kg, operation.damping_n_s_m, xy[0], xy[1], cage_start, dt)
        state0[i, :2] = xy
        knot_t0[i] = tk[0]
        knot_h[i] = h
        taus.append(tau)
        rngs.append(rng)
        rows.append((d.label, d.kind, d.width_mm if d.kind != "none" else 0.0,
                     d.position_deg if d.kind != "none" else 0.0, depth,
                     -1 if d.kind == "none" else int(ids[i]), speed, lx, ly, seed))
    width = max(len(t) for t in taus) if taus else 2
    tau_arr = np.zeros((n, width))
    for i, t in enumerate(taus):
        tau_arr[i, : len(t)] = t
        tau_arr[i, len(t):] = t[-1] + (np.arange(1, width - len(t) + 1)) * knot_h[i]
    meta = pd.DataFrame.from_records(rows, columns=list(META_COLUMNS))
    return Prepared(par, state0, tau_arr, knot_t0, knot_h, t0, dt, n_steps, n_settle, meta, rngs)


def half_taps(q: int) -> int:
    """Half length L of the anti-alias FIR for decimation by q (that of :func:`scipy.signal.resample_poly`)."""
    return 10 * q if q > 1 else 0


def antialias_taps(q: int) -> np.ndarray:
    """Low-pass FIR for decimation by ``q``: ``firwin(2L + 1, 1/q, window=("kaiser", 5.0))``, L = 10 q.

    The filter :func:`scipy.signal.resample_poly` designs for (up, down) = (1, q); cut-off at the
    output Nyquist frequency. ``q = 1`` gives the identity.
    """
    if q == 1:
        return np.ones(1)

    return firwin(2 * half_taps(q) + 1, 1.0 / q, window=("kaiser", 5.0))


def _kernel_args(prep: Prepared, idx: np.ndarray, geometry: BearingGeometry, operation: Operation) -> tuple:
    """The arguments both kernels share, for the signals ``idx`` (see :func:`simulator._kernels.integrate_batch`)."""
    r = geometry.ratio
    return (
        prep.par[idx], prep.state0[idx], prep.tau[idx], prep.knot_t0[idx], prep.knot_h[idx], prep.t0, prep.dt,
        prep.n_steps, geometry.n_balls, geometry.clearance_m, geometry.stiffness_n_m15, operation.mass_kg,
        operation.damping_n_s_m, 0.5 * (1.0 - r),
        geometry.pitch_diameter_m / (2.0 * geometry.ball_diameter_m) * (1.0 - r**2),
    )


def _integrate(prep: Prepared, idx: np.ndarray, geometry: BearingGeometry, operation: Operation) -> np.ndarray:
    """Full-rate accelerations (len(idx), 2, n_steps) of the selected signals (used by tests and studies)."""
    out = np.empty((len(idx), 2, prep.n_steps))
    _kernels.integrate_batch(*_kernel_args(prep, idx, geometry, operation), out)
    return out


def decimate(full: np.ndarray, q: int) -> np.ndarray:
    """Low-pass and decimate the last axis by ``q`` with :func:`scipy.signal.resample_poly`.

    The reference for the compiled decimation in :func:`simulator._kernels.simulate_batch_decimated`:
    output sample m is the filtered full-rate signal at sample m q.
    """
    if q == 1:
        return full

    return resample_poly(full, 1, q, axis=-1)


def _run_kernel(prep: Prepared, idx: np.ndarray, geometry: BearingGeometry, operation: Operation) -> np.ndarray:
    q = operation.steps_per_sample
    out = np.empty((len(idx), 2, operation.n_samples), dtype=np.float32)
    _kernels.simulate_batch_decimated(*_kernel_args(prep, idx, geometry, operation), antialias_taps(q), q,
                                      prep.n_settle, out)
    return out


def simulate_batch(
    defects: Sequence[Defect],
    seeds: Sequence[int],
    geometry: BearingGeometry | None = None,
    operation: Operation | None = None,
    defect_ids: Sequence[int] | None = None,
    workers: int | None = None,
    progress: bool = False,
    noise: bool = True,
    transfer: TransferPath | None = None,
    background: Background | None = None,
    channels: int = 2,
) -> tuple[np.ndarray, pd.DataFrame]:
    """Simulate one signal per defect.

    Parameters
    ----------
    defects, seeds:
        One :class:`Defect` and one non-negative integer seed per signal.
    geometry, operation:
        Bearing and operating conditions (defaults: Table 1 and :class:`Operation`).
    defect_ids:
        Identifier of each signal's defect (signals of one defect share it); healthy rows get −1.
    workers:
        Number of numba threads (``None``: numba's default); does not change the result.
    progress:
        Show a tqdm bar on stderr.
    noise:
        Add the sensor noise (switch off for noise-free studies).
    transfer, background:
        Structural transfer path and healthy background (:mod:`simulator.machine`); ``None``: none.
    channels:
        2 (a_x, a_y) or 1 (a_x only, the axis of the mean load).

    Returns
    -------
    signals : (N, C, T) float32
        Accelerations a_x[, a_y] in m/s² at ``operation.fs_hz``.
    meta : pandas.DataFrame
        One row per signal, columns :data:`META_COLUMNS`.
    """
    geometry = geometry or BearingGeometry()
    operation = operation or Operation()
    if channels not in (1, 2):
        raise InputError("channels", channels, "must be 1 or 2")
    if transfer is not None:
        transfer.check(operation.fs_hz)
    machine = (transfer is not None and not transfer.is_identity) or (background is not None
                                                                     and not background.is_silent)
    prep = prepare(defects, seeds, geometry, operation, defect_ids)
    n = len(defects)
    n_out = operation.n_samples
    signals = np.empty((n, channels, n_out), dtype=np.float32)
    import numba

    threads_before = numba.get_num_threads()
    if workers is not None:
        numba.set_num_threads(max(1, min(int(workers), numba.config.NUMBA_NUM_THREADS)))
    bar = progress_bar(total=n, enabled=progress and n > 0, desc="simulate", unit="signal")
    try:
        for start in range(0, n, _CHUNK):
            idx = np.arange(start, min(n, start + _CHUNK))
            acc = _run_kernel(prep, idx, geometry, operation)
            for k, i in enumerate(idx):
                if machine:
                    acc[k] = measured(acc[k], operation.fs_hz, prep.par[i, 0] / (2.0 * math.pi),
                                      int(prep.meta.at[i, "seed"]), transfer, background)
                if noise and operation.noise_std_m_s2 > 0:
                    acc[k] += operation.noise_std_m_s2 * prep.rngs[i].standard_normal(acc[k].shape)
            signals[idx] = acc[:, :channels]
            bar.update(len(idx))
    finally:
        bar.close()
        numba.set_num_threads(threads_before)
    return signals, prep.meta


@dataclass(frozen=True)
class Signal:
    """One simulated signal.

    Attributes
    ----------
    data : (C, T) float32
        a_x and a_y (or a_x alone) in m/s².
    fs_hz : float
        Sampling rate.
    meta : dict
        The :data:`META_COLUMNS` values of the signal.
    """

    data: np.ndarray
    fs_hz: float
    meta: dict

    @property
    def time_s(self) -> np.ndarray:
        """Sample times (s) from the start of the recording, shape (T,)."""
        return np.arange(self.data.shape[-1]) / self.fs_hz


def simulate_signal(
    defect: Defect | None = None,
    *,
    geometry: BearingGeometry | None = None,
    operation: Operation | None = None,
    seed: int | np.random.SeedSequence | None = 0,
    noise: bool = True,
    transfer: TransferPath | None = None,
    background: Background | None = None,
    channels: int = 2,
) -> Signal:
    """Simulate one signal of ``defect`` (default: healthy); see :func:`simulate_batch`."""
    operation = operation or Operation()
    signals, meta = simulate_batch([defect or Defect()], [_seed_int(seed)], geometry, operation, [0], noise=noise,
                                   transfer=transfer, background=background, channels=channels)
    return Signal(signals[0], float(operation.fs_hz), meta.iloc[0].to_dict())
