"""The stages of :func:`analysis.studies.reproduce.reproduce` (internal; the public API is in that module).

Each stage is a function ``stage(run)`` that reads and fills the mutable working state :class:`Run`.
Upstream stages are called through their Python APIs: :func:`simulator.simulate`,
:func:`diagnostics.train.fit`, :func:`diagnostics.predict.diagnose`, :mod:`cbm_pomdp` (exact and
Monte Carlo evaluation, optimisation, POMDP and LP solvers). Report assembly (the sections' text
and tables) is in :mod:`analysis.studies.reproduce_report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.output import figures as plots
from analysis.reports.policy import PolicyEntry, PolicyReport, evaluate_policies, excess_table, policy_report
from analysis.studies.paper import PAPER_TABLE3
from cbm_common import spawn
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_pomdp import CBR1, CBR2, TBI, TBR, CBMProblem, PosteriorBank, SolveResult, evaluate, solve
from cbm_pomdp.solvers.info_bounds import inspection_only
from diagnostics.calibration import calibration_report
from diagnostics.ingest import Recordings, encode_labels
from diagnostics.modeldir import save_model
from diagnostics.predict import write_diagnosis
from diagnostics.train import TrainConfig, fit
from simulator.config import Operation
from simulator.dataset import simulate

__all__ = ["STAGES", "Run"]

# seed children, one per random stage (so that changing one stage's size leaves the others alone)
_FIELDS = ("cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective")
_SEEDS = ("sim_train", "sim_test", "sim_bank", "train", "post_test", "post_bank", "mc", "pomdp")


@dataclass(eq=False)
class Run:
    """Working state of one reproduce run (filled stage by stage)."""

    problem: CBMProblem
    config: Any
    seed: int
    out: Path
    scratch: Path
    progress: bool = True
    bank: PosteriorBank | None = None
    test_bank: PosteriorBank | None = None
    model: Any = None
    datasets: dict[str, Any] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Path] = field(default_factory=dict)
    datasets_info: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    report: PolicyReport | None = None
    grid: SolveResult | None = None
    grid_policy_mc: pd.Series | None = None  # its row of cbm_pomdp.evaluate(..., "mc")
    no_diagnostics: SolveResult | None = None

    def seed_of(self, what: str) -> int:
        child = spawn(self.seed, len(_SEEDS))[_SEEDS.index(what)]
        return int(child.generate_state(1, np.uint32)[0])


# ---------------------------------------------------------------------- 1. simulate
def as_recordings(sb: Any, source: str) -> Any:
    """A simulator signal bank as :class:`diagnostics.ingest.Recordings` (labels encoded, defect ids kept)."""

    meta = sb.meta.reset_index(drop=True)
    return Recordings(sb.signals, sb.fs_hz, encode_labels(sb.labels), meta["defect_id"].to_numpy(dtype=np.int64),
                      meta, source)


def stage_simulate(run: Run) -> None:

    cfg = run.config
    op = Operation() if cfg.duration_s is None else Operation(duration_s=cfg.duration_s)
    common = {"operation": op, "progress": run.progress}
    if cfg.n_train is None:
        train = simulate("paper-train", seed=run.seed_of("sim_train"), **common)
    else:
        train = simulate("random", n=cfg.n_train, signals_per_defect=3, seed=run.seed_of("sim_train"), **common)
    if cfg.n_test is None:
        test = simulate("paper-test", seed=run.seed_of("sim_test"), **common)
    else:
        test = simulate("random", n=cfg.n_test, signals_per_defect=1, seed=run.seed_of("sim_test"), **common)
    bank = simulate("random", n=cfg.n_bank, signals_per_defect=cfg.signals_per_defect,
                    seed=run.seed_of("sim_bank"), **common)
    names = {"train": "paper-train" if cfg.n_train is None else f"random (n={cfg.n_train})",
             "test": "paper-test" if cfg.n_test is None else f"random (n={cfg.n_test})",
             "bank": f"random (n={cfg.n_bank}, {cfg.signals_per_defect} signals per defect)"}
    for key, sb in (("train", train), ("test", test), ("bank", bank)):
        run.datasets[key] = as_recordings(sb, names[key])
    run.datasets_info = {
        k: {"protocol": names[k], "signals": int(run.datasets[k].n), "fs_hz": float(run.datasets[k].fs_hz),
            "duration_s": float(run.datasets[k].signals.shape[2] / run.datasets[k].fs_hz)}
        for k in names
    }


# ---------------------------------------------------------------------- 2. train
def stage_train(run: Run) -> None:

    cfg = run.config
    # one torch thread: deterministic for any core count, and much faster than 2 contended threads
    tcfg = TrainConfig(seed=run.seed_of("train"), max_epochs=cfg.max_epochs, patience=cfg.patience, device="cpu",
                       n_threads=1)
    run.model = fit(run.datasets["train"], tcfg)
    save_model(run.model, run.out / "model")
    m = run.model.metrics
    run.training = {k: m.get(k) for k in ("n_train", "n_val", "best_epoch", "epochs_run", "train_wall_time_s")}


# ---------------------------------------------------------------------- 3. diagnose
def stage_diagnose(run: Run) -> None:

    k = run.config.mc_passes
    (run.out / "data").mkdir(exist_ok=True)
    frames = {}
    for key, seed_key, fname in (("test", "post_test", "test_bank.parquet"), ("bank", "post_bank", "bank.parquet")):
        frame = write_diagnosis(run.model, run.datasets[key], run.out / "data" / fname, k=k,
                                seed=run.seed_of(seed_key), device="cpu")
        frames[key] = frame
    run.test_bank = PosteriorBank.from_frame(frames["test"], source=f"test set ({run.datasets['test'].source})")
    run.bank = PosteriorBank.from_frame(frames["bank"], source=f"held-out set ({run.datasets['bank'].source})")
    rows = []
    for key, bank in (("test", run.test_bank), ("bank", run.bank)):
        rep = calibration_report(bank.probs, bank.states)
        rec = np.diag(bank.confusion(normalize=True))
        row = {"dataset": "test set" if key == "test" else "decision bank", "n": bank.n}
        row.update({m: rep.get(m, math.nan) for m in ("accuracy", "nll", "brier", "ece")})
        row.update({f"recall_{s}": float(r) for s, r in zip(DIAGNOSTIC_LABELS, rec, strict=True)})
        rows.append(row)
    run.tables["diagnostics"] = pd.DataFrame(rows)


# ---------------------------------------------------------------------- 4. the policy report
def stage_report(run: Run) -> None:
    """Every policy optimised, evaluated and the POMDP solved by the machinery of ``cbm report``
    (:func:`analysis.reports.policy.policy_report`) on this run's bank, with the Monte Carlo and solver
    seeds of this run: one computation gives Table 3's rows, the POMDP optimum and the recommendation."""
    from cbm_pomdp import MaintenanceCase, ObservationSource

    cfg = run.config
    case = MaintenanceCase(run.problem, ObservationSource.from_config(run.problem, None, bank=run.bank), "paper")
    run.report = policy_report(case, mc_cycles=cfg.mc_cycles, seed=run.seed, mc_seed=run.seed_of("mc"),
                               pomdp_seed=run.seed_of("pomdp"), time_limit=cfg.time_limit,
                               rel_gap=cfg.rel_gap, progress=False)


