"""Plans as long as the cycles: Gauss-Seidel plan backups with self-loops, for the average cost's upper bound.

The plans of :class:`~cbm_pomdp.solvers.renewal_bounds.CBMBounds` are trees, backed up all at once: each
round of backups adds one step, so a plan as long as an optimal cycle needs as many rounds as the cycle
has steps. On problems with slow wear and long cycles (a daily step and 150-step cycles, where a clean
label keeps the belief almost where it was) the renewal solver's plans are still far too short after a
minute: on the conveyor of ``benchmarks/problems`` its policy's rate is 2.5 times the grid's lower bound,
while the grid controller's simulated rate is within 0.5 % of it.

What :func:`plan_sweeps` does
-----------------------------
The same plans (vectors of expected cost ``C`` and steps ``L`` to the next renewal from each alive state;
``C - g L`` at a rate ``g``), backed up at a fixed set of beliefs in two ways that make them long:

* **Gauss-Seidel order, most worn first** (ascending expected steps to failure ``b . (I - Q)^{-1} 1``), in
  small blocks, each block's new plans joining the store at once: a continue step mostly leads to more
  worn beliefs, whose plans this sweep has already lengthened, so one sweep builds plans along the whole
  wear path.
* **Self-loops**: a continue plan may, on some symbols ``S``, go back to itself (a node of a finite-state
  controller, Hansen 1998). With ``M[o, s, t] = P(s -> t) Z(o | t)``, ``step = fail c_c + Q op`` and the
  best stored successors ``k(o)`` on the other symbols, its vectors solve::

      (I - sum_{o in S} M[o]) C = step + sum_{o not in S} M[o] C_{k(o)},    likewise L with 1 for step

  (nonsingular: every plan renews with probability 1). ``S`` holds the symbols on which the plan itself is
  better than the best stored successor at ``b M[o]``, refined twice. A clean label that keeps the belief
  in place is then waited out exactly instead of one step per sweep.

Every plan stays realizable with exact vectors, so the renewal plan's (continue from ``e_new``) ``ECC / ECL``
is an achievable rate: an **upper bound on g***. Backups work at a rate ``g`` close to ``g*`` (``auto``
passes the grid's lower bound), where the plan minimising ``C - g L`` at ``e_new`` is close to optimal.

**Points**: the decision beliefs of simulated cycles of a given policy (:func:`collect_beliefs`; ``auto``
passes the grid controller of :mod:`cbm_pomdp.solvers.grid_vi`), thinned to a budget.

Why our own code: no library backs up plans of a POMDP with renewals (the rest of the solver's plans are
written here for the same reason, :mod:`cbm_pomdp.solvers.renewal_bounds`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cbm_pomdp.model import Action
from cbm_pomdp.observe.belief import MaintenancePOMDP
from cbm_pomdp.solvers.renewal_bounds import remaining_steps

__all__ = ["PlanResult", "collect_beliefs", "plan_sweeps", "plan_upper"]

#: Sweeps per exploration round of :func:`plan_upper` (after the first, which sweeps until it settles).
ROUND_SWEEPS = 3


@dataclass
class PlanResult:
    """The renewal plan's objective (its cost rate, or discounted the expected discounted cost of following it
    after every renewal: an upper bound on the optimum), its ``C`` and ``X`` (cycle length, or discount factor
    at the renewal) from a new component (``ecc``, ``ecl``), and the plans (``cost``, ``length`` = ``X``
    ``(K, m)``, ``action`` ``(K,)``); ``history`` one ``(seconds, value)`` row per sweep."""

    value: float
    ecc: float
    ecl: float
    cost: np.ndarray
    length: np.ndarray
    action: np.ndarray
    sweeps: int
    history: list = field(default_factory=list)


def collect_beliefs(pomdp: MaintenancePOMDP, act: Callable[[np.ndarray], np.ndarray], *, n_chains: int = 256,
                    max_steps: int = 4000, max_points: int = 2000, seed: int = 0,
                    deadline: float = math.inf) -> np.ndarray:
    """``(n, m)`` decision beliefs of simulated cycles from a new component under the policy ``act``
    (``(n, m)`` beliefs -> ``(n,)`` actions 0..3 as :class:`~cbm_pomdp.model.Action`), ``e_new`` first,
    thinned to at most ``max_points`` (one belief per cell of a grid whose step grows by 1.6 until they fit).

    Each of ``n_chains`` chains runs until its first renewal (or ``max_steps``); a clean inspection's
    belief joins the set too (the controller's IN nodes continue from it)."""
    rng = np.random.default_rng(seed)
    pr, m = pomdp.problem, pomdp.m
    P = pr.transition
    cumP = np.cumsum(P[:m], axis=1)
    cumZ = np.cumsum(pomdp.Z, axis=1)
    det = pomdp.detection
    B = np.tile(pomdp.b0, (n_chains, 1))
    s = np.zeros(n_chains, dtype=np.int64)
    live = np.ones(n_chains, dtype=bool)
    seen = [pomdp.b0[None, :]]
    for t in range(max_steps):
        idx = np.flatnonzero(live)
        if idx.size == 0 or time.perf_counter() > deadline:
            break
        b = B[idx]
        a = np.asarray(act(b), dtype=np.int64) if t > 0 else np.zeros(idx.size, dtype=np.int64)
        rep = (a == int(Action.PM)) | (a == int(Action.IN_PM))
        insp = a == int(Action.IN)
        found = insp & (rng.random(idx.size) < det[s[idx]])
        clean = insp & ~found
        if clean.any():
            b = b.copy()
            b[clean] = pomdp.inspect(b[clean])[1]
            seen.append(b[clean])
        live[idx[rep | found]] = False
        go = ~(rep | found)
        idx, b = idx[go], b[go]
        u = rng.random(idx.size)
        s2 = (u[:, None] > cumP[s[idx]]).sum(axis=1)
        alive = s2 < m
        live[idx[~alive]] = False
        idx, b, s2 = idx[alive], b[alive], s2[alive]
        o = np.minimum((rng.random(idx.size)[:, None] > cumZ[s2]).sum(axis=1), pomdp.n_obs - 1)
        nb = (b @ pomdp.Pa[:, :m]) * pomdp.Z[:, o].T
        nb /= nb.sum(axis=1, keepdims=True)
        B[idx], s[idx] = nb, s2
        seen.append(nb)
    pts = np.concatenate(seen)
    step = 1e-3
    while True:
        _, keep = np.unique(np.round(pts[1:] / step).astype(np.int64), axis=0, return_index=True)
        if keep.size + 1 <= max_points:
            break
        step *= 1.6
    return np.concatenate([pomdp.b0[None, :], pts[1:][np.sort(keep)]])


class _Plans:
    """The plan store and the model's matrices (module docstring); ``gamma`` ``None`` for the average cost."""

    def __init__(self, pomdp: MaintenancePOMDP, frozen: tuple | None, gamma: float | None = None) -> None:
        pr = pomdp.problem
        m = pomdp.m
        self.pomdp, self.m, self.gamma = pomdp, m, gamma
        self.M = np.asarray(pomdp.M)                                   # (O, m, m)
        self.O = self.M.shape[0]
        Q = pomdp.Pa[:, :m]
        step = pomdp.p_fail * pr.c_c + Q @ pr.operating
        cp = np.asarray(pr.c_p, dtype=float)
        self.det = np.asarray(pomdp.detection, dtype=float)
        found = pr.c_i + self.det * cp
        if gamma is None:   # cost and steps to the renewal
            self.d = 1.0
            self.none_c, self.none_x = step, np.ones(m)
            self.pm_c, self.pm_x = cp, np.zeros(m)
            self.in_c, self.in_x = found, np.zeros(m)
        else:               # discounted cost to the renewal and the discount factor there
            self.d = float(gamma)
            self.none_c, self.none_x = step, gamma * pomdp.p_fail
            self.pm_c, self.pm_x = cp / gamma, np.ones(m)
            self.in_c, self.in_x = found / gamma, self.det.copy()
        self.cost = self.pm_c[None, :].copy()
        self.length = self.pm_x[None, :].copy()
        self.action = np.array([int(Action.PM)])
        if frozen is not None:
            fc, fl, fa = (np.asarray(x) for x in frozen)
            self.add(fc.astype(float), fl.astype(float), fa.astype(np.int64))

    def add(self, cost: np.ndarray, length: np.ndarray, action: np.ndarray) -> None:
        self.cost = np.concatenate([self.cost, cost])
        self.length = np.concatenate([self.length, length])
        self.action = np.concatenate([self.action, action])

    def values(self, B: np.ndarray, w: float) -> np.ndarray:
        """``(n,)`` the best stored plan's value ``(C + w X) . b`` at each belief."""
        return (B @ (self.cost + w * self.length).T).min(axis=1)

    def backup(self, B: np.ndarray, w: float, loops: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Backed-up plans at beliefs ``B (n, m)``: ``(cost, X, action, value)``; a continue plan may loop back
        to itself on some symbols (module docstring)."""
        n, m, d = len(B), self.m, self.d
        A = self.cost + w * self.length
        BM = np.einsum("ns,ost->not", B, self.M)                            # (n, O, m)
        V = BM @ A.T                                                        # (n, O, K)
        k = V.argmin(axis=2)
        best = np.take_along_axis(V, k[:, :, None], axis=2)[:, :, 0]        # (n, O)
        Mk_c = d * np.einsum("ost,not->nos", self.M, self.cost[k])          # (n, O, m): d M[o] C_k(o)
        Mk_l = d * np.einsum("ost,not->nos", self.M, self.length[k])
        cn = self.none_c + Mk_c.sum(axis=1)
        ln = self.none_x + Mk_l.sum(axis=1)
        vn = np.einsum("ns,ns->n", B, cn + w * ln)
        eye = np.eye(m)
        for _ in range(loops):
            # loop back to this plan on the symbols where it beats the best stored successor
            self_v = np.einsum("nos,ns->no", BM, cn + w * ln)
            S = self_v < best - 1e-12 * np.abs(best)
            if not S.any():
                break
            Ms = d * np.einsum("no,ost->nst", S.astype(float), self.M)
            keep = ~S
            rc = self.none_c + np.einsum("no,nos->ns", keep, Mk_c)
            rl = self.none_x + np.einsum("no,nos->ns", keep, Mk_l)
            try:
                x = np.linalg.solve(eye[None] - Ms, np.stack([rc, rl], axis=2))
            except np.linalg.LinAlgError:
                break
            c2, l2 = x[..., 0], x[..., 1]
            ok = np.all(np.isfinite(x), axis=(1, 2)) & np.all(l2 >= 0, axis=1) & np.all(c2 >= 0, axis=1)
            v2 = np.where(ok, np.einsum("ns,ns->n", B, c2 + w * l2), np.inf)
            better = v2 < vn
            if not better.any():
                break
            cn[better], ln[better], vn[better] = c2[better], l2[better], v2[better]
        # inspection: a clean report goes on with the best stored continue plan at the clean belief
        cont = np.flatnonzero(self.action == int(Action.NONE))
        keepd = 1.0 - self.det
        if cont.size:
            _, clean = self.pomdp.inspect(B)
            W = clean @ A[cont].T
            j = cont[W.argmin(axis=1)]
            ci = self.in_c + keepd * self.cost[j]
            li = self.in_x + keepd * self.length[j]
            vi = np.einsum("ns,ns->n", B, ci + w * li)
        else:
            ci = li = np.zeros((n, m))
            vi = np.full(n, np.inf)
        vp = B @ (self.pm_c + w * self.pm_x)
        a = np.stack([vn, vp, vi], axis=1).argmin(axis=1)
        cost = np.where((a == 0)[:, None], cn, np.where((a == 1)[:, None], self.pm_c[None, :], ci))
        length = np.where((a == 0)[:, None], ln, np.where((a == 1)[:, None], self.pm_x[None, :], li))
        acts = np.array([int(Action.NONE), int(Action.PM), int(Action.IN)])[a]
        self._none = (cn, ln, vn)
        return cost, length, acts, np.stack([vn, vp, vi], axis=1)[np.arange(n), a]

    def prune(self, B: np.ndarray, w: float) -> None:
        """Keep the plans best at some point, and PM."""
        k = (B @ (self.cost + w * self.length).T).argmin(axis=1)
        keep = np.union1d(k, np.flatnonzero(self.action == int(Action.PM))[:1])
        self.cost, self.length, self.action = self.cost[keep], self.length[keep], self.action[keep]

    def renewal_value(self, c: np.ndarray, x: np.ndarray) -> float:
        """The objective of the renewal plan ``(c, x)`` (continue from ``e_new``): its cost rate ``C / L``, or,
        discounted, the expected discounted cost ``C / (1 - X)`` of following it after every renewal."""
        if self.gamma is None:
            return float(c[0] / x[0]) if x[0] > 0 else math.inf
        return float(c[0] / (1.0 - x[0])) if x[0] < 1.0 else math.inf


def plan_sweeps(pomdp: MaintenancePOMDP, points: np.ndarray, g: float, deadline: float, *,
                frozen: tuple | None = None, target: float | None = None, rel_gap: float = 1e-3,
                block: int = 16, max_sweeps: int = 10_000) -> PlanResult:
    """Gauss-Seidel sweeps of plan backups over ``points`` (``points[0] = e_new``), most worn first, at ``g``:
    the trial rate for the average cost, the trial renewal value ``V`` when ``pomdp.problem.discount`` is set
    (a lower bound close to the optimum, e.g. the grid's; module docstring).

    ``frozen`` ``(cost (K, m), length or discount factor (K, m), action (K,))``: plans to start from (default:
    PM alone). Stops at ``deadline``, when a sweep no longer lowers the renewal plan's objective by
    ``rel_gap / 100`` of it, or once it is within ``rel_gap`` of ``target`` (a lower bound)."""
    t0 = time.perf_counter()
    gamma = pomdp.problem.discount
    plans = _Plans(pomdp, frozen, gamma)
    w = -g if gamma is None else g                                          # plans compared by C + w X
    B = np.ascontiguousarray(points, dtype=float)
    order = np.argsort(B[1:] @ remaining_steps(pomdp), kind="stable") + 1
    e0 = B[:1]
    plans.backup(e0, w)                                                     # the renewal plan: continue
    h_c, h_l = plans._none[0][0].copy(), plans._none[1][0].copy()
    value, hist, sweeps = math.inf, [], 0
    while sweeps < max_sweeps and time.perf_counter() < deadline:
        sweeps += 1
        for lo in range(0, len(order), block):
            if lo % (64 * block) == 0 and lo and time.perf_counter() > deadline:
                break
            idx = order[lo:lo + block]
            c, ln, a, v = plans.backup(B[idx], w)
            better = v < plans.values(B[idx], w) - 1e-12 * np.abs(v)
            if better.any():
                plans.add(c[better], ln[better], a[better])
        plans.backup(e0, w)                                                 # the renewal plan: continue
        cn, lnn, _ = plans._none
        if plans.renewal_value(cn[0], lnn[0]) < plans.renewal_value(h_c, h_l):
            h_c, h_l = cn[0].copy(), lnn[0].copy()
            plans.add(h_c[None], h_l[None], np.array([int(Action.NONE)]))
        new = min(value, plans.renewal_value(h_c, h_l))
        hist.append((time.perf_counter() - t0, new))
        plans.prune(B, w)
        done = new > value - abs(value) * rel_gap / 1000 if math.isfinite(value) else False
        value = new
        if (target is not None and value - target <= rel_gap * abs(value)) or done:
            break
    value = min(value, plans.renewal_value(h_c, h_l))
    if not any(np.array_equal(h_c, c) for c in plans.cost[plans.action == int(Action.NONE)]):
        plans.add(h_c[None], h_l[None], np.array([int(Action.NONE)]))
    return PlanResult(value, float(h_c[0]), float(h_l[0]), plans.cost, plans.length, plans.action, sweeps, hist)


def plan_upper(pomdp: MaintenancePOMDP, controller, g: float, deadline: float, *, lower: float = -math.inf,
               frozen: tuple | None = None, rel_gap: float = 1e-3, max_points: int = 2000, seed: int = 0):
    """The upper bound of :func:`plan_sweeps` as a :class:`~cbm_pomdp.results.SolveResult` (method ``plans``):
    points from simulated cycles of ``controller`` (an object with ``q_values(B) -> (n, 4)``, such as
    :class:`~cbm_pomdp.policies.grid_policy.GridPolicy`), sweeps at ``g``; then, until ``deadline`` or two rounds
    in a row gain less than ``rel_gap / 10^4``, rounds in which the plans' own policy (the best plan at each belief)
    simulates cycles whose beliefs join the points (half of ``max_points`` a round) and ``ROUND_SWEEPS`` sweeps
    go on from the plans (the grid controller rarely goes where the optimum inspects, so the rounds lower the
    rate further: docs/pomdp-solver.md).
    ``value = upper`` = the renewal plan's objective, ``lower`` = ``lower`` as given. ``policy``: for the average cost a
    :class:`~cbm_pomdp.policies.belief_policy.POMDPPolicy` over the plans; discounted, an
    :class:`~cbm_pomdp.finite.alpha.AlphaVectorPolicy` on the flat model of
    :func:`~cbm_pomdp.solvers.discounted.to_finite` (plan ``k``'s vector ``C_k + X_k V`` on the alive states
    and their reported-defect copies, ``V`` on the renewed state: the value of plan ``k``, then the renewal
    plan after every renewal), as the discounted solvers return."""
    from cbm_pomdp.results import SolveResult, Status

    t0 = time.perf_counter()
    target = lower if math.isfinite(lower) else None
    pts = collect_beliefs(pomdp, lambda B: np.argmin(controller.q_values(B), axis=1), max_points=max_points,
                          seed=seed, deadline=deadline)
    res = plan_sweeps(pomdp, pts, g, deadline, frozen=frozen, target=target, rel_gap=rel_gap)
    gamma = pomdp.problem.discount
    w = -g if gamma is None else g
    rounds, idle = 1, 0
    # then the plans' own policy explores: its beliefs join the points and the sweeps go on from the plans
    while time.perf_counter() < deadline and not (target is not None and res.value - target <= rel_gap * res.value):
        A = res.cost + w * res.length
        more = collect_beliefs(pomdp, lambda B, A=A, act=res.action: act[np.argmin(B @ A.T, axis=1)],
                               max_points=max(2, max_points // 2), seed=seed + rounds, deadline=deadline)
        pts = np.concatenate([pts, more[1:]])
        # the plans have settled on the old points: a few sweeps carry the new ones in (as far, measured, as
        # sweeping each round to the end, in a fraction of the time: docs/pomdp-solver.md)
        nxt = plan_sweeps(pomdp, pts, g, deadline, frozen=(res.cost, res.length, res.action), target=target,
                          rel_gap=rel_gap, max_sweeps=ROUND_SWEEPS)
        rounds += 1
        gain = res.value - nxt.value
        if nxt.value < res.value:
            res = nxt
        idle = idle + 1 if gain <= abs(res.value) * rel_gap / 10_000 else 0
        if idle >= 2:
            break
    upper = res.value
    extra = {"n_alpha": int(len(res.action)), "n_beliefs": int(len(pts)), "observation": pomdp.obs.kind,
             "n_obs": pomdp.obs.n_obs, "smoothing": pomdp.obs.smoothing, "sweeps": res.sweeps, "rounds": rounds}
    if gamma is None:
        from cbm_pomdp.policies.belief_policy import POMDPPolicy

        policy = POMDPPolicy(pomdp, res.cost, res.length, res.action, g, lower, upper, name="plans")
        extra.update(cost_rate=upper, ecc=res.ecc, ecl=res.ecl)
    else:
        from cbm_pomdp.finite.alpha import AlphaVectorPolicy
        from cbm_pomdp.solvers.discounted import to_finite

        flat = to_finite(pomdp)
        alive = res.cost + upper * res.length
        alphas = np.concatenate([alive, alive, np.full((len(alive), 1), upper)], axis=1)
        policy = AlphaVectorPolicy(alphas, res.action, values="cost", model=flat, name="plans")
        extra.update(objective="discounted", discount=gamma, flat_states=list(flat.states),
                     flat_model={"states": len(flat.states), "actions": len(flat.actions),
                                 "observations": len(flat.observations)})
    hist = tuple({"seconds": s, "upper": r} for s, r in res.history)
    return SolveResult(Status.TIME_LIMIT, f"renewal plan after {rounds} rounds of sweeps", policy, upper, lower, upper,
                       method="plans", n_iter=res.sweeps, wall_time_s=time.perf_counter() - t0, history=hist,
                       extra=extra)
