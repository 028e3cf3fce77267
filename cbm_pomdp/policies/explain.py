"""The optimal belief policy explained: its decision table, a finite-state controller, a plain rule.

Everything here walks the beliefs that a policy can reach from a new component, with the timing of
:mod:`cbm_pomdp.observe.belief` (``docs/decision-model.md``, ``docs/general-model.md``): a *pre-step*
belief ``pi`` (a new component, or the belief after continuing) moves by ``Pa``; the component fails
with ``P(F | pi)`` (corrective replacement, the cycle ends) or shows a label ``o`` with joint
probability ``P(o, not F | pi)``; at the *decision* belief ``b'_o`` the policy acts: NONE (``b'_o`` is
the next pre-step belief), PM (the cycle ends) or IN (a defect is reported with ``b . detect`` and
replaced; a clean report gives the pre-step belief ``b(s) (1 - detect[s])`` normalised).

Beliefs are merged when they agree to :data:`TOL` in max-norm (they are keyed by their entries
rounded to ``TOL``), so the tree of label sequences becomes a DAG.

* :func:`decision_table` enumerates the decision beliefs reachable within ``depth`` steps with the
  probability of reaching each (``prob``: the probability that the cycle is at this belief at the
  decision of step ``depth``; per depth they sum to the probability that the cycle reaches that
  decision, less what was dropped below ``min_prob`` or over the node budget, which is reported).
* :func:`belief_graph` explores the reachable pre-step beliefs of a policy (merged across depths)
  until the set closes or a node budget is met; :func:`evaluate_graph` evaluates the policy on it as a
  renewal-reward process (``docs/explain-and-decide.md``): with ``c``, ``l`` the expected cost and
  length of one step from each node and ``T`` the node-to-node transition probabilities,
  ``(I - T) C = c`` and ``(I - T) L = l`` give the cycle's ``ECC = C(e_new)`` and ``ECL = L(e_new)``,
  and ``g = ECC / ECL`` exactly when the graph closes. Otherwise the unexplored ("open") nodes are
  bounded: below by the fully observed problem's relative value at the trial rate (no policy does
  better, :func:`cbm_pomdp.policies.full_info.fi_values`) and above by
  ``max(C_C, max C_P) + max(0, C_I + max op - g) E[T_F | pi]`` (every step costs at most an
  inspection, counted only for a policy that can inspect, and the operating cost; the cycle ends
  by failure at the latest) and, for a :class:`BeliefRule`, by a linear sup-solution of the rule's own
  Bellman operator (:func:`rule_sup_solution`, one LP); the cost rate is then certified in an interval
  ``[g_lo, g_hi]`` (the roots of the bounded relative value at ``e_new``).
* :func:`finite_state_controller`: when the reachable decision beliefs close (no open node, node
  budget :data:`FSC_BUDGET`), the policy is a finite-state controller: node, action, label -> node.
* :func:`find_rule`: a readable :class:`BeliefRule` ("replace when P(S) >= t1, inspect when
  P(S) >= t2, after label X always ...", ``S`` a set of the most failure-prone states) chosen to
  agree with the policy on the most expected visits of its decision beliefs, and
  :func:`rule_distance`: the rule's cost rate against the policy's, both by :func:`evaluate_graph`,
  and against the optimum certified by the solver's bounds stored with the policy.

The figures of the belief space are drawn by :mod:`analysis.reports.explain`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.optimize import brentq
from scipy.sparse.linalg import spsolve

from cbm_common import InputError
from cbm_pomdp.model import Action, CBMProblem
from cbm_pomdp.observe.belief import MaintenancePOMDP, e_new
from cbm_pomdp.policies.full_info import fi_rate, fi_values
from cbm_pomdp.policies.plain_rule import (
    ACTION_NAMES,
    BeliefRule,
    best_bands,
    linear_sup_solution,
    refined,
    rule_regions,
    rule_sup_solution,
    severity_sets,
)

__all__ = [
    "ACTION_NAMES",
    "DEFAULT_DEPTH",
    "FSC_BUDGET",
    "TOL",
    "BeliefGraph",
    "BeliefRule",
    "GraphEvaluation",
    "RuleDistance",
    "belief_graph",
    "check_graph_budget",
    "decision_table",
    "evaluate_graph",
    "find_rule",
    "finite_state_controller",
    "graph_bytes",
    "policy_decider",
    "policy_regions",
    "rule_distance",
    "linear_sup_solution",
    "rule_sup_solution",
]

#: Beliefs within this max-norm distance are one node (keys: entries rounded to this step).
TOL = 1e-9
#: The default depth of the decision table (steps from a new component).
DEFAULT_DEPTH = 6
#: Node budget of the closure test of :func:`finite_state_controller`.
FSC_BUDGET = 2000
#: Node budget and pruning probability of the graph behind the exact cost rates.
GRAPH_BUDGET = 100_000
#: Graphs up to this size are solved by sparse LU, larger ones by the Neumann series.
DIRECT_LIMIT = 20_000
GRAPH_MIN_PROB = 1e-10
#: Nodes expanded per vectorised batch.
BATCH = 256


def _keys(B: np.ndarray, tol: float = TOL) -> np.ndarray:
    return np.round(np.asarray(B, dtype=float) / tol).astype(np.int64)


def policy_decider(policy: Any):
    """``decide(B (n, m), sym (n,)) -> (n,) int actions`` of a :class:`POMDPPolicy` or :class:`BeliefRule`."""
    if isinstance(policy, BeliefRule):
        return policy.decide
    acts = policy.actions

    def decide(B: np.ndarray, sym: np.ndarray) -> np.ndarray:
        return acts[policy.best_plan(B)]

    return decide


def _labels_of(pomdp: MaintenancePOMDP) -> tuple[str, ...]:
    return tuple(pomdp.obs.labels)


# ---------------------------------------------------------------------- the decision table
def decision_table(pomdp: MaintenancePOMDP, policy: Any, depth: int = DEFAULT_DEPTH, *, min_prob: float = 1e-6,
                   max_nodes: int = 5000, tol: float = TOL) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The decision beliefs reachable from a new component within ``depth`` steps.

    Returns ``(nodes, depths)``. ``nodes``: one row per merged decision belief and step: ``node``
    (id), ``depth`` (the step, 1 = the first after the renewal), ``parents`` (the ids of the
    decision nodes of the step before that lead here, ``;``-joined; empty at depth 1), ``path`` (the
    most probable label sequence leading here; ``[clean]`` marks a clean inspection), ``label`` (this
    step's label), ``prob`` (the probability that the cycle is at this belief at this step's
    decision), one ``P(state)`` column per non-failed state, ``action`` (none / replace / inspect),
    ``plan`` (the chosen plan of a :class:`POMDPPolicy`, else -1). ``depths``: per step ``reached``
    (sum of ``prob``), ``failed`` (the failure probability in the step), ``replaced``, ``defect_found``,
    ``dropped`` (mass of nodes below ``min_prob`` or over ``max_nodes``, not followed further).
    """
    depth = int(depth)
    if depth < 1 or depth > 50:
        raise InputError("depth", depth, "must be an integer in 1..50")
    decide = policy_decider(policy)
    uses_label = isinstance(policy, BeliefRule) and bool(policy.exceptions)
    labels = _labels_of(pomdp)
    states = pomdp.problem.alive
    m = pomdp.m
    pre_B = e_new(m)[None, :]
    pre_w = np.ones(1)
    pre_parents: list[tuple[int, ...]] = [()]
    pre_path = [""]
    rows: list[dict[str, Any]] = []
    summary = []
    nid = 0
    for t in range(1, depth + 1):
        p_fail, joint, succ = pomdp.successors(pre_B)
        mass = pre_w[:, None] * joint
        ii, oo = np.nonzero(mass > 0)
        D, pm = succ[ii, oo], mass[ii, oo]
        key = _keys(D, tol)
        if uses_label:
            key = np.column_stack([key, oo])
        uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        inv = inv.ravel()
        gprob = np.bincount(inv, weights=pm, minlength=len(uniq))
        # representative of each group: its most probable contributing edge
        order = np.lexsort((-pm, inv))
        rep = order[np.r_[0, np.flatnonzero(np.diff(inv[order])) + 1]]
        keep = gprob >= min_prob
        if keep.sum() > max_nodes:
            top = np.argsort(-gprob)[:max_nodes]
            keep = np.zeros(len(gprob), dtype=bool)
            keep[top] = True
        dropped = float(gprob[~keep].sum())
        groups = np.flatnonzero(keep)
        groups = groups[np.argsort(-gprob[groups], kind="stable")]
        Dg = D[rep[groups]]
        og = oo[rep[groups]]
        acts = np.asarray(decide(Dg, og), dtype=np.int64)
        plans = policy.best_plan(Dg) if hasattr(policy, "best_plan") else np.full(len(groups), -1)
        ids = np.arange(nid, nid + len(groups))
        nid += len(groups)
        parents_of = {}
        for g_, e in zip(inv, ii, strict=True):
            parents_of.setdefault(int(g_), set()).update(pre_parents[e])
        nxt_B, nxt_w, nxt_par, nxt_path = [], [], [], []
        replaced = defect = 0.0
        for k, g_ in enumerate(groups):
            e = rep[g_]
            path = (pre_path[ii[e]] + " > " if pre_path[ii[e]] else "") + labels[og[k]]
            row = {"node": int(ids[k]), "depth": t, "parents": ";".join(str(p) for p in sorted(parents_of[int(g_)])),
                   "path": path, "label": labels[og[k]], "prob": float(gprob[g_])}
            row.update({f"P({s})": float(x) for s, x in zip(states, Dg[k], strict=True)})
            row.update({"action": ACTION_NAMES[acts[k]], "plan": int(plans[k])})
            rows.append(row)
            w = float(gprob[g_])
            if acts[k] == Action.NONE:
                nxt_B.append(Dg[k])
                nxt_w.append(w)
                nxt_par.append((int(ids[k]),))
                nxt_path.append(path)
            elif acts[k] == Action.IN:
                pc, bc = pomdp.inspect(Dg[k])
                defect += w * (1.0 - pc[0])
                if pc[0] > 0:
                    nxt_B.append(bc[0])
                    nxt_w.append(w * pc[0])
                    nxt_par.append((int(ids[k]),))
                    nxt_path.append(path + " > [clean]")
            else:
                replaced += w
        summary.append({"depth": t, "reached": float(gprob[keep].sum()), "failed": float((pre_w * p_fail).sum()),
                        "replaced": replaced, "defect_found": defect, "dropped": dropped})
        if not nxt_B:
            break
        # merge the next pre-step beliefs (a belief reached by continuing and by a clean report)
        NB = np.array(nxt_B)
        u2, inv2 = np.unique(_keys(NB, tol), axis=0, return_inverse=True)
        inv2 = inv2.ravel()
        pre_w = np.bincount(inv2, weights=np.array(nxt_w), minlength=len(u2))
        pre_B = np.empty((len(u2), m))
        pre_parents, pre_path = [()] * len(u2), [""] * len(u2)
        best = np.full(len(u2), -1.0)
        for j, g_ in enumerate(inv2):
            pre_parents[g_] = tuple(sorted(set(pre_parents[g_]) | set(nxt_par[j])))
            if nxt_w[j] > best[g_]:
                best[g_] = nxt_w[j]
                pre_B[g_] = NB[j]
                pre_path[g_] = nxt_path[j]
    return pd.DataFrame(rows), pd.DataFrame(summary)