# ---------------------------------------------------------------------- 5. the paper's parameters
def _paper_variants(opt: dict[str, Any]) -> list[PolicyEntry]:
    """The policies at the paper's parameters where they differ from the optimised ones."""

    rows = []
    for kind, cls, attr in (("TBR", TBR, "tau"), ("TBI", TBI, "tau"), ("CBR1", CBR1, "eta1"), ("CBR2", CBR2, "eta2")):
        paper = PAPER_TABLE3[kind]["param"]
        ours = getattr(opt[kind.lower()].policy, attr)
        if (ours != paper) if attr == "tau" else not math.isclose(ours, paper):
            rows.append(PolicyEntry(cls(int(paper)) if attr == "tau" else cls(paper), kind, "paper's parameter"))
    return rows


#: Table 3's rows, in the paper's order (each optimised family followed by its paper's parameter).
_TABLE3_ORDER = ("TBR", "TBI", "CBR0", "CBR1", "CBR2", "RTF", "Oracle", "POMDP")


def stage_paper(run: Run) -> None:
    """Table 3: the report's rows, and the policies at the paper's parameters (evaluated here, the only
    policies the report does not have), beside the paper's numbers; the tau curves continued to
    ``config.tau_max`` for the figure."""

    rep = run.report
    entries = _paper_variants(rep.optimised)
    variants = evaluate_policies(rep.case, entries, mc_cycles=run.config.mc_cycles, mc_seed=run.seed_of("mc"))
    rows = []
    for _, r in rep.policies.iterrows():
        if r["role"] == "baseline":
            continue
        pol = rep.optimised[r["kind"].lower()].policy if r["role"] == "optimised" else None
        rows.append(({**r.to_dict(), "exact_cost_rate": r["cost_per_step"]}, pol))
    rows += [(row, e.policy) for row, e in zip(variants, entries, strict=True)]
    rows.sort(key=lambda rp: (_TABLE3_ORDER.index(rp[0]["kind"]), rp[0]["role"] == "paper's parameter"))
    cols = (["policy", "kind", "role"] + [f"exact_{f}" for f in _FIELDS] + [f"mc_{f}" for f in _FIELDS]
            + ["mc_ci95_lo", "mc_ci95_hi", "mc_half_width", "mc_cycles"])
    t3 = pd.DataFrame([{**{c: r[c] for c in cols}, **_paper_fields(r["kind"], pol)} for r, pol in rows])
    t3["mc_cycles"] = t3["mc_cycles"].astype(int)
    run.tables["table3"] = t3
    curves_tau, curves_eta = [], []
    for kind in ("tbr", "tbi", "cbr1", "cbr2"):
        res = rep.optimised[kind]
        curve = res.curve.copy()
        if res.param == "tau":
            cls = type(res.policy)
            taus = list(range(int(curve["tau"].max()) + 1, run.config.tau_max + 1))
            if taus:
                more = evaluate(rep.case, [cls(t) for t in taus])[list(_FIELDS)]
                more.insert(0, "tau", taus)
                curve = pd.concat([curve, more], ignore_index=True)
        curve.insert(0, "policy", kind.upper())
        (curves_tau if res.param == "tau" else curves_eta).append(curve)
    run.tables["tau_curves"] = pd.concat(curves_tau, ignore_index=True)
    run.tables["eta_curves"] = pd.concat(curves_eta, ignore_index=True)


