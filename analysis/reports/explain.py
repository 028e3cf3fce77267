"""The report section "The optimal policy, explained" and its belief-space pictures.

:func:`explain_policy` runs the library (:mod:`cbm_pomdp.policies.explain`): the decision table to a
depth, the finite-state controller when the reachable beliefs close, the plain rule and its cost
distance from the policy. :func:`explain_sections` turns that into report sections
(:class:`analysis.output.render.ReportSection`) that ``cbm explain --out`` writes and any other report can
embed; :func:`plot_belief_space` draws the picture (``docs/explain-and-decide.md``):

* 2 non-failed states: the action along the belief line ``P(state 2)`` in ``[0, 1]``;
* 3: a ternary plot (the simplex drawn directly: corner = certainty of that state);
* more: ternary plots of the 2-D faces of the simplex "new + two degraded states" that carry the most
  reachable probability (up to three faces; on a face the other states have probability 0, so the
  regions drawn are exact there); a reachable belief is drawn on a face when at least 99 % of its
  mass lies on the face's states.

On each: the regions of the optimal policy's action, the reachable beliefs (dots, area ~ probability),
the plain rule's thresholds (lines ``P(S) = t``: exact in belief space), crosses on the reachable
beliefs at which CBR0 replaces (when the labels' meaning is known) and squares on those at the age
where the best TBR replaces. The threshold heuristics CBR1/CBR2 compare the label's posterior with
``eta``, not the belief, so they have no line in belief space and none is drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output.render import ReportSection

__all__ = ["Explanation", "explain_policy", "explain_sections", "plot_belief_space"]

#: Action colours of the pictures (none, replace, inspect, inspect+replace).
COLOURS = ("#d9f0d3", "#f4a582", "#fee08b", "#b2abd2")
#: Decision-table rows shown in a report (the files keep every row).
SHOWN_ROWS = 40


@dataclass(frozen=True)
class Explanation:
    """The policy explained (fields: the library's results, see :mod:`cbm_pomdp.policies.explain`)."""

    policy: Any
    depth: int
    table: pd.DataFrame
    depths: pd.DataFrame
    fsc: pd.DataFrame | None
    rule: Any
    distance: Any
    mc: dict[str, Any] | None
    label_states: tuple[int, ...] | None
    tbr_tau: int | None = None

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (rule, distance, controller size, Monte Carlo check)."""
        d = self.distance.to_dict()
        return {"policy": self.policy.name, "rate": self.policy.rate, "lower_bound": self.policy.lower,
                "upper_bound": self.policy.upper, "depth": self.depth, "rule": self.rule.describe(),
                "agreement": d["agreement"], "distance": d,
                "fsc_nodes": None if self.fsc is None else int(self.fsc["node"].nunique()),
                "monte_carlo": self.mc}

    def distance_lines(self) -> list[str]:
        """The rule's cost distance in words."""
        d = self.distance
        p, r = d.policy, d.rule_eval
        opt = (f"the optimum is certified in [{d.opt_lower:.6g}, {d.opt_upper:.6g}], so the rule costs between "
               f"{d.opt_gap_lower:+.4g} and {d.opt_gap_upper:+.4g} per step more than the optimum (at most "
               f"{100 * d.opt_gap_upper / d.opt_lower:.3g} %)")
        if p.exact and r.exact:
            return [f"cost rate: rule {r.cost_rate:.6g}, optimal policy {p.cost_rate:.6g}, exact (both reachable-"
                    f"belief graphs close: {r.n_nodes} and {p.n_nodes} beliefs): the rule costs "
                    f"{r.cost_rate - p.cost_rate:+.4g} per step more than the policy; {opt}"]
        out = [f"cost rate of the rule certified in [{r.lower:.6g}, {r.upper:.6g}]"
               + ("" if r.exact else f" (its beliefs do not close: {r.n_nodes - r.n_open} explored, probability "
                                     f"{r.open_mass:.3g} per cycle left unexplored, bounded on both sides by "
                                     "linear sub- and sup-solutions of the rule's own Bellman equation, the fully "
                                     "observed problem and the cost limits)")
               + f"; {opt}",
               f"the optimal policy's own cost rate: in [{p.lower:.6g}, {p.upper:.6g}] on its graph"
               + (" (exact)" if p.exact else f" ({p.n_nodes - p.n_open} beliefs explored)")]
        if self.mc is not None:
            out.append(f"Monte Carlo check ({self.mc['cycles']:,} cycles, same seed): rule {self.mc['rule']:.6g} "
                       f"± {self.mc['rule_hw']:.2g}, optimal policy {self.mc['policy']:.6g} "
                       f"± {self.mc['policy_hw']:.2g}")
        return out


def _label_states(policy: Any, case: Any | None) -> tuple[int, ...] | None:
    """The non-failed state each diagnostic label stands for (the case's map; else labels named as states)."""
    if case is not None:
        return tuple(int(k) for k in case.bank.label_states)
    alive = policy.problem.alive
    names = policy.obs.label_names
    if all(n in alive for n in names):
        return tuple(alive.index(n) for n in names)
    return None


def explain_policy(policy: Any, *, depth: int = 6, case: Any | None = None, min_prob: float = 1e-6,
                   budget: int | None = None, mc_cycles: int = 200_000, seed: int = 0,
                   progress: bool = False) -> Explanation:
    """Explain a :class:`~cbm_pomdp.policies.belief_policy.POMDPPolicy` (module docstring).

    ``case`` (optional) gives the labels' meaning (for the CBR0 marks) and the bank of the Monte Carlo
    check, which runs (``mc_cycles`` cycles, both policies on the same seed) only when the distance is
    not exact. ``progress``: a bar over the stages on stderr (a terminal only)."""
    from cbm_common.progress import progress_bar
    from cbm_pomdp import MaintenanceCase, ObservationSource, evaluate, optimize
    from cbm_pomdp.policies import explain as E

    pomdp = policy.pomdp
    if case is not None:  # its Monte Carlo check draws this problem's costs: it must be the policy's
        policy.check_problem(case.problem, "config", case.name)
    if budget is not None:  # refused before any work when its graph would not fit in memory
        budget = E.check_graph_budget(pomdp, budget, "budget")
    bar = progress_bar(total=5, enabled=progress, desc="explain")
    try:
        bar.set_postfix_str("decision table")
        table, depths = E.decision_table(pomdp, policy, depth, min_prob=min_prob)
        bar.update()
        bar.set_postfix_str("controller")
        fsc = E.finite_state_controller(pomdp, policy)
        bar.update()
        bar.set_postfix_str("rule and exact cost rates")
        kw = {} if budget is None else {"max_nodes": int(budget)}
        rule, dist = E.rule_distance(pomdp, policy, **kw)
        bar.update()
        mc = None
        if not (dist.policy.exact and dist.rule_eval.exact) and case is not None and mc_cycles > 0:
            bar.set_postfix_str("Monte Carlo check")
            er, ep = (r for _, r in evaluate(case, [rule, policy], "mc", cycles=mc_cycles, seed=seed).iterrows())
            mc = {"cycles": int(mc_cycles), "seed": seed, "rule": float(er["cost_rate"]),
                  "rule_hw": float(er["cost_rate_half_width"]), "policy": float(ep["cost_rate"]),
                  "policy_hw": float(ep["cost_rate_half_width"])}
        bar.update()
        # the best age replacement of the policy's own problem (exact; TBR reads no observation)
        tau = int(optimize(MaintenanceCase(policy.problem, ObservationSource.none(policy.problem)), "tbr").value)
        bar.update()
    finally:
        bar.close()
    return Explanation(policy, int(depth), table, depths, fsc, rule, dist, mc, _label_states(policy, case), tau)


# ---------------------------------------------------------------------- the picture
def _simplex_grid(m: int, res: int) -> np.ndarray:
    if m == 2:
        x = np.linspace(0.0, 1.0, res + 1)
        return np.column_stack([1.0 - x, x])
    i, j = np.meshgrid(np.arange(res + 1), np.arange(res + 1), indexing="ij")
    keep = i + j <= res
    a, b = i[keep] / res, j[keep] / res
    return np.column_stack([1.0 - a - b, a, b])


def _tern(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cartesian coordinates of 3-state beliefs: corners (0, 0), (1, 0), (1/2, sqrt(3)/2)."""
    return B[:, 1] + 0.5 * B[:, 2], B[:, 2] * math.sqrt(3.0) / 2.0


_MARK_STYLES = (("x", "#b2182b", None), ("s", "none", "#053061"), ("^", "none", "#4d4d4d"))


def _marks(ax: Any, x: np.ndarray, y: np.ndarray, marks: list[tuple[np.ndarray, str]]) -> None:
    for (mask, label), (marker, face, edge) in zip(marks, _MARK_STYLES, strict=False):
        if mask.any():
            style = {"c": face} if edge is None else {"facecolors": face, "edgecolors": edge}
            ax.scatter(x[mask], y[mask], marker=marker, s=26, linewidths=0.9, zorder=4, label=label, **style)


def _faces(beliefs: np.ndarray, weights: np.ndarray, m: int, n_faces: int = 3) -> list[tuple[int, int, int]]:
    """The faces ``(new, d1, d2)`` of the simplex to draw: for ``m = 3`` the simplex itself; else the pairs of
    degraded states carrying the most reachable probability (``weights``-weighted belief mass)."""
    if m == 3:
        return [(0, 1, 2)]
    mass = weights @ beliefs
    pairs = [(i, j) for i in range(1, m) for j in range(i + 1, m)]
    pairs.sort(key=lambda p: -(mass[p[0]] + mass[p[1]]))
    return [(0, i, j) for i, j in pairs[:n_faces]]


#: A reachable belief is drawn on a face when at least this share of its mass lies on the face's states.
ON_FACE = 0.99


def _ternary(ax: Any, policy: Any, face: tuple[int, int, int], beliefs: np.ndarray, size: np.ndarray, rule: Any,
             thr: list[float], marks: list[tuple[np.ndarray, str]], res: int) -> set[int]:
    """One face of the belief simplex as a ternary plot: action regions (exact on the face), the rule's
    threshold lines and the reachable beliefs lying on the face (renormalised to it)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.tri import Triangulation

    m = policy.pomdp.m
    names = policy.problem.alive
    sub = _simplex_grid(3, res)
    G = np.zeros((len(sub), m))
    G[:, list(face)] = sub
    gx, gy = _tern(sub)
    tri = Triangulation(gx, gy)
    cent = G[tri.triangles].mean(axis=1)  # each triangle takes the action at its centre
    act = policy.actions[policy.best_plan(cent)]
    ax.tripcolor(tri, facecolors=act.astype(float), cmap=ListedColormap(COLOURS), vmin=-0.5, vmax=3.5)
    if rule is not None:
        score = G @ rule._ind
        for t in thr:
            if score.min() < t < score.max():
                ax.tricontour(tri, score, levels=[t], colors="#2166ac", linestyles="--", linewidths=1.5)
    on = beliefs[:, list(face)].sum(axis=1) >= ON_FACE
    Bf = beliefs[on][:, list(face)]
    Bf = Bf / Bf.sum(axis=1, keepdims=True)
    px, py = _tern(Bf)
    ax.scatter(px, py, s=size[on], c="k", alpha=0.5, lw=0, zorder=3)
    _marks(ax, px, py, [(mk[on], lab) for mk, lab in marks])
    h = math.sqrt(3.0) / 2.0
    ax.plot([0, 1, 0.5, 0], [0, 0, h, 0], color="k", lw=1)
    for (cx, cy), k, al in (((0, 0), face[0], "right"), ((1, 0), face[1], "left"), ((0.5, h), face[2], "center")):
        ax.text(cx, cy + (0.03 if cy > 0 else -0.06), names[k], ha=al)
    if m > 3:
        ax.set_title(f"P({names[face[0]]}) + P({names[face[1]]}) + P({names[face[2]]}) = 1", fontsize=9, pad=16)
    ax.set_aspect("equal")
    ax.set_axis_off()
    return {int(a) for a in np.unique(act)}


def plot_belief_space(policy: Any, path: str | Path, *, beliefs: np.ndarray, weights: np.ndarray,
                      rule: Any | None = None, marks: list[tuple[np.ndarray, str]] = (), res: int = 160) -> Path:
    """Draw the action regions of ``policy`` in belief space into the PNG ``path`` (module docstring).

    ``beliefs (n, m)``/``weights (n,)`` are reachable decision beliefs; ``marks`` are ``(mask (n,) bool,
    label)`` pairs of beliefs at which a heuristic acts (up to three: crosses, squares, triangles);
    ``rule`` a :class:`~cbm_pomdp.policies.plain_rule.BeliefRule` whose thresholds are drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from cbm_pomdp.policies.explain import ACTION_NAMES

    names = policy.problem.alive
    m = policy.pomdp.m
    faces = _faces(beliefs, weights, m) if m >= 3 else []
    nf = max(len(faces), 1)
    fig = Figure(figsize=(7.2 if nf == 1 else 4.2 * nf, 5.8 if m >= 3 else 3.2))
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, nf, k + 1) for k in range(nf)]
    size = 12.0 + 300.0 * np.sqrt(weights / max(float(weights.max()), 1e-300)) if len(weights) else np.zeros(0)
    thr = [] if rule is None else [t for t in (rule.t_high, rule.t_mid) if math.isfinite(t) and 0 < t <= 1]
    used: set[int] = set()
    ax = axes[0]
    if m == 1:
        a = int(policy.act(np.ones(1)))
        ax.text(0.5, 0.5, f"one non-failed state: the policy always takes '{ACTION_NAMES[a]}'", ha="center")
        ax.set_axis_off()
    elif m == 2:
        G = _simplex_grid(2, res * 4)
        act = policy.actions[policy.best_plan(G)]
        x = G[:, 1]
        edges = np.r_[0, np.flatnonzero(np.diff(act)) + 1, len(act)]
        for s0, s1 in zip(edges[:-1], edges[1:], strict=True):
            ax.axvspan(x[s0], x[min(s1, len(x) - 1)], color=COLOURS[act[s0]], lw=0)
            used.add(int(act[s0]))
        ax.scatter(beliefs[:, 1], np.full(len(beliefs), 0.5), s=size, c="k", alpha=0.5, lw=0, zorder=3)
        _marks(ax, beliefs[:, 1], np.full(len(beliefs), 0.5), marks)
        if rule is not None and rule._ind[1] == 1.0 and rule._ind[0] == 0.0:
            for t in thr:
                ax.axvline(t, color="#2166ac", ls="--", lw=1.5)
        ax.set_xlim(0, 1)
        ax.set_yticks([])
        ax.set_xlabel(f"P({names[1]}) (decision belief; P({names[0]}) = 1 - P({names[1]}))")
    else:
        for axk, face in zip(axes, faces, strict=True):
            used |= _ternary(axk, policy, face, beliefs, size, rule, thr, marks, res)
    handles = [Patch(color=COLOURS[a], label=f"optimal: {ACTION_NAMES[a]}") for a in sorted(used)]
    if thr:
        s_names = " or ".join(policy.problem.alive[i] for i in rule.states)
        acts = [(rule.t_high, rule.high), (rule.t_mid, rule.mid)]
        what = "; ".join(f"{ACTION_NAMES[a]} at P({s_names}) >= {t:.3g}" for t, a in acts if t in thr)
        handles.append(Line2D([], [], color="#2166ac", ls="--", label=f"plain rule: {what}"))
    h2, _ = ax.get_legend_handles_labels()
    if nf > 1:  # side-by-side faces: one legend under them
        fig.tight_layout(rect=(0, 0.12, 1, 1))
        fig.legend(handles=handles + h2, loc="lower center", ncol=min(4, len(handles) + len(h2)), fontsize=8)
    else:
        ax.legend(handles=handles + h2, loc="upper right", fontsize=8, framealpha=0.9)
        fig.tight_layout()
    p = Path(path)
    fig.savefig(p, format="png", dpi=110)
    return p


# ---------------------------------------------------------------------- the sections
def _table_display(table: pd.DataFrame, states: tuple[str, ...]) -> pd.DataFrame:
    shown = table.sort_values(["depth", "prob"], ascending=[True, False]).groupby("depth").head(8)
    shown = shown.head(SHOWN_ROWS)
    cols = ["node", "depth", "path", "prob", *(f"P({s})" for s in states), "action"]
    out = shown[cols].copy()
    out["path"] = out["path"].str.replace("|", " ", regex=False)  # a bin label's "|" would split a Markdown cell
    for c in cols[3:-1]:
        out[c] = out[c].map(lambda x: f"{x:.3g}")
    return out


def _fsc_display(fsc: pd.DataFrame, states: tuple[str, ...]) -> pd.DataFrame:
    """The controller grouped: per node and (action, next node), the labels that lead there."""
    rows = []
    for (node, action, nxt), g in fsc.groupby(["node", "action", "next"], sort=True):
        labs = [str(x).replace("|", " ") for x in g.sort_values("prob", ascending=False)["label"]]
        shown = ", ".join(labs[:6]) + (f" (+{len(labs) - 6} more)" if len(labs) > 6 else "")
        first = g.iloc[0]
        belief = ", ".join(f"{s} {first[f'P({s})']:.3g}" for s in states)
        rows.append({"node": int(node), "belief": belief, "labels": shown, "prob": float(g["prob"].sum()),
                     "action": action, "next": "replaced" if nxt < 0 else int(nxt)})
    out = pd.DataFrame(rows).sort_values(["node", "prob"], ascending=[True, False])
    out["prob"] = out["prob"].map(lambda x: f"{x:.3g}")
    return out


def explain_sections(policy: Any, *, depth: int = 6, figure_dir: str | Path, case: Any | None = None,
                     explanation: Explanation | None = None) -> list[ReportSection]:
    """The report sections of the policy explained (decision table, controller, rule, pictures).

    ``figure_dir`` receives the PNG; ``case`` (optional) gives the labels' meaning and the Monte Carlo
    check (:func:`explain_policy`); a ready ``explanation`` is used as it is."""
    ex = explanation if explanation is not None else explain_policy(policy, depth=depth, case=case)
    states = policy.problem.alive
    d = ex.distance
    ev = ex.depths
    lines = [
        f"The optimal policy ({policy.name}, cost rate {policy.rate:.6g} per step) acts on its belief over "
        f"the non-failed states ({', '.join(states)}), updated by every label and inspection result.",
        "",
        f"**The plain rule.** {ex.rule.describe()} It takes the policy's action on "
        f"{100 * d.agreement:.3f} % of the policy's decisions (weighted by how often a cycle meets them).",
        "",
        *[f"- {s}" for s in ex.distance_lines()],
        "",
        f"**Decision table.** The beliefs reachable from a new component within {ex.depth} steps, one row per "
        f"belief and step (label sequences that lead to the same belief are merged); `prob` is the probability "
        f"that a cycle is at that belief at that step's decision. The report shows the most probable rows of "
        f"each step ({len(ex.table)} rows in the table file).",
    ]
    if ev["dropped"].sum() > 0:
        lines.append(f"Beliefs reached with probability below 1e-6 are not listed (total "
                     f"{ev['dropped'].sum():.2g}).")
    sections = [ReportSection(
        "The optimal policy, explained", "\n".join(lines),
        tables={"explain_decision_table": ex.table, "explain_depths": ex.depths,
                "explain_rule": pd.DataFrame([{k: v for k, v in d.to_dict().items() if not isinstance(v, dict)}])},
        display={"explain_decision_table": _table_display(ex.table, states)},
        captions={"explain_decision_table": "Decision table (most probable beliefs per step)",
                  "explain_depths": "Per step: probability of reaching its decision, of failing, of a replacement, "
                                    "of a defect found, and the probability left out",
                  "explain_rule": "The plain rule against the optimal policy (cost rates per step)"},
    )]
    if ex.fsc is not None:
        k = int(ex.fsc["node"].nunique())
        sections.append(ReportSection(
            "The policy as a finite-state controller",
            f"The beliefs the policy reaches close under the updates: {k} controller nodes (node 0: a new "
            "component). A technician runs it as a table: in node `node`, after label `label`, take `action` "
            "and go to `next` (-1: the component was replaced; after an inspection, `next` is the node of a "
            "clean report, a defect found is replaced).",
            tables={"explain_fsc": ex.fsc}, display={"explain_fsc": _fsc_display(ex.fsc, states)},
            captions={"explain_fsc": "Finite-state controller: in a node, the labels that lead to each action and "
                                     "next node, with their total probability (the file has one row per label)"},
        ))
    else:
        sections[0] = ReportSection(sections[0].title, sections[0].markdown + "\n\nThe reachable beliefs do not "
                                    "close within 2,000 nodes: the policy is not shown as a finite-state controller.",
                                    tables=sections[0].tables, display=sections[0].display,
                                    captions=sections[0].captions)
    fig_dir = Path(figure_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    cols = [f"P({s})" for s in states]
    B = ex.table[cols].to_numpy(dtype=float)
    w = ex.table["prob"].to_numpy(dtype=float)
    marks, notes = [], []
    obs = policy.obs
    if ex.label_states is not None and obs.kind in ("bins", "argmax"):
        sym_names = list(obs.labels)
        sym = np.array([sym_names.index(x) for x in ex.table["label"]], dtype=np.int64)
        group = sym // obs.n_bins if obs.kind == "bins" else sym
        marks.append((np.asarray(ex.label_states)[group] > 0, "CBR0 replaces (alarm label)"))
        notes.append("crosses the reachable beliefs at which CBR0 replaces (the step's label stands for a degraded "
                     "state)")
    if ex.tbr_tau is not None and ex.tbr_tau <= ex.depth:
        marks.append(((ex.table["depth"] == ex.tbr_tau).to_numpy(), f"TBR(tau={ex.tbr_tau}) replaces (age)"))
        notes.append(f"squares the beliefs at step {ex.tbr_tau}, where the best age replacement TBR(tau="
                     f"{ex.tbr_tau}) replaces whatever it saw")
    fig = plot_belief_space(policy, fig_dir / "explain_belief_space.png", beliefs=B, weights=w, rule=ex.rule,
                            marks=marks)
    m = len(states)
    what = ("the action along the belief line" if m == 2 else "a ternary plot: each corner is certainty of its "
            "state, each point a belief" if m == 3 else "ternary plots of the faces 'new + two degraded states' "
            "of the belief simplex that carry the most reachable probability (the other states at probability "
            "0; a reachable belief is drawn on a face when 99 % of its mass lies there)")
    cap = (f"Belief space, {what}: colours are the optimal policy's action; dots the beliefs reachable within "
           f"{ex.depth} steps (area ~ probability); dashed lines the plain rule's thresholds P(S) = t with S = "
           f"{{{', '.join(states[k] for k in ex.rule.states)}}}")
    for note in notes:
        cap += "; " + note
    cap += (". CBR1/CBR2 compare the label's posterior with eta, not the belief, so their thresholds have no line "
            "in belief space and none is drawn")
    sections.append(ReportSection("The policy in belief space", cap + ".", figures={"explain_belief_space": fig},
                                  captions={"explain_belief_space": "Action regions in belief space"}))
    return sections