# ---------------------------------------------------------------------- the reachable-belief graph
@dataclass(frozen=True, eq=False)
class BeliefGraph:
    """The reachable pre-step beliefs of a policy and its one-step expectations (module docstring).

    Attributes
    ----------
    beliefs:
        ``(n, m)`` pre-step beliefs; node 0 is ``e_new`` (the renewal).
    expanded:
        ``(n,)`` bool; False for an *open* node (found but not explored: over the budget or below
        the pruning probability).
    T:
        ``(n, n)`` sparse sub-stochastic transitions between pre-step beliefs (rows of open nodes 0).
    step_cost, step_len:
        ``(n,)`` expected cost of one step from each node (failure, operating cost, the action at the
        decision) and its length (1).
    dec_beliefs, dec_from, dec_weight, dec_sym, dec_action:
        The decision beliefs met from the expanded nodes: belief, source node, ``P(o, not F | pi)``,
        the label's symbol and the action taken.
    """

    pomdp: MaintenancePOMDP
    beliefs: np.ndarray
    expanded: np.ndarray
    T: Any
    step_cost: np.ndarray
    step_len: np.ndarray
    dec_beliefs: np.ndarray
    dec_from: np.ndarray
    dec_weight: np.ndarray
    dec_sym: np.ndarray
    dec_action: np.ndarray
    dec_next: np.ndarray
    can_inspect: bool = True
    policy: Any = None

    @property
    def n(self) -> int:
        return len(self.beliefs)

    @property
    def closed(self) -> bool:
        """Whether every reachable belief was explored (the set closes under the updates)."""
        return bool(self.expanded.all())

    def visits(self) -> np.ndarray:
        """``(n,)`` expected visits of each node per cycle (open nodes: the visits that reach them):
        ``y = e_0 + T' y``, a sparse LU solve for graphs up to :data:`DIRECT_LIMIT` nodes, else the
        Neumann series ``sum_k (T')^k e_0`` until the mass still in the cycle is below 1e-15."""
        cached = self.__dict__.get("_visits")
        if cached is not None:
            return cached
        n = self.n
        e0 = np.zeros(n)
        e0[0] = 1.0
        if n == 1:
            y = e0
        elif n <= DIRECT_LIMIT:
            y = np.asarray(spsolve((sp.identity(n, format="csc") - self.T.tocsc()).T.tocsc(), e0)).ravel()
        else:
            TT = self.T.T.tocsr()
            y, r = e0.copy(), e0
            for _ in range(10**6):
                r = TT @ r
                y += r
                if r.sum() < 1e-15:
                    break
        object.__setattr__(self, "_visits", y)
        return y


