"""Static equilibrium and linearised stiffness of the healthy bearing (start state, step check).

With the balls frozen at θ_j = θ_0 + 2πj/Z, the shaft displacement (x, y) that carries the load
solves Σ_j K max(x cos θ_j + y sin θ_j − C_r, 0)^1.5 (cos θ_j, sin θ_j) = (L_X, L_Y). It is the
minimum of the convex potential U = Σ_j (K/2.5) max(δ_j, 0)^2.5 − L·(x, y), found with
:func:`scipy.optimize.minimize` (``trust-exact``, analytic gradient and Hessian) from the single-ball
estimate L/|L| (C_r + (|L|/K)^(2/3)) and polished by Newton steps; converged when |F − L| < 1e-8 |L|.
The Jacobian at the solution is the linearised bearing stiffness
k = Σ 1.5 K δ_j^0.5 (cos θ_j, sin θ_j)ᵀ(cos θ_j, sin θ_j); the eigenvalues of the linear
2-DOF system with M and c give the natural frequency that bounds the RK4 step.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from cbm_common import InputError
from simulator.geometry import BearingGeometry

__all__ = ["RK4_STEP_LIMIT", "check_step", "healthy_forces", "linear_stiffness", "static_equilibrium"]

#: Largest |λ| dt accepted for the linearised system. RK4 is stable up to 2.83 on the imaginary
#: axis; the margin covers the stiffening of Hertzian contacts under dynamic loads.
RK4_STEP_LIMIT = 2.0


def _angles(geometry: BearingGeometry, theta0: float) -> np.ndarray:
    return theta0 + 2.0 * np.pi * np.arange(geometry.n_balls) / geometry.n_balls


def healthy_forces(geometry: BearingGeometry, x: float, y: float, theta0: float) -> np.ndarray:
    """Ball force sum (F_X, F_Y) in N at displacement (x, y) m with ball 0 at ``theta0`` rad."""
    th = _angles(geometry, theta0)
    c, s = np.cos(th), np.sin(th)
    delta = np.maximum(x * c + y * s - geometry.clearance_m, 0.0)
    f = geometry.stiffness_n_m15 * delta**1.5
    return np.array([np.sum(f * c), np.sum(f * s)])


def linear_stiffness(geometry: BearingGeometry, x: float, y: float, theta0: float) -> np.ndarray:
    """Tangent stiffness d(F_X, F_Y)/d(x, y), shape (2, 2), in N/m."""
    th = _angles(geometry, theta0)
    c, s = np.cos(th), np.sin(th)
    delta = np.maximum(x * c + y * s - geometry.clearance_m, 0.0)
    k = 1.5 * geometry.stiffness_n_m15 * np.sqrt(delta)
    return np.array([[np.sum(k * c * c), np.sum(k * c * s)], [np.sum(k * c * s), np.sum(k * s * s)]])


def static_equilibrium(geometry: BearingGeometry, load_x: float, load_y: float, theta0: float = 0.0) -> np.ndarray:
    """Displacement (x, y) in m at which the healthy bearing carries (L_X, L_Y) N, balls frozen.

    A zero load has no unique equilibrium inside the clearance; the centre (0, 0) is returned.
    """
    load = np.array([load_x, load_y], dtype=float)
    mag = float(np.hypot(*load))
    if mag == 0.0:
        return np.zeros(2)
    scale = geometry.clearance_m + (mag / geometry.stiffness_n_m15) ** (2.0 / 3.0)
    guess = load / mag * scale
    th = _angles(geometry, theta0)
    c, s = np.cos(th), np.sin(th)
    kk, cr = geometry.stiffness_n_m15, geometry.clearance_m
    # Convex potential in micrometres, scaled by |L| * 1 µm:
    # U(u) = Σ K/2.5 max(δ_j, 0)^2.5 − L·u, δ_j = u·n_j − C_r; ∇U = F − L, ∇²U = tangent stiffness.
    def delta(u: np.ndarray) -> np.ndarray:
        return np.maximum(u[0] * 1e-6 * c + u[1] * 1e-6 * s - cr, 0.0)

    def fun(u: np.ndarray) -> float:
        return float(kk / 2.5 * np.sum(delta(u) ** 2.5) - load @ u * 1e-6) / (mag * 1e-6)

    def grad(u: np.ndarray) -> np.ndarray:
        return (healthy_forces(geometry, u[0] * 1e-6, u[1] * 1e-6, theta0) - load) / mag

    def hess(u: np.ndarray) -> np.ndarray:
        return linear_stiffness(geometry, u[0] * 1e-6, u[1] * 1e-6, theta0) * 1e-6 / mag

    sol = minimize(fun, guess * 1e6, jac=grad, hess=hess, method="trust-exact", options={"gtol": 1e-10})
    u = sol.x
    for _ in range(8):  # Newton polish on ∇U = 0 (the potential's value has lost precision here)
        g = grad(u)
        if np.max(np.abs(g)) < 1e-12:
            break
        try:
            u = u - np.linalg.solve(hess(u), g)
        except np.linalg.LinAlgError:
            break
    if not np.all(np.isfinite(u)) or np.max(np.abs(grad(u))) > 1e-8:
        raise InputError("load", (load_x, load_y), "no static equilibrium found for this bearing and load")
    return u * 1e-6


def check_step(
    geometry: BearingGeometry, mass_kg: float, damping_n_s_m: float, x: float, y: float, theta0: float, dt_s: float
) -> float:
    """Return the largest |λ| of the linearised system (1/s); raise if |λ| dt exceeds :data:`RK4_STEP_LIMIT`."""
    k = linear_stiffness(geometry, x, y, theta0)
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    a[2:, :2] = -k / mass_kg
    a[2, 2] = a[3, 3] = -damping_n_s_m / mass_kg
    lam = float(np.max(np.abs(np.linalg.eigvals(a))))
    if lam * dt_s > RK4_STEP_LIMIT:
        raise InputError(
            "operation.dt_s",
            dt_s,
            f"step too large for stability: the linearised natural frequency is {lam / (2 * math.pi):.4g} Hz, "
            f"the RK4 step must be below {RK4_STEP_LIMIT / lam:.3g} s (raise fs_hz or lower dt_s)",
        )
    return lam
