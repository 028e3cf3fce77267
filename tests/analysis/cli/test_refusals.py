"""What the commands refuse, each as one line and exit 2 before any work (``docs/refusals.md``).

Each case is a file or an option a careless or hostile user gives; the truth is the refusal itself (one
line naming the field and the value, no traceback, nothing on stdout, no output written) and, where
the input would otherwise be accepted, the wrong result it would have given.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from analysis.cli.app import app
from cbm_pomdp.case import example_text

from ._cli import one_line_error

runner = CliRunner()


def _pump_with(tmp_path, old: str, new: str, name: str = "pump.toml"):
    text = example_text("pump")
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


@pytest.fixture(scope="module")
def pump_policy(example_policy):
    return example_policy("pump")[0]


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
@pytest.mark.parametrize("command", [["evaluate"], ["optimize", "--policy", "tbr"], ["config", "show"], ["solve"],
                                     ["report", "--out", "never-written"]])
def test_a_non_finite_confusion_matrix_is_one_shared_refusal(tmp_path, command, bad):
    cfg = _pump_with(tmp_path, "[0.25, 0.60, 0.15]", f"[0.25, {bad}, 0.15]")
    res = runner.invoke(app, [*command, "--config", str(cfg)])
    one_line_error(res, "observation.matrix: entries must be finite (row worn)")
    assert not (tmp_path / "never-written").exists()


@pytest.mark.parametrize("command", [["evaluate"], ["report", "--out", "never-written"]])
@pytest.mark.parametrize("kind", ["confusion", "none"])
def test_a_bank_for_a_config_that_reads_none_is_refused(tmp_path, command, kind):
    cfg = tmp_path / "pump.toml"
    text = example_text("pump")
    if kind == "none":  # the pump without its monitor
        text = text[:text.index("[observation]")] + '[observation]\nkind = "none"\n'
    cfg.write_text(text)
    bank = tmp_path / "bank.csv"
    bank.write_text("state,p_H,p_O,p_I,p_B,defect_id\nH,1,0,0,0,\n")
    res = runner.invoke(app, [*command, "--config", str(cfg), "--bank", str(bank)])
    one_line_error(res, "--bank: not used", f'kind = "{kind}"')


def test_preventive_zero_evaluates_without_dividing_by_zero(tmp_path):
    cfg = _pump_with(tmp_path, "preventive = {new = 15.0, worn = 15.0, severe = 25.0}", "preventive = 0.0")
    res = runner.invoke(app, ["evaluate", "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    # replacing every step costs nothing, so TBR(tau=1) is optimal at 0 (closed form: no cost is ever paid)
    row = next(line for line in res.stdout.splitlines() if line.startswith("TBR(tau=1)"))
    assert row.split()[1] == "0.0000" and row.split()[2] == "n/a"
    assert "costs nothing" in res.stdout and "Warning" not in res.output


def test_an_all_zero_cost_problem_is_refused(tmp_path):
    cfg = _pump_with(tmp_path, "corrective = 120.0", "corrective = 0.0")
    one_line_error(runner.invoke(app, ["evaluate", "--config", str(cfg)]), "costs.corrective: must be > 0")


@pytest.mark.parametrize("which", ["--fleet", "--policy"])
def test_decide_out_may_not_overwrite_an_input(tmp_path, pump_policy, which):
    fleet = tmp_path / "fleet.csv"
    fleet.write_text("asset,step,label\nP1,1,ok\n")
    policy = tmp_path / "pol.json"
    policy.write_bytes(pump_policy.read_bytes())
    target = fleet if which == "--fleet" else policy
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    before = target.read_bytes()
    for out in (target, link):
        res = runner.invoke(app, ["decide", "--policy", str(policy), "--fleet", str(fleet), "--out", str(out)])
        one_line_error(res, f"--out: must not overwrite {which}")
        assert target.read_bytes() == before


def test_decide_refuses_a_tampered_policy(tmp_path, pump_policy):
    d = json.loads(pump_policy.read_text())
    d["rate"] = -1.0  # read as it is, every asset would be replaced
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    fleet = tmp_path / "fleet.csv"
    fleet.write_text("asset,step,label\nP1,1,ok\n")
    res = runner.invoke(app, ["decide", "--policy", str(bad), "--fleet", str(fleet)])
    one_line_error(res, "--policy: policy.rate = -1.0: must be >= 0")


def test_explain_budget_is_bounded_up_front(pump_policy):
    res = runner.invoke(app, ["explain", "--policy", str(pump_policy), "--budget", "100000000000"])
    one_line_error(res, "--budget: a graph of 100,000,000,000 beliefs would need about")


def test_explain_refuses_a_config_that_is_not_the_policys_problem(tmp_path, pump_policy):
    cfg = _pump_with(tmp_path, "inspection = 2.0", "inspection = 3.0")
    res = runner.invoke(app, ["explain", "--policy", str(pump_policy), "--config", str(cfg)])
    one_line_error(res, "--config: was solved for another problem")