def graph_bytes(pomdp: MaintenancePOMDP, max_nodes: int) -> float:
    """Bytes that :func:`belief_graph` may hold for ``max_nodes`` explored beliefs (an upper estimate,
    measured: about 2 kB per node on a 3-state, 3-symbol problem; each of a node's ``n_obs`` successors adds
    its belief and its row of the decision arrays)."""
    return float(max_nodes) * (1500.0 + 24.0 * pomdp.obs.n_obs * (pomdp.m + 5))


def check_graph_budget(pomdp: MaintenancePOMDP, max_nodes: Any, field: str = "max_nodes",
                       max_memory: float | None = None) -> int:
    """``max_nodes`` as an int after checking it is >= 1 and that the graph it allows fits in memory
    (:func:`graph_bytes` against ``max_memory``, :func:`cbm_common.memory.require_memory`)."""
    from cbm_common.memory import require_memory

    if isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer, float)) or not max_nodes >= 1:
        raise InputError(field, max_nodes, "must be an integer >= 1")
    require_memory(graph_bytes(pomdp, max_nodes), max_memory, field, max_nodes,
                   f"a graph of {float(max_nodes):,.0f} beliefs")
    return int(max_nodes)


def belief_graph(pomdp: MaintenancePOMDP, policy: Any, *, max_nodes: int = GRAPH_BUDGET,
                 min_prob: float = GRAPH_MIN_PROB, tol: float = TOL) -> BeliefGraph:
    """Explore the pre-step beliefs that ``policy`` reaches from a new component (breadth first, merged
    to ``tol``) until the set closes, ``max_nodes`` are found, or a node's first-found reach
    probability is below ``min_prob`` (such nodes stay open; :func:`evaluate_graph` bounds them).
    A budget whose graph would not fit in memory is refused first (:func:`check_graph_budget`)."""
    max_nodes = check_graph_budget(pomdp, max_nodes)
    if pomdp.problem.discount is not None:
        raise InputError("policy", pomdp.problem.name, "the explanation covers the average-cost objective only")
    decide = policy_decider(policy)
    prob = pomdp.problem
    m = pomdp.m
    cp, det, op = prob.c_p, pomdp.detection, prob.operating
    index: dict[bytes, int] = {}
    beliefs: list[np.ndarray] = []
    reach: list[float] = []

    index[_keys(e_new(m), tol).tobytes()] = 0
    beliefs.append(e_new(m))
    reach.append(1.0)
    expanded = [False]
    cost: dict[int, float] = {}
    rows, cols, vals = [], [], []
    dec: dict[str, list] = {k: [] for k in ("b", "src", "w", "sym", "act", "next")}
    heap = [(-1.0, 0)]  # best first: the most probable unexplored beliefs
    n_expanded = 0
    while heap and n_expanded < max_nodes:
        frontier = []
        while heap and len(frontier) < BATCH and n_expanded + len(frontier) < max_nodes:
            r, i = heapq.heappop(heap)
            if -r >= min_prob or i == 0:
                frontier.append(i)
        if not frontier:
            break
        n_expanded += len(frontier)
        B = np.array([beliefs[i] for i in frontier])
        p_fail, joint, succ = pomdp.successors(B)
        q = pomdp.predict(B)
        base = p_fail * prob.c_c + q[:, :m] @ op
        ii, oo = np.nonzero(joint > 0)
        D, w = succ[ii, oo], joint[ii, oo]
        a = np.asarray(decide(D, oo), dtype=np.int64)
        extra = np.zeros(len(ii))
        pm = (a == Action.PM) | (a == Action.IN_PM)
        extra[pm] = D[pm] @ cp + np.where(a[pm] == Action.IN_PM, prob.c_i, 0.0)
        isin = a == Action.IN
        nxt_B, nxt_w = D.copy(), w.copy()
        if isin.any():
            pc, Bc = pomdp.inspect(D[isin])
            extra[isin] = prob.c_i + (D[isin] * det * cp).sum(axis=1)
            nxt_B[isin] = Bc
            nxt_w[isin] = w[isin] * pc
        goes_on = (a == Action.NONE) | (isin & (nxt_w > 0))
        step_cost = base + np.bincount(ii, weights=w * extra, minlength=len(frontier))
        keys = _keys(nxt_B, tol)
        src_all = np.asarray(frontier, dtype=np.int64)[ii]
        tgt = np.full(len(ii), -1, dtype=np.int64)
        for k in np.flatnonzero(goes_on):
            src = int(src_all[k])
            kb = keys[k].tobytes()
            j = index.get(kb)
            if j is None:
                j = len(beliefs)
                index[kb] = j
                beliefs.append(nxt_B[k])
                rr = reach[src] * nxt_w[k]
                reach.append(rr)
                expanded.append(False)
                heapq.heappush(heap, (-rr, j))
            tgt[k] = j
        on = np.flatnonzero(goes_on)
        rows.extend(src_all[on].tolist())
        cols.extend(tgt[on].tolist())
        vals.extend(nxt_w[on].tolist())
        for key, v in zip(("b", "src", "w", "sym", "act", "next"), (D, src_all, w, oo, a, tgt), strict=True):
            dec[key].append(v)
        for i, src in enumerate(frontier):
            expanded[src] = True
            cost[src] = float(step_cost[i])
    n = len(beliefs)
    T = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    step_cost = np.array([cost.get(i, 0.0) for i in range(n)])
    ex = np.array(expanded, dtype=bool)
    return BeliefGraph(pomdp, np.array(beliefs), ex, T, step_cost, ex.astype(float),
                       *(np.concatenate(dec[k]) for k in ("b", "src", "w", "sym", "act", "next")),
                       can_inspect=_can_inspect(policy), policy=policy)


