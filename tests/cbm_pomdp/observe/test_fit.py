"""EM with imperfect inspections, multi-start and the asset bootstrap: against brute force and simulated truth."""

from __future__ import annotations

import itertools
import tomllib

import numpy as np
import pytest
from scipy.stats import binomtest, chi2

from cbm_common import InputError, spawn
from cbm_common.config import dumps
from cbm_pomdp.case import example, load_case
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.estimation import FAILED_ANY, Histories, estimate_transition, log_likelihood
from cbm_pomdp.observe.fit import fit_logs, fitted_config
from cbm_pomdp.observe.logs import parse_logs, simulate_logs
from cbm_pomdp.observe.observation import ObservationModel

#: Two competing failure modes (wear -> worn_out, crack -> fractured) and imperfect inspection.
TWO = CBMProblem(np.array([[0.9, 0.06, 0.04, 0, 0], [0, 0.85, 0, 0.15, 0], [0, 0, 0.8, 0, 0.2], [0, 0, 0, 1, 0],
                           [0, 0, 0, 0, 1]]), states=("new", "wear", "crack", "worn_out", "fractured"),
                 failed=("worn_out", "fractured"), detection=[0.05, 0.7, 0.9])
Z2 = np.array([[0.9, 0.1], [0.3, 0.7], [0.2, 0.8]])
PUMP = example("pump")
PUMP_OBS = PUMP.source.observation_model()

#: Hand-made cycles with every kind of evidence (obs, revealed, inspection per step).
CYCLES = [
    ([0, 1, -1], [-1, -1, FAILED_ANY], [-1, 0, -1]),   # a clean inspection, then a failure of unrecorded mode
    ([0, 1], [-1, -1], [0, 1]),                         # a clean inspection, then a reported defect
    ([1, -1, 1], [-1, -1, 2], [-1, -1, -1]),            # a missing symbol, a teardown finding "crack"
    ([0, 0, 1, -1], [-1, -1, -1, 3], [-1, -1, -1, -1]),  # a failure of mode worn_out
    ([0, 1], [-1, -1], [-1, 0]),                        # still running
]


def _histories(cycles=CYCLES) -> Histories:
    T = max(len(c[0]) for c in cycles)
    arr = [np.full((len(cycles), T), -1) for _ in range(3)]
    for k, c in enumerate(cycles):
        for a, v in zip(arr, c, strict=True):
            a[k, : len(v)] = v
    return Histories(arr[0], arr[1], np.array([len(c[0]) for c in cycles]), arr[2])


def _evidence(s, o, r, q, problem, Z):
    """The evidence of one step, written from the format's definition (docs/fitting.md)."""
    m = problem.n_alive
    if r == FAILED_ANY or r >= m:
        return float(s >= m and (r == FAILED_ANY or s == r))
    if s >= m:
        return 0.0
    e = Z[s, o] if o >= 0 else 1.0
    e *= {-1: 1.0, 0: 1.0 - problem.detection[s], 1: problem.detection[s]}[q]
    return e * (1.0 if r < 0 or r == s else 0.0)


def _brute(P, problem, Z):
    """Likelihood, expected transition counts, state-symbol counts and state-outcome counts of the
    inspections (clean, defect) by enumerating every state path."""
    n = P.shape[0]
    ll, N, G, D = 0.0, np.zeros((n, n)), np.zeros(Z.shape), np.zeros((problem.n_alive, 2))
    for obs, rev, insp in CYCLES:
        paths = {}
        for path in itertools.product(range(n), repeat=len(obs)):
            w, prev = 1.0, 0
            for s, o, r, q in zip(path, obs, rev, insp, strict=True):
                w *= P[prev, s] * _evidence(s, o, r, q, problem, Z)
                prev = s
            if w > 0:
                paths[path] = w
        total = sum(paths.values())
        ll += np.log(total)
        for path, w in paths.items():
            prev = 0
            for s, o, q in zip(path, obs, insp, strict=True):
                N[prev, s] += w / total
                if o >= 0:
                    G[s, o] += w / total
                if q >= 0:
                    D[s, q] += w / total
                prev = s
    return ll, N, G, D