def _paper_fields(kind: str, pol: Any) -> dict[str, float]:
    """The paper's figures of a Table-3 row at the paper's own parameter (NaN for another parameter, and for
    the POMDP, whose figures the paper gives from another solver)."""
    ref = None if kind == "POMDP" else PAPER_TABLE3.get(kind)
    param = {"TBR": "tau", "TBI": "tau", "CBR1": "eta1", "CBR2": "eta2"}.get(kind)
    same = ref is not None and (param is None or math.isclose(float(getattr(pol, param)), float(ref["param"])))
    return {f"paper_{f}": (float(ref[f]) if same else math.nan) for f in _FIELDS}


# ---------------------------------------------------------------------- 6. bounds beyond the report
def stage_grid(run: Run) -> None:
    """The belief-grid LP lower bound on the report's POMDP (and its grid policy run as a controller),
    and the optimum with inspections only."""

    res = solve(run.report.policy.pomdp, "grid-lp", resolution=run.config.grid_resolution)
    run.grid = res
    if res.policy is not None:  # the grid policy as a controller: an achievable cost
        run.grid_policy_mc = evaluate(run.report.case, res.policy, "mc", cycles=run.config.mc_cycles,
                                      seed=run.seed_of("mc")).iloc[0]
    run.no_diagnostics = inspection_only(run.problem)