def _can_inspect(policy: Any) -> bool:
    """Whether the policy ever inspects (an upper bound on the tail's per-step cost needs ``C_I`` then)."""
    if isinstance(policy, BeliefRule):
        return Action.IN in (policy.high, policy.mid, *policy.exceptions.values()) and (
            math.isfinite(policy.t_mid) or math.isfinite(policy.t_high) or bool(policy.exceptions))
    return bool(np.isin(np.asarray(getattr(policy, "actions", [Action.IN])), [Action.IN, Action.IN_PM]).any())


@dataclass(frozen=True)
class GraphEvaluation:
    """The cost rate of a belief policy on its reachable-belief graph.

    ``cost_rate`` is exact when ``exact`` (the graph closed); otherwise ``[lower, upper]`` is a
    certified interval (open nodes bounded, module docstring) and ``cost_rate`` its midpoint.
    ``ecc``/``ecl`` are the cycle's expected cost and length (``nan`` unless exact); ``open_mass`` is
    the probability that a cycle reaches an open node.
    """

    name: str
    cost_rate: float
    lower: float
    upper: float
    ecc: float
    ecl: float
    exact: bool
    n_nodes: int
    n_open: int
    open_mass: float

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _tail_bounds(problem: CBMProblem, can_inspect: bool = True) -> tuple[Any, Any]:
    """``lo(g, B)`` and ``hi(g, B)``: bounds on the relative value ``C - g L`` from pre-step beliefs ``B``."""
    m = problem.n_alive
    Q = problem.transition[:m, :m]
    stepc = problem.p_fail * problem.c_c + Q @ problem.operating
    ttf = np.linalg.solve(np.eye(m) - Q, np.ones(m))  # E[T_F | s]: steps to failure doing nothing
    end = max(problem.c_c, float(np.max(problem.c_p)))
    per_step = (problem.c_i if can_inspect else 0.0) + float(np.max(problem.operating))

    def lo(g: float, B: np.ndarray) -> np.ndarray:
        return B @ (stepc - g + Q @ fi_values(problem, g))

    def hi(g: float, B: np.ndarray) -> np.ndarray:
        return end + max(0.0, per_step - g) * (B @ ttf)

    return lo, hi