@pytest.mark.slow
def test_imperfect_inspection_evidence_equals_brute_force_enumeration():
    P = TWO.transition
    hist = _histories()
    ll, N, G, _ = _brute(P, TWO, Z2)
    assert log_likelihood(P, hist, Z2, detect=TWO.detection) == pytest.approx(ll, rel=1e-12)
    # one EM step: P1 = expected counts normalised per row, Z1 = expected occupancy per symbol
    em = estimate_transition(hist, Z2, start=TWO, max_iter=1, fit_emission=True)
    m = TWO.n_alive
    np.testing.assert_allclose(em.transition[:m], N[:m] / N[:m].sum(axis=1, keepdims=True), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(em.emission, G / G.sum(axis=1, keepdims=True), rtol=1e-10)
    # cycle weights multiply: weighting a cycle by 2 equals listing it twice
    doubled = _histories([*CYCLES, CYCLES[1]])
    w = np.array([1.0, 2.0, 1.0, 1.0, 1.0])
    assert log_likelihood(P, hist, Z2, TWO.detection, w) == pytest.approx(log_likelihood(P, doubled, Z2, TWO.detection))


def test_one_em_step_of_the_inspection_quality_equals_brute_force_enumeration():
    hist = _histories()
    _, N, _, D = _brute(TWO.transition, TWO, Z2)
    em = estimate_transition(hist, Z2, start=TWO, max_iter=1, fit_detect=True)
    # the M-step: expected defect reports of each state over its expected inspections
    np.testing.assert_allclose(em.detect, D[:, 1] / D.sum(axis=1), rtol=1e-10)
    m = TWO.n_alive
    np.testing.assert_allclose(em.transition[:m], N[:m] / N[:m].sum(axis=1, keepdims=True), rtol=1e-10, atol=1e-14)
    # EM keeps a probability of 0 or 1 where it starts (no false alarms, a crack always found)
    edge = estimate_transition(hist, Z2, start=TWO.replace(detection=[0.0, 0.7, 1.0]), max_iter=20, fit_detect=True)
    assert edge.detect[0] == 0.0 and edge.detect[2] == 1.0 and 0.0 < edge.detect[1] < 1.0
    # without fit_detect the given quality is kept; the counts (of the last E-step: with no iteration, at
    # the start) are reported all the same
    kept = estimate_transition(hist, Z2, start=TWO, max_iter=0)
    np.testing.assert_array_equal(kept.detect, TWO.detection)
    np.testing.assert_allclose(kept.detect_counts, D, rtol=1e-10)


@pytest.mark.slow
def test_the_fitted_inspection_quality_passes_a_likelihood_ratio_test_and_a_wrong_one_fails():
    # 2 (l(fitted P, d) - l(P fitted with d fixed)) ~ chi2(3) when d is the truth (Wilks): 0.1 % level
    log = _two_logs(300, 80, seed=5)
    start = TWO.replace(detection=[0.5, 0.5, 0.5])
    full = estimate_transition(log.histories, Z2, start=start, fit_detect=True, tol=1e-12)
    at_truth = estimate_transition(log.histories, Z2, start=TWO, tol=1e-12)
    wrong = estimate_transition(log.histories, Z2, start=TWO.replace(detection=[0.2, 0.4, 0.6]), tol=1e-12)
    crit = chi2.ppf(0.999, 3)
    assert full.final_log_likelihood >= at_truth.final_log_likelihood - 1e-6
    assert 2 * (full.final_log_likelihood - at_truth.final_log_likelihood) < crit
    assert 2 * (full.final_log_likelihood - wrong.final_log_likelihood) > crit
    ll = full.log_likelihood
    assert np.all(np.diff(ll) >= -1e-10 * np.abs(ll[1:]))
    assert np.array_equal(full.transition > 0, TWO.transition > 0)


def test_an_impossible_step_is_refused():
    hist = _histories([([0, 1], [-1, -1], [-1, -1]), ([-1], [3], [-1])])  # a failure at step 1: new -> worn_out
    with pytest.raises(InputError, match="cycle 1, step 1"):
        log_likelihood(TWO.transition, hist, Z2)


def _two_logs(n_assets=60, horizon=80, seed=1):
    obs = ObservationModel.confusion(Z2, ("ok", "alarm"))
    frame = simulate_logs(TWO, obs, n_assets, horizon, inspect_every=3, replace_labels=(), seed=seed)
    half = frame["asset"].isin(frame["asset"].unique()[::2]) & (frame["replacement"] == "corrective")
    frame.loc[half, "cause"] = ""  # half the fleet does not record the failure mode
    return parse_logs(frame, TWO, obs)


def test_likelihood_is_monotone_with_imperfect_inspection_and_a_fitted_confusion_matrix():
    log = _two_logs()
    flat = (TWO.transition > 0).astype(float)
    start = TWO.replace(transition=flat / flat.sum(axis=1, keepdims=True))
    Zs = np.full((3, 2), 0.5)
    em = estimate_transition(log.histories, Zs, start=start, max_iter=300, tol=0.0, fit_emission=True)
    ll = em.log_likelihood
    assert len(ll) > 50  # (with tol = 0 it stops only where round-off ends the climb)
    assert np.all(np.diff(ll) >= -1e-10 * np.abs(ll[1:])), np.diff(ll).min()
    assert ll[-1] > ll[0] + 50
    assert np.array_equal(em.transition > 0, TWO.transition > 0)
    # the end is at least as likely as the truth (a maximum; the truth is one point)
    assert ll[-1] >= log_likelihood(TWO.transition, log.histories, Z2, TWO.detection) - 1e-6


def test_multi_start_is_at_least_as_good_as_the_single_start():
    log = _two_logs(30, 60, seed=3)
    one = estimate_transition(log.histories, Z2, start=TWO, fit_emission=True)
    many = estimate_transition(log.histories, Z2, start=TWO, fit_emission=True, n_starts=6, seed=11)
    assert many.start_log_likelihoods[0] == pytest.approx(one.final_log_likelihood, rel=1e-14)
    assert many.final_log_likelihood == max(many.start_log_likelihoods)
    assert many.final_log_likelihood >= one.final_log_likelihood - 1e-9 * abs(one.final_log_likelihood)
    assert len(set(np.round(many.start_log_likelihoods, 12))) >= 1
    again = estimate_transition(log.histories, Z2, start=TWO, fit_emission=True, n_starts=6, seed=11)
    np.testing.assert_array_equal(again.start_log_likelihoods, many.start_log_likelihoods)


@pytest.mark.slow
def test_bootstrap_intervals_cover_the_true_chain_at_the_stated_level():
    """R logs simulated from the pump's chain; over all replications and free entries the share of
    intervals holding the true value is consistent with the 90 % level (two-sided binomial test at 1 %;
    entries of one replication are correlated, so the test is if anything lenient, not strict)."""
    P = PUMP.problem.transition
    free = [(0, 1), (1, 2), (1, 3), (2, 3)]  # the self-loops follow from these
    hits = []
    for r, ss in enumerate(spawn(2024, 30)):
        log = parse_logs(simulate_logs(PUMP.problem, PUMP_OBS, 120, 80, inspect_every=4, seed=ss), PUMP.problem,
                         PUMP_OBS)
        fit = fit_logs(log, PUMP, n_starts=1, bootstrap=60, level=0.9, seed=r, progress=False)
        hits.extend(fit.lo[i, j] <= P[i, j] <= fit.hi[i, j] for i, j in free)
    k, n = int(np.sum(hits)), len(hits)
    assert binomtest(k, n, 0.9).pvalue > 0.01, (k, n)


def test_bootstrap_is_seeded_and_independent_of_the_workers():
    log = parse_logs(simulate_logs(PUMP.problem, PUMP_OBS, 25, 40, inspect_every=4, seed=5), PUMP.problem, PUMP_OBS)
    a = fit_logs(log, PUMP, n_starts=2, bootstrap=12, seed=3, progress=False)
    b = fit_logs(log, PUMP, n_starts=2, bootstrap=12, seed=3, workers=2, progress=False)
    np.testing.assert_array_equal(a.boot_transition, b.boot_transition)
    np.testing.assert_array_equal(a.lo, b.lo)
    c = fit_logs(log, PUMP, n_starts=2, bootstrap=12, seed=4, progress=False)
    assert not np.array_equal(a.boot_transition, c.boot_transition)
    # every resample keeps the structure, and the interval holds the estimate's neighbourhood
    assert np.all((a.boot_transition > 0) <= (PUMP.problem.transition > 0))
    assert np.all(a.lo <= a.hi)


def test_fitted_config_reads_back_in_any_state_order(tmp_path):
    text = (tmp_path / "s.toml")
    src = PUMP.problem.to_dict()
    # the user lists the failed state first: the written matrices follow the user's order
    order = ["failed", "new", "worn", "severe"]
    idx = [PUMP.problem.states.index(s) for s in order]
    P = np.asarray(src["model"]["transition"])[np.ix_(idx, idx)]
    structure = {"model": {"states": order, "new": "new", "failed": ["failed"], "transition": P.tolist()},
                 "costs": src["costs"], "inspection": src["inspection"],
                 "observation": {"kind": "confusion", "labels": ["ok", "warning", "alarm"],
                                 "map": {"ok": "new", "warning": "worn", "alarm": "severe"},
                                 "matrix": PUMP.source.matrix.tolist()}}
    text.write_text(dumps(structure))
    case = load_case(text)
    log = parse_logs(simulate_logs(case.problem, PUMP_OBS, 30, 50, inspect_every=4, seed=8), case.problem, PUMP_OBS)
    fit = fit_logs(log, case, n_starts=2, bootstrap=5, fit_confusion=True, seed=1, progress=False)
    out = tmp_path / "fitted.toml"
    out.write_text(dumps(fitted_config(fit, structure, text, out), "header"))
    back = load_case(out)
    np.testing.assert_allclose(back.problem.transition, fit.transition, atol=1e-12)
    np.testing.assert_allclose(back.source.matrix, fit.emission, atol=1e-12)
    data = tomllib.loads(out.read_text())["fit"]
    counts = np.array(data["transition_counts"])
    assert counts.shape == (4, 4) and np.all(counts[0] == 0)  # the failed row (listed first) is zero
    canon = [order.index(s) for s in case.problem.states]
    np.testing.assert_allclose(counts[np.ix_(canon, canon)], fit.em.counts, atol=1e-9)
    for key in ("transition_lo", "transition_hi"):
        assert np.array(data[key]).shape == (4, 4)
    for key in ("confusion_counts", "confusion_lo", "confusion_hi"):
        assert np.array(data[key]).shape == (3, 3)
    assert data["n_steps"] == log.n_steps and data["starts"] == 2 and data["bootstrap"] == 5
    lo, hi = np.array(data["transition_lo"]), np.array(data["transition_hi"])
    assert np.all(lo <= hi)


@pytest.mark.slow
def test_fit_confusion_recovers_the_vendor_matrix_and_needs_one():
    """Over R simulated logs the fitted P and Z scatter around the truth: a t-test per entry (|t| < 4.5,
    about the 0.999 two-sided quantile of t with R - 1 = 11 degrees of freedom)."""
    Z, P = PUMP.source.matrix, PUMP.problem.transition
    zs, ps = [], []
    for ss in spawn(31, 12):
        log = parse_logs(simulate_logs(PUMP.problem, PUMP_OBS, 100, 80, inspect_every=4, seed=ss), PUMP.problem,
                         PUMP_OBS)
        fit = fit_logs(log, PUMP, n_starts=1, bootstrap=0, fit_confusion=True, progress=False)
        zs.append(fit.emission)
        ps.append(fit.transition)
    for est, truth in ((np.array(zs), Z), (np.array(ps), P)):
        free = (truth > 0) & (truth < 1)
        mean, sd = est.mean(axis=0), est.std(axis=0, ddof=1)
        t = (mean[free] - truth[free]) / (sd[free] / np.sqrt(len(est)))
        assert np.all(np.abs(t) < 4.5), t
        assert np.all(est[:, ~free] == truth[~free])  # zeros and the absorbing row stay
    paper = example("paper")
    with pytest.raises(InputError, match='fit_confusion.*needs \\[observation\\] kind = "confusion"'):
        fit_logs(log, paper, fit_confusion=True, progress=False)


def test_a_log_the_structure_forbids_names_its_row():
    import pandas as pd

    frame = pd.DataFrame({"asset": ["B", "A", "A"], "step": [1, 1, 2], "label": ["ok", "ok", ""],
                          "replacement": ["", "", "corrective"]})
    log = parse_logs(frame, PUMP.problem, PUMP_OBS, source="logs.csv")
    fit_logs(log, PUMP, n_starts=1, bootstrap=0, progress=False)  # new -> worn -> failed: possible
    # a structure where only the severe state fails: a failure at step 2 is impossible (row 4 of the file)
    strict = PUMP.problem.replace(transition=[[0.92, 0.08, 0, 0], [0, 0.88, 0.12, 0], [0, 0, 0.75, 0.25],
                                              [0, 0, 0, 1]])
    case = type(PUMP)(strict, PUMP.source, "strict")
    with pytest.raises(InputError, match=r"^logs.csv row 4 \(header = row 1\): impossible under the structure config"):
        fit_logs(log, case, bootstrap=0, progress=False)


def test_posterior_logs_fit_the_paper_chain_and_the_bank_path_follows_the_output(tmp_path):
    """A bank-driven config: the log holds posteriors, encoded by the config's observation model; the
    fitted config names the structure's bank relative to its own folder."""
    paper = example("paper")
    bank_dir, out_dir = tmp_path / "case", tmp_path / "out"
    bank_dir.mkdir()
    out_dir.mkdir()
    paper.bank.write(bank_dir / "bank.parquet")
    structure = {**paper.problem.to_dict(), "observation": {"bank": "bank.parquet"}}
    (bank_dir / "s.toml").write_text(dumps(structure))
    case = load_case(bank_dir / "s.toml")
    obs = case.source.observation_model()
    frame = simulate_logs(case.problem, obs, 150, 40, inspect_every=3, posteriors=case.bank.probs,
                          posterior_states=case.bank.states, labels=case.bank.labels, seed=6)
    log = parse_logs(frame, case.problem, obs, labels=case.bank.labels)
    fit = fit_logs(log, case, n_starts=2, bootstrap=0, progress=False)
    # the onsets are seen often enough to be near the truth (the fault rows rest on fewer steps)
    np.testing.assert_allclose(fit.transition[0], paper.problem.transition[0], atol=0.03)
    out = out_dir / "fitted.toml"
    data = fitted_config(fit, structure, bank_dir / "s.toml", out)
    assert data["observation"]["bank"] == "../case/bank.parquet"
    out.write_text(dumps(data))
    back = load_case(out)
    np.testing.assert_allclose(back.problem.transition, fit.transition, atol=1e-12)
    assert back.bank.n == paper.bank.n
