"""Reference implementation of the same model for :func:`scipy.integrate.solve_ivp`.

A plain NumPy right-hand side, written independently of the compiled kernel (angles wrapped
explicitly for every ball instead of the kernel's nearest-ball lookup and rotation recurrences),
used to check the kernel against an adaptive integrator (tests) and as the speed baseline
(``benchmarks/bench_simulator.py``). It reads the kernel's inputs from :func:`simulator.signal.prepare`
so that both integrate exactly the same initial-value problem, and returns the same output (the
accelerations on the integration grid, then decimated).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from simulator import _kernels as K
from simulator.config import Operation
from simulator.geometry import BearingGeometry
from simulator.signal import Prepared, decimate

__all__ = ["integrate_reference", "reference_rhs"]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _dent(a: np.ndarray, width: float, depth: float, profile: int) -> np.ndarray:
    inside = np.abs(a) <= 0.5 * width
    shape = np.ones_like(a) if profile == 1 else np.cos(np.pi * a / max(width, 1e-300))
    return np.where(inside, depth * shape, 0.0)


def reference_rhs(t: float, state: np.ndarray, p: np.ndarray, knots: np.ndarray, tau: np.ndarray,
                  geometry: BearingGeometry, operation: Operation) -> np.ndarray:
    """d(x, y, vx, vy)/dt of eq. (9) for one signal (``p``: a row of ``Prepared.par``)."""
    x, y, vx, vy = state
    z = geometry.n_balls
    r = geometry.ratio
    omega_i = p[K.P_OMEGA_I]
    ktime = np.interp(t, knots, tau)
    theta = p[K.P_THETA0] + 0.5 * (1.0 - r) * omega_i * ktime + 2.0 * np.pi * np.arange(z) / z
    code, width, depth, profile = int(p[K.P_CODE]), p[K.P_WIDTH], p[K.P_DEPTH], int(p[K.P_PROFILE])
    beta = np.zeros(z)
    if code == 1:
        beta = _dent(_wrap(theta - p[K.P_PHI0]), width, depth, profile)
    elif code == 2:
        beta = _dent(_wrap(theta - p[K.P_PHI0] - omega_i * t), width, depth, profile)
    elif code == 3:
        spin = geometry.pitch_diameter_m / (2.0 * geometry.ball_diameter_m) * (1.0 - r * r) * omega_i
        zeta = p[K.P_PHI0] + spin * ktime + (theta[0] if int(p[K.P_BALLMODE]) == 1 else 0.0)
        beta[0] = (_dent(np.array([_wrap(zeta)]), width, depth, profile)[0]
                   + _dent(np.array([_wrap(zeta + np.pi)]), width, depth, profile)[0])
    c, s = np.cos(theta), np.sin(theta)
    delta = np.maximum(x * c + y * s - geometry.clearance_m - beta, 0.0)
    f = geometry.stiffness_n_m15 * delta**1.5
    m, damp = operation.mass_kg, operation.damping_n_s_m
    return np.array([vx, vy, (p[K.P_LX] - damp * vx - f @ c) / m, (p[K.P_LY] - damp * vy - f @ s) / m])


def integrate_reference(prep: Prepared, i: int, geometry: BearingGeometry, operation: Operation,
                        method: str = "RK45", rtol: float = 1e-6) -> np.ndarray:
    """Signal ``i`` of ``prep`` integrated by ``solve_ivp``; returns the decimated (2, T) accelerations.

    ``atol`` is ``rtol`` times the state scales (C_r for the displacements, C_r times 2π·1 kHz for
    the velocities), since SciPy's default ``atol = 1e-6`` would exceed the micrometre displacements.
    """
    p = prep.par[i]
    knots = prep.knot_t0[i] + prep.knot_h[i] * np.arange(prep.tau.shape[1])
    tau = prep.tau[i]
    grid = prep.t0 + prep.dt * np.arange(prep.n_steps)
    scale = geometry.clearance_m if geometry.clearance_m > 0 else 1e-5
    atol = rtol * np.array([scale, scale, scale * 6e3, scale * 6e3])
    sol = solve_ivp(reference_rhs, (grid[0], grid[-1]), prep.state0[i], method=method, t_eval=grid, rtol=rtol,
                    atol=atol, args=(p, knots, tau, geometry, operation))
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    acc = np.empty((2, grid.size))
    for k in range(grid.size):
        acc[:, k] = reference_rhs(grid[k], sol.y[:, k], p, knots, tau, geometry, operation)[2:]
    n_out = operation.n_samples
    return decimate(acc, operation.steps_per_sample)[:, prep.n_settle: prep.n_settle + n_out]