def evaluate_graph(graph: BeliefGraph, name: str = "policy") -> GraphEvaluation:
    """Renewal-reward evaluation of the policy that built ``graph`` (module docstring)."""
    n = graph.n
    ex = graph.expanded
    y = graph.visits()  # expected visits of each node per cycle
    ecc, ecl = float(y[ex] @ graph.step_cost[ex]), float(y[ex] @ graph.step_len[ex])
    n_open = int((~ex).sum())
    if n_open == 0:
        g = ecc / ecl
        return GraphEvaluation(name, g, g, g, ecc, ecl, True, n, 0, 0.0)
    r = y[~ex]  # probability of reaching each open node (they are not left again)
    Bo = graph.beliefs[~ex]
    lo, hi = _tail_bounds(graph.pomdp.problem, graph.can_inspect)
    g_top = 4.0 * (max(graph.pomdp.problem.c_c, float(np.max(graph.pomdp.problem.c_p)))
                   + graph.pomdp.problem.c_i + float(np.max(graph.pomdp.problem.operating))) + 1.0

    def root(f) -> float:
        a, b = 0.0, g_top
        while f(b) > 0:
            b *= 2.0
        return float(brentq(f, a, b, xtol=1e-13, rtol=1e-12)) if f(a) > 0 else 0.0

    g_lo = root(lambda g: ecc - g * ecl + r @ lo(g, Bo))
    g_hi = root(lambda g: ecc - g * ecl + r @ hi(g, Bo))
    regions = policy_regions(graph.policy)
    if regions is not None:  # linear sub- and sup-solutions of the policy's own Bellman operator
        u = linear_sup_solution(graph.pomdp, regions, g_lo, r @ Bo)
        if u is not None:
            tail = np.minimum(Bo @ u, hi(g_lo, Bo))  # both bound C - g L at every g >= g_lo
            g_hi = min(g_hi, max(g_lo, (ecc + float(r @ tail)) / ecl))  # the root of ecc - g ecl + r . tail
        v = linear_sup_solution(graph.pomdp, regions, g_hi, r @ Bo, lower=True)
        if v is not None:
            base = Bo @ v  # bounds C - g L from below at every g <= g_hi

            def f_lo(g: float) -> float:
                return ecc - g * ecl + float(r @ np.maximum(base, lo(g, Bo)))

            if f_lo(g_hi) >= 0:
                g_lo = g_hi
            elif f_lo(g_lo) > 0:
                g_lo = float(brentq(f_lo, g_lo, g_hi, xtol=1e-13, rtol=1e-12))
    return GraphEvaluation(name, 0.5 * (g_lo + g_hi), g_lo, g_hi, math.nan, math.nan, False, n, n_open,
                           float(r.sum()))


