"""``cbm evaluate``: the CLI contract (formats, keys, defaults) and every bad-input path."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import tomli_w
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.model import CBMProblem
from cbm_pomdp.observe.bank import default_bank, synthetic_bank

from ._cli import one_line_error as _one_line_error

runner = CliRunner()
KEYS = ["policy", "method", "cost_rate", "ecc", "ecl", "inspections", "preventive", "corrective"]


def run(*args: str):
    return runner.invoke(app, ["evaluate", *args])


def test_default_table_lists_every_policy_and_names_the_bank():
    res = run()
    assert res.exit_code == 0, res.output
    for name in ("TBR(tau=4)", "TBI(tau=1)", "CBR0", "CBR1(eta1=0.4)", "CBR2(eta2=0.4)", "RTF", "Oracle"):
        assert name in res.stdout
    # The embedded bank comes from the diagnostics model; a synthetic one must be labelled as such.
    assert ("SYNTHETIC" in res.stdout) == default_bank().synthetic
    assert "5.6653" in res.stdout and "4.5000" in res.stdout and "6.3830" in res.stdout and "2.5000" in res.stdout


def test_a_synthetic_bank_is_labelled(tmp_path):
    bank = synthetic_bank(seed=3).write(tmp_path / "bank.parquet")
    res = run("--bank", str(bank), "--policy", "cbr0")
    assert res.exit_code == 0, res.output
    assert "SYNTHETIC" in res.stdout


def test_json_exact_reference_numbers():
    res = run("--policy", "tbr:tau=4", "--policy", "tbi:tau=1", "--policy", "rtf", "--policy", "oracle",
              "--format", "json")
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert [list(r) for r in rows] == [KEYS] * 4
    assert [r["cost_rate"] for r in rows] == pytest.approx([5.6653, 4.5, 6.3830, 2.5], abs=1e-4)
    tbr = rows[0]
    assert (tbr["ecl"], tbr["preventive"], tbr["corrective"]) == pytest.approx((3.7585, 0.7177, 0.2823), abs=1e-4)
    assert rows[1]["inspections"] == pytest.approx(4.0)
    assert all(r["method"] == "exact" for r in rows)


def test_json_mc_adds_cycles_and_interval():
    res = run("-p", "tbr:tau=4", "-p", "cbr2:eta=0.4", "--method", "mc", "--cycles", "200000", "--seed", "5",
              "--format", "json")
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    for r in rows:
        assert list(r) == [*KEYS, "cycles", "cost_rate_ci95"]
        assert r["cycles"] == 200000 and r["method"] == "mc"
        lo, hi = r["cost_rate_ci95"]
        assert lo < r["cost_rate"] < hi
    assert rows[0]["cost_rate_ci95"][0] <= 5.6653 <= rows[0]["cost_rate_ci95"][1]
    again = json.loads(run("-p", "tbr:tau=4", "-p", "cbr2:eta=0.4", "--method", "mc", "--cycles", "200000",
                           "--seed", "5", "--format", "json").stdout)
    assert again == rows


def test_csv_and_config_and_bank_files(tmp_path):
    cfg = tmp_path / "case.toml"
    cfg.write_text(tomli_w.dumps(CBMProblem.paper().replace(c_c=100.0).to_dict()))
    bank = synthetic_bank(seed=3).write(tmp_path / "bank.parquet")
    res = run("--config", str(cfg), "--bank", str(bank), "--persistent", "-p", "rtf", "-p", "cbr1:eta=0.4",
              "--format", "csv")
    assert res.exit_code == 0, res.output
    from io import StringIO

    df = pd.read_csv(StringIO(res.stdout))
    assert list(df.columns) == KEYS
    assert df["cost_rate"].iloc[0] == pytest.approx(100.0 / 7.833333, rel=1e-6)
    assert "defect-persistent" in res.stderr


def _bad_bank(tmp_path, edit) -> str:
    df = synthetic_bank(n_defects=2, rows_per_defect=3, n_healthy=5, seed=1).to_frame()
    path = tmp_path / "bad.csv"
    edit(df).to_csv(path, index=False)
    return str(path)


def _bad_config(tmp_path, data) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    return str(path)


P = CBMProblem.paper().transition.tolist()


@pytest.mark.parametrize(
    "make,needles",
    [
        (lambda t: ["-p", "tbr:tau=4", "--config", _bad_config(t, {"model": {"transition": [r[:] for r in P[:4]]
                                                                                        + [[0, 0, 0, 0, 0.9]]}})],
         ["model.transition[F]"]),
        (lambda t: ["-p", "rtf", "--config", _bad_config(t, {"model": {"transition": P[:3] + [[0, 0, 0, 1, 0]]
                                                                                  + P[4:]}})],
         ["model.transition[B]", "no path to a failed state"]),
        (lambda t: ["-p", "rtf", "--config", _bad_config(t, {"model": {"states": ["a", "b"], "failed": ["b"],
                                                                       "transition": [[0.9, 0.1], [0.5, 0.5]]}})],
         ["model.transition[b][b]", "absorbing"]),
        (lambda t: ["-p", "rtf", "--config", _bad_config(t, {"model": {"transition": [[0.8, 0.1, 0.1, 0.05, 0.0]]
                                                                                  + P[1:]}})],
         ["model.transition[H]", "sum to 1", "0.8, 0.1, 0.1, 0.05"]),
        (lambda t: ["-p", "rtf", "--config", _bad_config(t, {"costs": {"preventive": -10.0}})],
         ["costs.preventive", "-10.0"]),
        (lambda t: ["-p", "nope"], ["--policy", "'nope'"]),
        (lambda t: ["-p", "cbr1:eta=1.5"], ["--policy", "cbr1:eta=1.5"]),
        (lambda t: ["-p", "cbr2:eta=0"], ["--policy", "cbr2:eta=0"]),
        (lambda t: ["-p", "tbr:tau=0"], ["--policy", "tbr:tau=0"]),
        (lambda t: ["-p", "tbi:tau=-1"], ["--policy", "tbi:tau=-1"]),
        (lambda t: ["--bank", _bad_bank(t, lambda d: d.rename(columns={"p_I": "p_X"}))], ["bank.p_I", "missing"]),
        (lambda t: ["--bank", _bad_bank(t, lambda d: d.assign(p_H=np.where(d.index == 2, np.nan, d.p_H)))],
         ["bank.p_H[row 2]", "(got nan)"]),
        (lambda t: ["--bank", _bad_bank(t, lambda d: d.assign(p_H=d.p_H + 0.2))], ["bank.p[row 0]", "sum"]),
        (lambda t: ["--bank", _bad_bank(t, lambda d: d.assign(state=d.state.replace("B", "X")))],
         ["bank.state", "'X'"]),
        (lambda t: ["--bank", str(t / "missing.csv")], ["--bank", "missing.csv"]),
        (lambda t: ["--config", str(t / "missing.toml")], ["--config", "missing.toml"]),
        (lambda t: ["--method", "guess"], ["--method", "guess"]),
        (lambda t: ["--method", "mc", "--cycles", "1"], ["--cycles", "1"]),
        (lambda t: ["--cycles", "1000"], ["--cycles", "only applies"]),
        (lambda t: ["--persistent", "--bank", _bad_bank(t, lambda d: d.drop(columns="defect_id"))],
         ["bank.defect_id"]),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, make, needles):
    _one_line_error(run(*make(tmp_path)), *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["bad.csv"], ["bad.toml"])  # nothing written


def test_evaluate_asks_for_progress_on_the_searches_and_the_policies(tmp_path, monkeypatch):
    """Without --policy a general config's TBR/TBI taus are searched and every policy evaluated: both ask for a
    bar (shown on a terminal only), so a long run is not silent."""
    from cbm_pomdp.case import example_text

    from ._cli import spy_progress

    asked = spy_progress(monkeypatch)
    cfg = tmp_path / "pump.toml"
    cfg.write_text(example_text("pump"))
    res = run("--config", str(cfg))
    assert res.exit_code == 0, res.output
    assert ("optimising TBR tau", True) in asked and ("optimising TBI tau", True) in asked
    assert ("evaluating", True) in asked

