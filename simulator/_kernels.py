"""Compiled kernels: Hertzian ball forces and the fixed-step RK4 of the 2-DOF shaft model.

The kernels trust their inputs (validation happens in :mod:`simulator.signal`), draw no random
numbers and take arrays and scalars only. Per signal ``i`` the row ``par[i]`` holds (see the
``P_*`` indices below) the shaft speed, the loads, the initial cage angle, the defect code and
its geometry; ``tau[i]`` holds the kinematic time at equally spaced knots (slip jitter; with no
slip it equals the time itself); ``state0[i]`` the initial (x, y, vx, vy).

Model (paper eqs. 3, 5–9), ball j at θ_j(t) = θ_0 + ω_c τ(t) + 2πj/Z:

    δ_j = x cos θ_j + y sin θ_j − C_r − β_j(t),   F_j = K max(δ_j, 0)^1.5,
    M ẍ + c ẋ + Σ F_j cos θ_j = L_X,   M ÿ + c ẏ + Σ F_j sin θ_j = L_Y,

β_j = depth · cos(π a / φ) for |a| <= φ/2 (trigonometric dent, eq. 5; or ``depth`` for a
rectangular one), where a is the angle between the contact and the dent centre:
outer race a = θ_j − φ_o; inner race a = θ_j − (φ_0 + ω_i t); ball (one ball, j = 0) a = ζ or
ζ + π with the spin angle ζ = ψ_b + ω_b τ(t) (physical) or ψ_b + ω_b τ(t) + θ_0(t) (paper eq. 4).

The output is the acceleration (ẍ, ÿ) at the start of every step, i.e. on the integration grid
t_n = t_start + n dt; it is low-passed and decimated afterwards.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["N_PAR", "integrate_batch", "simulate_batch_decimated"]

# Column indices of the per-signal parameter rows.
P_OMEGA_I = 0  # shaft speed ω_i (rad/s)
P_LX = 1  # external load L_X (N)
P_LY = 2  # external load L_Y (N)
P_THETA0 = 3  # cage angle of ball 0 at t = 0 (rad, x/y frame)
P_CODE = 4  # defect: 0 none, 1 outer race, 2 inner race, 3 ball
P_PHI0 = 5  # dent centre: outer fixed angle / inner angle at t = 0 / spin phase ψ_b of a ball dent (rad)
P_WIDTH = 6  # angular width φ of the dent (rad)
P_DEPTH = 7  # effective depth (m)
P_PROFILE = 8  # 0 trigonometric (eq. 5), 1 rectangular
P_BALLMODE = 9  # 0 physical spin angle, 1 paper eq. (4)
N_PAR = 10

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _wrap(a):
    """Angle in [-π, π)."""
    return a - TWO_PI * math.floor((a + math.pi) / TWO_PI)


@njit(cache=True, inline="always")
def _dent(a, width, depth, profile):
    """Extra clearance of a dent at angle ``a`` from its centre (0 outside |a| <= width/2)."""
    if abs(a) > 0.5 * width:
        return 0.0
    if profile == 1:
        return depth
    return depth * math.cos(math.pi * a / width)


@njit(cache=True, error_model="numpy")
def _kin_time(t, t0, h, tau):
    """Kinematic time τ(t): linear interpolation of ``tau`` on knots t0 + k h."""
    u = (t - t0) / h
    k = int(math.floor(u))
    if k < 0:
        k = 0
    elif k > tau.shape[0] - 2:
        k = tau.shape[0] - 2
    f = u - k
    return tau[k] + f * (tau[k + 1] - tau[k])


@njit(cache=True, error_model="numpy")
def _ball_state(t, p, cr, sr, clearance, ratio_c, ratio_b, kt0, h, tau, cj, sj, gap):
    """Fill the ball directions (cos θ_j, sin θ_j) and gaps C_r + β_j at time t (kinematics only).

    A race dent is met by at most one ball at a time (its width is below the ball spacing 2π/Z):
    the ball nearest the dent centre, index j* = round((φ_dent − θ_0(t)) Z / 2π) mod Z.
    """
    omega_i = p[P_OMEGA_I]
    code = int(p[P_CODE])
    n_balls = cr.shape[0]
    ktime = _kin_time(t, kt0, h, tau)
    cage = p[P_THETA0] + ratio_c * omega_i * ktime
    c0 = math.cos(cage)
    s0 = math.sin(cage)
    for j in range(n_balls):
        cj[j] = c0 * cr[j] - s0 * sr[j]
        sj[j] = s0 * cr[j] + c0 * sr[j]
        gap[j] = clearance
    if code == 0:
        return
    width = p[P_WIDTH]
    depth = p[P_DEPTH]
    profile = int(p[P_PROFILE])
    if code == 3:
        zeta = p[P_PHI0] + ratio_b * omega_i * ktime
        if int(p[P_BALLMODE]) == 1:
            zeta += cage
        gap[0] += _dent(_wrap(zeta), width, depth, profile) + _dent(_wrap(zeta + math.pi), width, depth, profile)
        return
    dent = p[P_PHI0] if code == 1 else p[P_PHI0] + omega_i * t
    pitch = TWO_PI / n_balls
    rel = dent - cage
    k = math.floor(rel / pitch + 0.5)
    a = rel - k * pitch  # angle from the nearest ball to the dent centre, in [-pitch/2, pitch/2)
    j = int(k) % n_balls
    gap[j] += _dent(a, width, depth, profile)


@njit(cache=True, error_model="numpy")
def _forces(x, y, cj, sj, gap, stiffness):
    """Total ball force (F_X, F_Y) on the shaft at (x, y): Σ K max(x cos θ_j + y sin θ_j − gap_j, 0)^1.5."""
    fx = 0.0
    fy = 0.0
    for j in range(cj.shape[0]):
        d = max(x * cj[j] + y * sj[j] - gap[j], 0.0)
        f = stiffness * d * math.sqrt(d)
        fx += f * cj[j]
        fy += f * sj[j]
    return fx, fy


@njit(cache=True, error_model="numpy")
def _integrate_one(p, state0, tau, kt0, h, t0, dt, n_steps, n_balls, clearance, stiffness, mass, damping,
                   ratio_c, ratio_b, out):
    cr = np.empty(n_balls)
    sr = np.empty(n_balls)
    for j in range(n_balls):
        cr[j] = math.cos(TWO_PI * j / n_balls)
        sr[j] = math.sin(TWO_PI * j / n_balls)
    # ball directions and gaps at t (index 0), t + dt/2 (1) and t + dt (2)
    cb = np.empty((3, n_balls))
    sb = np.empty((3, n_balls))
    gb = np.empty((3, n_balls))
    lx = p[P_LX]
    ly = p[P_LY]
    inv_m = 1.0 / mass
    x, y, vx, vy = state0[0], state0[1], state0[2], state0[3]
    half = 0.5 * dt
    sixth = dt / 6.0
    _ball_state(t0, p, cr, sr, clearance, ratio_c, ratio_b, kt0, h, tau, cb[0], sb[0], gb[0])
    for n in range(n_steps):
        t = t0 + n * dt
        _ball_state(t + half, p, cr, sr, clearance, ratio_c, ratio_b, kt0, h, tau, cb[1], sb[1], gb[1])
        _ball_state(t + dt, p, cr, sr, clearance, ratio_c, ratio_b, kt0, h, tau, cb[2], sb[2], gb[2])
        fx, fy = _forces(x, y, cb[0], sb[0], gb[0], stiffness)
        ax1 = (lx - damping * vx - fx) * inv_m
        ay1 = (ly - damping * vy - fy) * inv_m
        out[0, n] = ax1
        out[1, n] = ay1
        vx2 = vx + half * ax1
        vy2 = vy + half * ay1
        fx, fy = _forces(x + half * vx, y + half * vy, cb[1], sb[1], gb[1], stiffness)
        ax2 = (lx - damping * vx2 - fx) * inv_m
        ay2 = (ly - damping * vy2 - fy) * inv_m
        vx3 = vx + half * ax2
        vy3 = vy + half * ay2
        fx, fy = _forces(x + half * vx2, y + half * vy2, cb[1], sb[1], gb[1], stiffness)
        ax3 = (lx - damping * vx3 - fx) * inv_m
        ay3 = (ly - damping * vy3 - fy) * inv_m
        vx4 = vx + dt * ax3
        vy4 = vy + dt * ay3
        fx, fy = _forces(x + dt * vx3, y + dt * vy3, cb[2], sb[2], gb[2], stiffness)
        ax4 = (lx - damping * vx4 - fx) * inv_m
        ay4 = (ly - damping * vy4 - fy) * inv_m
        x += sixth * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)
        y += sixth * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4)
        vx += sixth * (ax1 + 2.0 * ax2 + 2.0 * ax3 + ax4)
        vy += sixth * (ay1 + 2.0 * ay2 + 2.0 * ay3 + ay4)
        for j in range(n_balls):
            cb[0, j] = cb[2, j]
            sb[0, j] = sb[2, j]
            gb[0, j] = gb[2, j]


@njit(cache=True, parallel=True, error_model="numpy")
def integrate_batch(par, state0, tau, knot_t0, knot_h, t0, dt, n_steps, n_balls, clearance, stiffness, mass,
                    damping, ratio_c, ratio_b, out):
    """Integrate every signal of a batch with fixed-step RK4 (in parallel over signals).

    Parameters
    ----------
    par : (N, N_PAR) float64
        Per-signal parameters (columns ``P_*``).
    state0 : (N, 4) float64
        Initial (x, y, vx, vy) in m and m/s.
    tau : (N, K) float64
        Kinematic time at the knots ``knot_t0[i] + k knot_h[i]`` (s).
    knot_t0, knot_h : (N,) float64
        First knot and knot spacing per signal (s).
    t0, dt : float
        Start time and step (s).
    n_steps : int
        Number of RK4 steps.
    n_balls, clearance, stiffness, mass, damping : scalars
        Z, C_r (m), K (N/m^1.5), M (kg), c (N s/m).
    ratio_c, ratio_b : float
        ω_c / ω_i and ω_b / ω_i.
    out : (N, 2, n_steps) float64
        Filled with the accelerations (m/s²) at t0 + n dt.
    """
    for i in prange(par.shape[0]):
        _integrate_one(par[i], state0[i], tau[i], knot_t0[i], knot_h[i], t0, dt, n_steps, n_balls, clearance, stiffness,
                       mass, damping, ratio_c, ratio_b, out[i])


@njit(cache=True, error_model="numpy")
def _fir_decimate(full, taps, q, first, out):
    """out[a, k] = Σ_m taps[m] full[a, (first + k) q + m − L], L = (len(taps) − 1) / 2 (zero outside)."""
    n_taps = taps.shape[0]
    half = (n_taps - 1) // 2
    n_full = full.shape[1]
    for a in range(full.shape[0]):
        row = full[a]
        for k in range(out.shape[1]):
            start = (first + k) * q - half
            acc = 0.0
            if start >= 0 and start + n_taps <= n_full:
                for m in range(n_taps):
                    acc += taps[m] * row[start + m]
            else:
                for m in range(n_taps):
                    idx = start + m
                    if 0 <= idx < n_full:
                        acc += taps[m] * row[idx]
            out[a, k] = acc


@njit(cache=True, parallel=True, error_model="numpy")
def simulate_batch_decimated(par, state0, tau, knot_t0, knot_h, t0, dt, n_steps, n_balls, clearance, stiffness,
                             mass, damping, ratio_c, ratio_b, taps, q, first, out):
    """Integrate each signal (as :func:`integrate_batch`) and low-pass/decimate it by ``q`` into ``out``.

    The full-rate accelerations live in one (2, n_steps) buffer per signal inside the parallel loop;
    ``out[i, :, k]`` is the FIR-filtered (``taps``, centred) full-rate signal at step (first + k) q,
    which is what :func:`scipy.signal.resample_poly` (1, q) computes with the same taps.

    Parameters
    ----------
    taps : (2 L + 1,) float64
        Symmetric low-pass FIR, cut-off at the output Nyquist frequency.
    q : int
        Decimation factor (integration steps per output sample).
    first : int
        Index of the first output sample kept (the settling samples are skipped).
    out : (N, 2, T) float32
        Filled with the decimated accelerations (m/s²).
    """
    for i in prange(par.shape[0]):
        full = np.empty((2, n_steps))
        _integrate_one(par[i], state0[i], tau[i], knot_t0[i], knot_h[i], t0, dt, n_steps, n_balls, clearance, stiffness,
                       mass, damping, ratio_c, ratio_b, full)
        res = np.empty((2, out.shape[2]))
        _fir_decimate(full, taps, q, first, res)
        for a in range(2):
            for k in range(out.shape[2]):
                out[i, a, k] = res[a, k]