def policy_regions(policy: Any) -> list[list[tuple[int, list[np.ndarray]]]] | None:
    """The policy's actions per label as polytopes of pre-step beliefs (for
    :func:`~cbm_pomdp.policies.plain_rule.linear_sup_solution`): a rule's bands
    (:func:`~cbm_pomdp.policies.plain_rule.rule_regions`), or for a :class:`POMDPPolicy` the region of each
    plan ``k`` after label ``o``, ``pi N_o (A_k - A_j) <= 0`` for every other plan ``j`` (the argmin is
    homogeneous, so the decision belief need not be normalised); ``None`` for any other policy."""
    if isinstance(policy, BeliefRule):
        return rule_regions(policy)
    A = getattr(policy, "A", None)
    if A is None or not hasattr(policy, "pomdp"):
        return None
    acts = policy.actions
    out = []
    for o in range(policy.pomdp.n_obs):
        N = policy.pomdp.M[o]
        NA = N @ A.T  # (m, K): column k is N_o A_k
        out.append([(int(acts[k]), [NA[:, k] - NA[:, j] for j in range(len(acts)) if j != k])
                    for k in range(len(acts))])
    return out


# ---------------------------------------------------------------------- finite-state controller
def finite_state_controller(pomdp: MaintenancePOMDP, policy: Any, budget: int = FSC_BUDGET,
                            tol: float = TOL) -> pd.DataFrame | None:
    """The policy as a finite-state controller, when its reachable decision beliefs close within
    ``budget`` pre-step nodes (else ``None``).

    One row per (controller node, label): ``node`` (a pre-step belief; 0 = new component), the
    node's belief ``P(state)``, ``label``, ``prob`` (``P(label, not failed | node)``), ``action`` at
    the decision belief that label gives, ``next`` (the node after that decision: -1 when the cycle
    ends with a replacement; after an inspection, the node of a clean report)."""
    g = belief_graph(pomdp, policy, max_nodes=budget, min_prob=0.0, tol=tol)
    if not g.closed:
        return None
    labels = _labels_of(pomdp)
    states = pomdp.problem.alive
    rows = []
    for k in range(len(g.dec_from)):
        src = int(g.dec_from[k])
        row = {"node": src}
        row.update({f"P({s})": float(x) for s, x in zip(states, g.beliefs[src], strict=True)})
        row.update({"label": labels[g.dec_sym[k]], "prob": float(g.dec_weight[k]),
                    "action": ACTION_NAMES[g.dec_action[k]], "next": int(g.dec_next[k])})
        rows.append(row)
    return pd.DataFrame(rows).sort_values(["node", "label"], kind="stable").reset_index(drop=True)


