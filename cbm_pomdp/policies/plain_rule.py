"""A plain maintenance rule over the belief, and a certified bound on its cost from any belief.

:class:`BeliefRule` reads the decision belief of the optimal policy's own filter
(:mod:`cbm_pomdp.observe.belief`): after label ``o``, an exception of that label if any, else
``high`` when ``P(S) = sum_{s in S} b(s) >= t_high``, ``mid`` when ``P(S) >= t_mid``, else none. It is a
:class:`~cbm_pomdp.protocols.Policy` with a compiled Monte Carlo hook (``mc_kernel``).
:func:`best_bands` and :func:`severity_sets` are the pieces of the rule search of
:func:`cbm_pomdp.policies.explain.find_rule`; :func:`rule_sup_solution` bounds the rule's relative value
``C - g L`` from any pre-step belief by a linear function (one LP), which
:func:`cbm_pomdp.policies.explain.evaluate_graph` uses for the beliefs it has not explored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np

from cbm_common import InputError
from cbm_pomdp.model import ACTION_NAMES, Action, CBMProblem, State
from cbm_pomdp.observe.belief import MaintenancePOMDP, bayes_update, e_new
from cbm_pomdp.policies import _belief_kernels as PK
from cbm_pomdp.protocols import MCKernel

__all__ = ["ACTION_NAMES", "MAX_COMBOS", "BeliefRule", "best_bands", "linear_sup_solution", "nice_threshold",
           "refined", "rule_regions", "rule_sup_solution", "severity_sets"]

#: Action names as the technician reads them (index = :class:`~cbm_pomdp.model.Action` value).


@nb.njit(cache=True)
def _rule_act(mem, r, params):
    _, Pa, Z, sym, ind, thr, acts, exc = params
    m = Pa.shape[0]
    o = sym[r]
    PK.filter_step(mem, Pa, Z, o)
    if exc[o] >= 0:
        return exc[o]
    s = 0.0
    for t in range(m):
        s += ind[t] * mem[m + t]
    if s >= thr[0]:
        return acts[0]
    if s >= thr[1]:
        return acts[1]
    return 0


@dataclass(frozen=True, eq=False)
class BeliefRule:
    """A plain rule over the same belief filter as the optimal policy (a :class:`~cbm_pomdp.protocols.Policy`).

    At a decision belief ``b`` after label ``o``: if ``o``'s diagnostic label has an exception, take
    its action; else with ``P(S) = sum_{s in S} b(s)``: ``high`` if ``P(S) >= t_high``, ``mid`` if
    ``P(S) >= t_mid``, else none. A clean inspection updates the belief as the policy does
    (``b(s) (1 - detect[s])`` normalised).

    Attributes
    ----------
    pomdp:
        The maintenance POMDP whose belief the rule reads.
    states:
        ``S``: indices of the non-failed states whose mass is thresholded.
    t_high, t_mid:
        Thresholds in [0, 1] (``inf``: never).
    high, mid:
        The actions (PM / IN) of the two bands.
    exceptions:
        ``{diagnostic label name: action}``.
    """

    pomdp: MaintenancePOMDP
    states: tuple[int, ...]
    t_high: float
    high: int
    t_mid: float
    mid: int
    exceptions: dict[str, int] = field(default_factory=dict)
    name: str = "rule"

    def __post_init__(self) -> None:
        obs = self.pomdp.obs
        group = np.arange(obs.n_obs) // obs.n_bins if obs.kind == "bins" else np.arange(obs.n_obs)
        names = obs.label_names if obs.kind in ("bins", "argmax") else obs.labels
        exc = np.full(obs.n_obs, -1, dtype=np.int64)
        for lab, a in self.exceptions.items():
            if lab not in names:
                raise InputError("rule.exceptions", lab, f"unknown label (labels: {', '.join(names)})")
            exc[group == names.index(lab)] = int(a)
        ind = np.zeros(self.pomdp.m)
        ind[list(self.states)] = 1.0
        object.__setattr__(self, "_exc", exc)
        object.__setattr__(self, "_ind", ind)
        object.__setattr__(self, "_group_names", tuple(names[k] for k in group))
        if self.name == "rule":
            object.__setattr__(self, "name", self.describe(short=True))

    # the vectorised rule
    def decide(self, B: np.ndarray, sym: np.ndarray) -> np.ndarray:
        s = np.atleast_2d(B) @ self._ind
        a = np.where(s >= self.t_high, self.high, np.where(s >= self.t_mid, self.mid, 0)).astype(np.int64)
        e = self._exc[np.asarray(sym, dtype=np.int64)]
        return np.where(e >= 0, e, a)

    # the Policy protocol
    def initial_info(self) -> np.ndarray:
        return e_new(self.pomdp.m)

    def _step(self, info: np.ndarray, posterior: np.ndarray) -> tuple[np.ndarray, int]:
        o = int(self.pomdp.obs.encode(posterior)[0])
        return bayes_update(info, o, self.pomdp.Pa, self.pomdp.Z)[0], o

    def action(self, info: np.ndarray, posterior: np.ndarray) -> Action:
        b, o = self._step(info, posterior)
        return Action(int(self.decide(b[None, :], np.array([o]))[0]))

    def update(self, info: np.ndarray, action: Action, posterior: np.ndarray, revealed: State | None) -> np.ndarray:
        b, _ = self._step(info, posterior)
        if revealed is not None and int(revealed) == 0:
            return self.pomdp.inspect(b)[1][0]
        return b

    def mc_kernel(self, probs: np.ndarray) -> MCKernel:
        """The compiled Monte Carlo hook (:mod:`cbm_pomdp.evaluation.montecarlo`)."""
        d = self.pomdp
        sym = np.ascontiguousarray(d.obs.encode(probs), dtype=np.int64)
        thr = np.array([self.t_high, self.t_mid], dtype=np.float64)
        acts = np.array([self.high, self.mid], dtype=np.int64)
        params = (np.ascontiguousarray(d.detection, dtype=np.float64), np.ascontiguousarray(d.Pa),
                  np.ascontiguousarray(d.Z), sym, self._ind, thr, acts, self._exc)
        return MCKernel(PK.belief_init, _rule_act, PK.belief_update, params, 3 * d.m)

    def describe(self, short: bool = False) -> str:
        """The rule in words (``short``: one line for a table's policy column)."""
        alive = self.pomdp.problem.alive
        sset = [alive[k] for k in self.states]
        what = f"P({sset[0]})" if len(sset) == 1 else f"P({' or '.join(sset)})"
        parts = [f"after label {lab}: {ACTION_NAMES[a]}" for lab, a in self.exceptions.items()]
        bands = []
        if math.isfinite(self.t_high):
            bands.append(f"{ACTION_NAMES[self.high]} when {what} >= {_fmt(self.t_high)}")
        if math.isfinite(self.t_mid) and self.t_mid < self.t_high:
            bands.append(f"{ACTION_NAMES[self.mid]} when {what} >= {_fmt(self.t_mid)}")
        if not bands:
            bands.append("otherwise never act")
        body = "; ".join(parts + bands)
        return f"rule({body})" if short else body[0].upper() + body[1:] + ("; otherwise none" if
                                                                           len(bands) and "never" not in bands[0]
                                                                           else "") + "."


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def nice_threshold(lo: float, hi: float) -> float:
    """The shortest decimal in ``(lo, hi]`` (a readable threshold between two scores)."""
    for digits in range(1, 12):
        step = 10.0 ** -digits
        c = math.ceil(lo / step + 1e-9) * step
        if c <= lo:
            c += step
        if lo < c <= hi:
            return round(c, digits)
    return hi


def best_bands(s: np.ndarray, w: np.ndarray, a: np.ndarray, high: int, mid: int) -> tuple[float, float, float]:
    """Thresholds ``(t_high, t_mid, agreement)`` maximising the weight on which "high if s >= t_high, mid if
    s >= t_mid, else none" equals ``a`` (an exact search over the cuts between the sorted scores)."""
    order = np.argsort(s, kind="stable")
    s, w, a = s[order], w[order], a[order]
    u, start = np.unique(s, return_index=True)
    cuts = np.r_[start, len(s)]  # cut k: scores below u[k] are under the threshold
    cw = np.zeros((3, len(s) + 1))
    for j, act in enumerate((0, mid, high)):
        cw[j, 1:] = np.cumsum(w * (a == act))
    CN, CM, CH = (cw[j, cuts] for j in range(3))
    tot_h = cw[2, -1]
    left = CN - CM  # choose the mid cut k2 <= k1
    score = np.maximum.accumulate(left) + (CM - CH) + tot_h
    k1 = int(np.argmax(score))
    k2 = int(np.argmax(left[: k1 + 1]))

    def thr(k: int) -> float:
        if k >= len(u):
            return math.inf
        if k == 0:
            return 0.0
        return nice_threshold(float(u[k - 1]), float(u[k]))

    return thr(k1), thr(k2), float(score[k1])


def severity_sets(problem: CBMProblem) -> list[tuple[int, ...]]:
    """The candidate sets ``S``: the ``j`` most failure-prone non-failed states (shortest expected time to
    failure), ``j = 1, 2, 3`` and ``j = m-1`` (every degraded state, i.e. P(not new)); at most four sets,
    so that the search stays fast for long chains (and the rule short)."""
    m = problem.n_alive
    if m == 1:
        return [(0,)]
    Q = problem.transition[:m, :m]
    ttf = np.linalg.solve(np.eye(m) - Q, np.ones(m))
    order = [int(k) for k in np.argsort(ttf[1:], kind="stable") + 1]
    out = [tuple(sorted(order[:j])) for j in sorted({*range(1, min(3, m - 1) + 1), m - 1})]
    return out


#: The largest number of per-label action combinations for which the joint LP is built (beyond it, the
#: per-label decoupled LP of :func:`linear_sup_solution`).
MAX_COMBOS = 729
#: The largest LP (rows of constraints) :func:`linear_sup_solution` builds.
MAX_LP_ROWS = 200_000


def rule_regions(rule: BeliefRule) -> list[list[tuple[int, list[np.ndarray]]]]:
    """Per label ``o``, the rule's alternatives ``(action, rows)``: the action it takes on the polytope
    ``{pi : r . pi <= 0 for r in rows}`` of pre-step beliefs (the bands ``P(S) >= t`` of the decision
    belief ``pi N_o`` normalised are linear in ``pi``; closed, so they cover the strict versions)."""
    d = rule.pomdp
    out = []
    for o in range(d.n_obs):
        if rule._exc[o] >= 0:
            out.append([(int(rule._exc[o]), [])])
            continue
        N = d.M[o]  # (m, m): pi @ N is the unnormalised decision belief
        w_hi = N @ (rule._ind - (rule.t_high if math.isfinite(rule.t_high) else 0.0))
        w_mid = N @ (rule._ind - (rule.t_mid if math.isfinite(rule.t_mid) else 0.0))
        opts = []
        if math.isfinite(rule.t_high):
            opts.append((int(rule.high), [-w_hi]))  # score >= t_high
        if math.isfinite(rule.t_mid) and rule.t_mid < rule.t_high:
            opts.append((int(rule.mid), [-w_mid] + ([w_hi] if math.isfinite(rule.t_high) else [])))
        lower_t = rule.t_mid if math.isfinite(rule.t_mid) and rule.t_mid < rule.t_high else rule.t_high
        w_low = N @ (rule._ind - (lower_t if math.isfinite(lower_t) else 0.0))
        opts.append((int(Action.NONE), [w_low] if math.isfinite(lower_t) else []))
        out.append(opts)
    return out


def rule_sup_solution(rule: BeliefRule, g: float, weight: np.ndarray) -> np.ndarray | None:
    """:func:`linear_sup_solution` of the rule (its regions: :func:`rule_regions`)."""
    return linear_sup_solution(rule.pomdp, rule_regions(rule), g, weight)


def linear_sup_solution(pomdp: MaintenancePOMDP, regions: list[list[tuple[int, list[np.ndarray]]]], g: float,
                        weight: np.ndarray, lower: bool = False) -> np.ndarray | None:
    """A linear upper bound ``U(pi) = pi . u`` on a policy's relative value ``C - g L`` from any pre-step
    belief ``pi`` (valid at every rate ``>= g``), or ``None`` when the LP is too large or fails. With
    ``lower``, a linear *lower* bound instead (a sub-solution, ``T_mu U >= U``: every inequality below
    reversed, ``weight . u`` maximised; valid at every rate ``<= g``).

    ``regions[o]`` lists the policy's alternatives after label ``o``: ``(action, rows)``, the action it
    takes on the polytope ``{pi in simplex : r . pi <= 0 for r in rows}``; the polytopes of a label
    must cover the simplex. ``U`` is a sup-solution of the policy's Bellman operator, ``T_mu U <= U``
    on the whole simplex, which with a proper policy (every cycle ends) gives ``W_mu <= U``. For a
    fixed action per label, ``T_mu U`` is linear in ``pi``: ``-g + pi . step + sum_o pi N_o (c_a + D_a u)``
    (``N_o = Pa[:, :m] * Z[:, o]``; none: ``c = 0, D = I``; replace: ``c = cp, D = 0``; inspect:
    ``c = C_I + det cp, D = diag(1 - det)``). *Joint* (at most :data:`MAX_COMBOS` combinations): the
    inequality must hold on the polytope of every combination of actions over the labels. *Per label*
    (otherwise): each label's term is bounded on each of its polytopes by a linear ``pi . v_o`` and
    ``step - g + sum_o v_o <= u`` (a relaxation, still valid). LP duality turns "a linear function is
    ``<= 0`` on a polytope" into linear constraints on ``u`` and multipliers; the LP (HiGHS) minimises
    ``weight . u``. The LP's tolerance ``eps`` (``T U <= U + eps``) is absorbed exactly by adding
    ``eps E[T_F | pi]`` (whose own Bellman step gives back at most that less ``eps``).
    """
    from itertools import product

    from scipy.optimize import linprog

    d = pomdp
    prob = d.problem
    m, n_obs = d.m, d.n_obs
    Q = prob.transition[:m, :m]
    step = prob.p_fail * prob.c_c + Q @ prob.operating
    det, cp = d.detection, prob.c_p

    def term(o: int, a: int) -> tuple[np.ndarray, np.ndarray]:
        """``(N_o c_a, N_o D_a)``: label ``o``'s contribution ``pi . (c + D u)`` under action ``a``."""
        N = d.M[o]
        if a == Action.NONE:
            return np.zeros(m), N
        if a == Action.PM:
            return N @ cp, np.zeros((m, m))
        if a == Action.IN:
            return N @ (prob.c_i + det * cp), N * (1.0 - det)[None, :]
        return N @ (prob.c_i + cp), np.zeros((m, m))

    n_comb = 1
    for r in regions:
        n_comb *= len(r)
        if n_comb > MAX_COMBOS:
            break
    joint = n_comb <= MAX_COMBOS
    # each block: coefficient rows over (u, v_1..v_O) and its own dual variables (lambda <= 0, mu >= 0)
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (coef on u|v, coef on duals, rhs)
    n_prim = m if joint else m * (1 + n_obs)
    if joint:
        for combo in product(*regions):
            q = step - g
            Du = -np.eye(m)
            rows: list[np.ndarray] = []
            for o, (a, cons) in enumerate(combo):
                c_o, D_o = term(o, a)
                q, Du = q + c_o, Du + D_o
                rows.extend(cons)
            blocks.append((Du, _duals(rows, m), -q))
    else:
        for o, alts in enumerate(regions):
            for a, cons in alts:
                c_o, D_o = term(o, a)
                coef = np.zeros((m, n_prim))
                coef[:, :m] = D_o
                coef[:, m * (1 + o): m * (2 + o)] = -np.eye(m)
                blocks.append((coef, _duals(cons, m), -c_o))
        total = np.zeros((m, n_prim))  # step - g + sum_o v_o - u <= 0
        total[:, :m] = -np.eye(m)
        for o in range(n_obs):
            total[:, m * (1 + o): m * (2 + o)] = np.eye(m)
        blocks.append((total, np.zeros((m, 0)), -(step - g)))
    n_rows = m * len(blocks)
    if n_rows > MAX_LP_ROWS:
        return None
    n_dual = sum(b[1].shape[1] for b in blocks)
    A = np.zeros((n_rows, n_prim + n_dual))
    bounds = [(None, None)] * n_prim
    off = n_prim
    for k, (cp_, cd, _) in enumerate(blocks):
        A[k * m:(k + 1) * m, :n_prim] = cp_
        A[k * m:(k + 1) * m, off:off + cd.shape[1]] = cd
        if cd.shape[1]:
            bounds += [(None, 0.0)] + [(0.0, None)] * (cd.shape[1] - 1)
        off += cd.shape[1]
    b = np.concatenate([blk[2] for blk in blocks])
    if lower:  # "max of -(T U - U) <= 0 on each polytope": the primal part and the right side change sign
        A[:, :n_prim] *= -1.0
        b = -b
    c = np.zeros(n_prim + n_dual)
    c[:m] = -weight if lower else weight
    import scipy.sparse as sp

    res = linprog(c, A_ub=sp.csr_matrix(A), b_ub=b, bounds=bounds, method="highs",
                  options={"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9})
    if res.status != 0:
        return None
    u = np.asarray(res.x[:m], dtype=float)
    # each violated row adds at most its violation to T U - U (joint: one row per belief; per label: one
    # per label and the sum), absorbed exactly by eps E[T_F | pi]
    viol = max(float(np.max(A @ res.x - b)), 0.0)
    eps = viol * (1 if joint else n_obs + 1) + 1e-9 * (1.0 + np.abs(u).max())
    return u + (-eps if lower else eps) * np.linalg.solve(np.eye(m) - Q, np.ones(m))


def _duals(rows: list[np.ndarray], m: int) -> np.ndarray:
    """``(m, 1 + len(rows))``: the dual columns ``-lambda 1 - A' mu`` of "max over the polytope <= 0"."""
    out = np.empty((m, 1 + len(rows)))
    out[:, 0] = -1.0
    for k, r in enumerate(rows):
        out[:, 1 + k] = -r
    return out


def refined(rule: BeliefRule, decide: Any, D: np.ndarray, sym: np.ndarray) -> BeliefRule:
    """The rule with each threshold moved (``decide(B, sym)``: the policy's actions) inside its gap between
    reachable scores (so that the rule acts the same on every reachable belief) to a two-decimal value
    near where the policy itself switches on the segment between the two beliefs that bracket the gap
    (the rule then extends the policy's boundary rather than an arbitrary point of the gap)."""
    s = D @ rule._ind
    out = {}
    for key in ("t_high", "t_mid"):
        t = getattr(rule, key)
        below, above = np.flatnonzero(s < t), np.flatnonzero(s >= t)
        if not math.isfinite(t) or t <= 0 or not len(below) or not len(above):
            continue
        i, j = below[np.argmax(s[below])], above[np.argmin(s[above])]
        lo, hi = float(s[i]), float(s[j])
        a0 = decide(D[i][None, :], sym[i:i + 1])[0]
        if decide(D[j][None, :], sym[j:j + 1])[0] == a0:
            continue
        x0, x1 = 0.0, 1.0  # bisection on the segment for the policy's switch point
        for _ in range(50):
            xm = 0.5 * (x0 + x1)
            bm = (1 - xm) * D[i] + xm * D[j]
            if decide(bm[None, :], sym[j:j + 1])[0] == a0:
                x0 = xm
            else:
                x1 = xm
        star = lo + x1 * (hi - lo)
        for digits in range(2, 10):
            c = round(star, digits)
            if lo < c <= hi:
                out[key] = c
                break
    if not out:
        return rule
    return BeliefRule(rule.pomdp, rule.states, out.get("t_high", rule.t_high), rule.high,
                      out.get("t_mid", rule.t_mid), rule.mid, dict(rule.exceptions))