def _bounds_table(run: Run) -> pd.DataFrame:
    t3 = run.tables["table3"]
    oracle = t3.loc[t3["kind"] == "Oracle"].iloc[0]
    rows = [{"quantity": "oracle (perfect information)", "method": "exact", "value": oracle["exact_cost_rate"],
             "lower": oracle["exact_cost_rate"], "upper": oracle["exact_cost_rate"], "status": "exact",
             "seconds": math.nan}]
    for res, label in ((run.report.solve, "POMDP optimum (point-based)"),
                       (run.grid, "belief-grid LP lower bound"),
                       (run.no_diagnostics, "no diagnostics (inspections only, optimal)")):
        if res is None:
            continue
        rows.append({"quantity": label, "method": res.method, "value": float(res.value), "lower": float(res.lower),
                     "upper": float(res.upper), "status": res.status.value, "seconds": float(res.wall_time_s)})
    mc = run.grid_policy_mc
    if mc is not None:
        rows.append({"quantity": "grid policy as a controller (Monte Carlo, 95 % CI)", "method": "mc",
                     "value": float(mc["cost_rate"]), "lower": float(mc["cost_rate_lo"]),
                     "upper": float(mc["cost_rate_hi"]), "status": "estimate",
                     "seconds": math.nan})
    heur = t3.loc[t3["role"].isin(["optimised", "no parameter"])]
    best = heur.loc[heur["exact_cost_rate"].idxmin()]
    rows.append({"quantity": f"best heuristic: {best['policy']}", "method": "exact", "value": best["exact_cost_rate"],
                 "lower": math.nan, "upper": math.nan, "status": "exact", "seconds": math.nan})
    return pd.DataFrame(rows)


def _excess_table(run: Run) -> pd.DataFrame:
    """Excess cost per step of every heuristic of Table 3 over the POMDP policy, split by cost kind
    (:func:`analysis.reports.policy.excess_table`: heuristics exact, the POMDP policy by Monte Carlo)."""
    t3 = run.tables["table3"]
    ref = t3.loc[t3["kind"] == "POMDP"]
    return excess_table(run.problem, t3.loc[~t3["kind"].isin(["POMDP", "Oracle", "RTF"])], ref.iloc[0])


def stage_tables(run: Run) -> None:
    run.tables["bounds"] = _bounds_table(run)
    run.tables["excess"] = _excess_table(run)


# ---------------------------------------------------------------------- 7. figures
def stage_figures(run: Run) -> None:

    fig = run.scratch / "figures"
    fig.mkdir(exist_ok=True)
    t3 = run.tables["table3"]
    b = run.tables["bounds"]
    bounds = {}
    for label, key in (("POMDP optimum", "POMDP optimum"), ("grid lower bound", "belief-grid"), ("oracle", "oracle")):
        hit = b.loc[b["quantity"].str.startswith(key)]
        if not hit.empty:
            bounds[label] = float(hit.iloc[0]["lower" if key == "belief-grid" else "value"])
    if run.test_bank is not None:
        tb = run.test_bank
        run.figures["confusion"] = plots.plot_confusion(tb.states, tb.probs, fig / "confusion.png")
        run.figures["posteriors"] = plots.plot_posterior_bars(run.test_bank.probs, run.test_bank.states,
                                                              fig / "posteriors.png")
    run.figures["cost_vs_eta"] = plots.plot_eta_curves(run.tables["eta_curves"], fig / "cost_vs_eta.png", bounds=bounds,
                                                        paper_eta=PAPER_TABLE3["CBR1"]["param"])
    run.figures["cost_vs_tau"] = plots.plot_tau_curves(
        run.tables["tau_curves"], fig / "cost_vs_tau.png",
        bounds={k: v for k, v in bounds.items() if k != "grid lower bound"},
    )
    # every row of Table 3, run-to-failure included: it is what no maintenance policy at all costs
    costs = pd.DataFrame({"policy": t3["policy"], "exact": t3["exact_cost_rate"], "mc": t3["mc_cost_rate"],
                          "mc_lo": t3["mc_ci95_lo"], "mc_hi": t3["mc_ci95_hi"]})
    run.figures["policy_costs"] = plots.plot_policy_costs(
        costs, fig / "policy_costs.png", bounds={k: v for k, v in bounds.items() if k != "POMDP optimum"})
    if not run.tables["excess"].empty:
        run.figures["excess"] = plots.plot_excess(run.tables["excess"], fig / "excess.png")


STAGES = (
    ("simulate vibration datasets", stage_simulate),
    ("train the CNN", stage_train),
    ("diagnose (MC dropout posteriors)", stage_diagnose),
    ("optimise, evaluate (exact and Monte Carlo) and solve the POMDP: the policy report", stage_report),
    ("Table 3 at the paper's parameters", stage_paper),
    ("grid LP lower bound and information bounds", stage_grid),
    ("tables", stage_tables),
    ("figures", stage_figures),
)