# ---------------------------------------------------------------------- the plain rule
def find_rule(pomdp: MaintenancePOMDP, policy: Any, graph: BeliefGraph | None = None,
              min_gain: float = 0.005) -> tuple[BeliefRule, float]:
    """The readable rule closest to ``policy``; returns ``(rule, agreement)``.

    The candidates are :class:`BeliefRule` with ``S`` one of
    :func:`~cbm_pomdp.policies.plain_rule.severity_sets`, the band orders (replace above inspect, or
    inspect above replace) and the thresholds at the best cuts between the
    scores of the policy's decision beliefs; per diagnostic label, an exception ("after label X:
    action") is added when it raises the agreement by more than ``min_gain``. ``agreement`` is the
    share of the policy's expected decision visits per cycle (on its reachable-belief graph) on which
    the rule takes the same action.
    """
    g = graph if graph is not None else belief_graph(pomdp, policy)
    y = g.visits()
    w = y[g.dec_from] * g.dec_weight
    w = w / w.sum()
    D, a, sym = g.dec_beliefs, g.dec_action, g.dec_sym
    obs = pomdp.obs
    group = (sym // obs.n_bins) if obs.kind == "bins" else sym
    names = obs.label_names if obs.kind in ("bins", "argmax") else obs.labels
    best: tuple[float, int, BeliefRule] | None = None
    for S in severity_sets(pomdp.problem):
        s = D[:, list(S)].sum(axis=1)
        for high, mid in ((Action.PM, Action.IN), (Action.IN, Action.PM)):
            exc: dict[int, int] = {}
            for _ in range(3):
                free = ~np.isin(group, list(exc))
                th, tm, _agree = best_bands(s[free], w[free], a[free], int(high), int(mid))
                ra = np.where(s >= th, int(high), np.where(s >= tm, int(mid), 0))
                new_exc: dict[int, int] = {}
                for lab in np.unique(group):
                    sel = group == lab
                    here = float(w[sel & (ra == a)].sum())
                    per = [float(w[sel & (a == act)].sum()) for act in range(3)]
                    k = int(np.argmax(per))
                    if per[k] - here > min_gain:
                        new_exc[int(lab)] = k
                if new_exc == exc:
                    break
                exc = new_exc
            rule = BeliefRule(pomdp, S, th, int(high), tm, int(mid), {names[k]: v for k, v in sorted(exc.items())})
            agree = float(w[rule.decide(D, sym) == a].sum())
            cand = (agree - 1e-9 * (len(exc) + len(S) / 100.0), -len(exc), rule)
            if best is None or cand[:2] > best[:2]:
                best = cand
    assert best is not None
    rule = refined(best[2], policy_decider(policy), D, sym)
    return rule, float(w[rule.decide(D, sym) == a].sum())


@dataclass(frozen=True)
class RuleDistance:
    """How far a rule's cost rate is from the policy's and from the optimum.

    ``policy`` and ``rule_eval`` are both policies' rates on their reachable-belief graphs
    (:func:`evaluate_graph`); ``opt_lower``/``opt_upper`` certify the optimum ``g*`` (the solver's bounds
    stored with the policy, tightened by the policy's own upper bound and the fully observed rate).
    ``gap_lower``/``gap_upper`` bound ``g_rule - g_policy``; ``opt_gap_lower``/``opt_gap_upper`` bound
    ``g_rule - g*`` (every bound certified; equal bounds when exact)."""

    rule: str
    agreement: float
    policy: GraphEvaluation
    rule_eval: GraphEvaluation
    opt_lower: float
    opt_upper: float

    @property
    def gap_lower(self) -> float:
        return self.rule_eval.lower - self.policy.upper

    @property
    def gap_upper(self) -> float:
        return self.rule_eval.upper - self.policy.lower

    @property
    def opt_gap_lower(self) -> float:
        return max(self.rule_eval.lower, self.opt_lower) - self.opt_upper

    @property
    def opt_gap_upper(self) -> float:
        return self.rule_eval.upper - self.opt_lower

    def to_dict(self) -> dict[str, Any]:
        return {"rule": self.rule, "agreement": self.agreement, "gap_lower": self.gap_lower,
                "gap_upper": self.gap_upper, "optimum_lower": self.opt_lower, "optimum_upper": self.opt_upper,
                "opt_gap_lower": self.opt_gap_lower, "opt_gap_upper": self.opt_gap_upper,
                "rel_opt_gap_upper": self.opt_gap_upper / self.opt_lower if self.opt_lower > 0 else math.nan,
                "policy": self.policy.to_dict(), "rule_eval": self.rule_eval.to_dict()}


def rule_distance(pomdp: MaintenancePOMDP, policy: Any, rule: BeliefRule | None = None, *,
                  max_nodes: int = GRAPH_BUDGET, min_prob: float = GRAPH_MIN_PROB) -> tuple[BeliefRule, RuleDistance]:
    """The plain rule (:func:`find_rule` unless given) and its certified cost distance from ``policy``."""
    gp = belief_graph(pomdp, policy, max_nodes=max_nodes, min_prob=min_prob)
    agreement = math.nan
    if rule is None:
        rule, agreement = find_rule(pomdp, policy, gp)
    ev_p = evaluate_graph(gp, getattr(policy, "name", "policy"))
    gr = belief_graph(pomdp, rule, max_nodes=max_nodes, min_prob=min_prob)
    ev_r = evaluate_graph(gr, rule.name)
    # the optimum: the solver's certificate when the policy carries one; the fully observed rate below it
    # (no policy does better) and the policy's own cost above it (no policy beats the optimum)
    lo = fi_rate(pomdp.problem)[0]
    hi = ev_p.upper
    plo, phi = float(getattr(policy, "lower", math.nan)), float(getattr(policy, "upper", math.nan))
    if math.isfinite(plo):
        lo = max(lo, plo)
    if math.isfinite(phi):
        hi = min(hi, phi)
    return rule, RuleDistance(rule.describe(), agreement, ev_p, ev_r, lo, max(hi, lo))
