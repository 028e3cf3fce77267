"""A scalable maintenance POMDP: k wear levels plus failure, {continue, inspect, replace}, an 8-symbol sensor.

The discounted, cost-minimising model that the solver benchmarks use to grow the maintenance problem
(:func:`maintenance_chain`; ``write_pomdp(maintenance_chain(32), "chain33.pomdp")`` gives the ``.pomdp``
file). States ``w0 .. w{k-1}`` (wear levels, ``w0`` new) and ``failed``.

* **Wear** (continue, inspect): per step the level rises by ``d ~ Poisson(k / life)`` (truncated at the
  last level, the rest of the mass fails), so the mean time from new to the last level is about
  ``life`` steps whatever k; at level i the item also fails with hazard ``hazard * (i / (k - 1))**3``.
  ``failed`` is absorbing until a replacement. ``replace`` puts a new item in (``w0``).
* **Sensor** (the observation after the move): ``failed`` shows symbol 7 surely; a working item at level
  i shows symbol ``j in 0..6`` with probability proportional to ``exp(-(j - 6 i / (k - 1))**2 / (2 sigma**2))``,
  ``sigma = noise`` under continue and replace, ``noise / 4`` under inspect (a closer look).
* **Costs** per step: ``downtime`` while failed (continue, inspect), ``inspect`` for an inspection,
  ``preventive`` for replacing a working item and ``corrective`` for replacing a failed one.
"""

from __future__ import annotations

import math

import numpy as np

from cbm_common import InputError
from cbm_pomdp.finite.model import FinitePOMDP

__all__ = ["maintenance_chain"]

N_SYMBOLS = 8


def maintenance_chain(n_wear: int, discount: float = 0.95, life: float = 30.0, hazard: float = 0.1,
                      noise: float = 1.0, downtime: float = 50.0, inspect: float = 2.0, preventive: float = 20.0,
                      corrective: float = 100.0) -> FinitePOMDP:
    """The model with ``n_wear`` wear levels plus failure (``n_wear + 1`` states), in the cost sense.

    Parameters
    ----------
    n_wear : number of wear levels k >= 2.
    discount : in (0, 1).
    life : mean steps from new to the last wear level (> 0).
    hazard : failure hazard at the last level, in [0, 1).
    noise : sensor spread in symbols under continue (> 0); inspection divides it by 4.
    downtime, inspect, preventive, corrective : costs >= 0 (see the module docstring).

    Returns
    -------
    FinitePOMDP
        ``T (3, k+1, k+1)``, ``Z (3, k+1, 8)``, ``R (3, k+1)`` (costs), start belief ``w0``.
    """
    if not isinstance(n_wear, (int, np.integer)) or n_wear < 2:
        raise InputError("n_wear", n_wear, "must be an integer >= 2")
    for name, v, ok in (("discount", discount, 0 < discount < 1), ("life", life, life > 0),
                        ("hazard", hazard, 0 <= hazard < 1), ("noise", noise, noise > 0)):
        if not ok:
            raise InputError(name, v, "out of range (discount in (0, 1), life > 0, hazard in [0, 1), noise > 0)")
    for name, v in (("downtime", downtime), ("inspect", inspect), ("preventive", preventive),
                    ("corrective", corrective)):
        if not v >= 0:
            raise InputError(name, v, "costs must be >= 0")
    k = int(n_wear)
    S = k + 1
    lam = k / life
    d = np.arange(k)
    pois = np.exp(-lam + d * math.log(lam) - np.array([math.lgamma(x + 1.0) for x in d])) if lam > 0 else (d == 0) * 1.0
    W = np.zeros((S, S))
    for i in range(k):
        h = hazard * (i / (k - 1)) ** 3
        steps = pois[:k - i]                                    # land on i .. k-1
        W[i, i:k] = (1.0 - h) * steps
        W[i, k] = 1.0 - W[i, i:k].sum()                          # beyond the last level, or the hazard
    W[k, k] = 1.0
    renew = np.zeros((S, S))
    renew[:, 0] = 1.0
    T = np.stack([W, W, renew])
    sym = np.arange(N_SYMBOLS - 1)

    def sensor(sigma: float) -> np.ndarray:
        Z = np.zeros((S, N_SYMBOLS))
        centre = 6.0 * np.arange(k) / (k - 1)
        w = np.exp(-((sym[None, :] - centre[:, None]) ** 2) / (2.0 * sigma ** 2))
        Z[:k, :N_SYMBOLS - 1] = w / w.sum(axis=1, keepdims=True)
        Z[k, N_SYMBOLS - 1] = 1.0
        return Z

    Z = np.stack([sensor(noise), sensor(noise / 4.0), sensor(noise)])
    R = np.zeros((3, S))
    R[0, k] = downtime
    R[1, :] = inspect
    R[1, k] += downtime
    R[2, :k] = preventive
    R[2, k] = corrective
    start = np.zeros(S)
    start[0] = 1.0
    return FinitePOMDP(T, Z, R, discount, start, states=[f"w{i}" for i in range(k)] + ["failed"],
                       actions=["continue", "inspect", "replace"],
                       observations=[f"s{j}" for j in range(N_SYMBOLS)], values="cost")
