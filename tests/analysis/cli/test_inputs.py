"""The config file across commands: one error style per section, one parse per command, one layout."""

from __future__ import annotations

import re
import tomllib
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import cbm_common.config.reader as reader
from analysis.cli.app import app
from analysis.cli.inputs import SCHEMA_OF, config_schemas
from cbm_common import InputError
from cbm_common.config import SECTIONS, dumps, parse_config
from cbm_common.config.writer import same_values
from cbm_pomdp.case import example, example_text
from cbm_pomdp.observe.logs import simulate_logs, write_logs

from ._cli import one_line_error

runner = CliRunner()
PUMP = example_text("pump")


def test_every_known_section_has_the_schema_of_its_stage():
    assert list(SCHEMA_OF) == list(SECTIONS)
    assert [s.name for s in config_schemas()] == list(SECTIONS)


# One bad entry per section: the error names section.key (the value's own path) and the value.
BAD = [
    ("[model]\nstates = [\"new\", \"new\"]\ntransition = [[0.9, 0.1], [0.0, 1.0]]\n",
     "model.states: names must be unique (got 'new')"),
    ("[model]\nstep = 7\n", "model.step: must be a string such as \"1 week\" (got 7)"),
    ("[model]\ntransitions = 1\n", "model.transitions: unknown key; did you mean transition?"),
    ("[costs]\npreventive = -1.0\n", "costs.preventive: must lie in [0, 1e+15] (got -1.0)"),
    ("[costs]\npreventiv = 3.0\n", "costs.preventiv: unknown key; did you mean preventive?"),
    ("[inspection]\nfalse_alarm = 2.0\n", "inspection.false_alarm: must lie in [0, 1] (got 2.0)"),
    ("[objective]\nkind = \"mean\"\n", "objective.kind: must be one of average, discounted (got 'mean')"),
    ("[objective]\nkind = \"discounted\"\ndiscount = 1.5\n", "objective.discount: must lie in (0, 1)"),
    ("[observation]\nkind = \"hard\"\n", "observation.kind: must be one of bank, confusion, none (got 'hard')"),
    ("[observation]\nencodr = \"bins\"\n", "observation.encodr: unknown key; did you mean encoder?"),
    ("[bearing]\nn_balls = 0\n", "bearing.n_balls"),
    ("[bearing]\nballs = 9\n", "bearing.balls: unknown key; did you mean n_balls?"),
    ("[operation]\nfs_hz = -1.0\n", "operation.fs_hz: must be > 0 (got -1.0)"),
    ("[operation]\nspeed = 1200.0\n", "operation.speed: unknown key; did you mean speed_rpm?"),
    ("[transfer]\nresonances = [[9000.0, 0.03, 10.0], [5000.0, 2.0, 1.0]]\n",
     "transfer.resonances[1].damping: damping ratio must lie in (0, 1) (got 2.0)"),
    ("[[transfer.resonances]]\nfrequency_hz = 9000.0\ngian = 3.0\n",
     "transfer.resonances[0].gian: unknown key; did you mean gain?"),
    ("[background]\nlevel_spread = 5.0\n", "background.level_spread: must be at most 2 (a factor e^2) (got 5.0)"),
    ("[background]\nbroadband = 1.0\n", "background.broadband: unknown key; did you mean broadband_m_s2?"),
    ("[fit]\nlevel = 1.5\n", "fit.level: must lie in (0, 1) (got 1.5)"),
    ("[fit]\nn_steps = -3\n", "fit.n_steps: must be an integer >= 0 (got -3)"),
    ("[fit]\ntransition_counts = [[1.0, 2.0]]\n", "fit.transition_counts: must be 5x5"),
    ("[fit]\ntransition_lo = [[0.7, 0.1, 0.1, 0.05, 0], [0, 0.8, 0, 0, 0.2], [0, 0, 0.7, 0, 0.3], "
     "[0, 0, 0, 0.6, 0.4], [0, 0, 0, 0, 2]]\n", "fit.transition_lo[F][F]: must lie in [0, 1] (got 2.0)"),
    ("[fit]\nloglikelihood = -3.0\n", "fit.loglikelihood: unknown key; did you mean log_likelihood?"),
    ("[psa]\ntransition = { concentration = -1 }\n", "psa.transition.concentration: must be > 0"),
    ("[psa.costs]\ncorrective = { dist = \"uniform\", low = 90, high = 50 }\n", "psa.costs.corrective.high"),
    ("[psa.costs]\ncorective = { dist = \"uniform\", low = 90, high = 150 }\n",
     "psa.costs.corective: unknown key; did you mean corrective?"),
    ("[cost]\ninspection = 3.0\n", "cost: unknown section; did you mean [costs]?"),
]


@pytest.mark.parametrize(("body", "message"), BAD)
def test_config_show_checks_every_section_with_one_error_style(tmp_path, body, message):
    cfg = tmp_path / "c.toml"
    cfg.write_text(body)
    line = one_line_error(runner.invoke(app, ["config", "show", "--config", str(cfg)]), message)
    assert line.startswith(f"error: {message.split(':')[0]}: ") and line.rstrip().endswith(")"), line
    assert " (got " in line


@pytest.mark.parametrize("body", ["[operation]\nsped_rpm = 3.0\n", "[psa]\ntransiton = 'fit'\n",
                                  "[fit]\nlogz = 'x.csv'\n", "[costz]\n"])
def test_every_command_refuses_an_unknown_key_or_section_of_any_stage(tmp_path, body):
    """A typo is refused by every command that reads the file, not only by the stage it belongs to."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(body)
    one_line_error(runner.invoke(app, ["evaluate", "--config", str(cfg), "-p", "rtf"]), "unknown")


def test_file_problems_name_the_flag(tmp_path):
    one_line_error(runner.invoke(app, ["evaluate", "--config", str(tmp_path / "none.toml")]),
                   "--config: file not found")
    bad = tmp_path / "latin.toml"
    bad.write_bytes('[model]\nstep = "1 année"\n'.encode("latin-1"))
    one_line_error(runner.invoke(app, ["simulate", "--config", str(bad), "--out", str(tmp_path / "x.npz")]),
                   "--config: not UTF-8 text", "at offset 21 (line 2, column 14)", str(bad))
    bad.write_text("[costs]\ninspection = \n")
    one_line_error(runner.invoke(app, ["config", "show", "--config", str(bad)]),
                   "--config: invalid TOML at line 2, column 14")
    assert not (tmp_path / "x.npz").exists()


# ---------------------------------------------------------------------- one parse per command
@pytest.fixture
def parses(monkeypatch):
    """Counts the parses of each file name."""
    seen: Counter = Counter()
    parse = reader.parse_config

    def counting(content, field="config", path=None):
        seen[Path(path).name if path is not None else "<text>"] += 1
        return parse(content, field, path)

    monkeypatch.setattr(reader, "parse_config", counting)
    return seen


def _pump_with_psa(tmp_path: Path) -> Path:
    cfg = tmp_path / "pump.toml"
    cfg.write_text(PUMP + "\n[psa]\ntransition = { concentration = 200 }\n"
                          "[psa.costs]\ncorrective = { dist = \"uniform\", low = 100, high = 140 }\n")
    return cfg


def test_psa_fit_simulate_and_config_show_parse_their_config_once(tmp_path, parses, monkeypatch):
    monkeypatch.chdir(tmp_path)  # cbm solve writes its policy file into the working directory
    cfg = _pump_with_psa(tmp_path)
    res = runner.invoke(app, ["psa", "--config", str(cfg), "--draws", "2", "--out", str(tmp_path / "psa"),
                              "--no-pomdp", "--workers", "1", "--no-progress", "--tau-max", "6"])
    assert res.exit_code == 0, res.output
    assert parses == {"pump.toml": 1}
    case = example("pump")
    write_logs(simulate_logs(case.problem, case.source.observation_model(), 40, 60, inspect_every=4, seed=7),
               tmp_path / "logs.csv")
    parses.clear()
    res = runner.invoke(app, ["fit", "--logs", str(tmp_path / "logs.csv"), "--config", str(cfg), "--out",
                              str(tmp_path / "fitted.toml"), "--bootstrap", "0", "--starts", "1", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert parses == {"pump.toml": 1}
    parses.clear()
    res = runner.invoke(app, ["config", "show", "--config", str(tmp_path / "fitted.toml")])
    assert res.exit_code == 0, res.output
    assert parses == {"fitted.toml": 1}
    parses.clear()
    machine = tmp_path / "machine.toml"
    machine.write_text("[operation]\nfs_hz = 40000.0\n[transfer]\nresonances = [[9000.0, 0.03, 10.0]]\n"
                       "[background]\nbroadband_m_s2 = 0.5\n")
    res = runner.invoke(app, ["simulate", "--config", str(machine), "--out", str(tmp_path / "s.npz"),
                              "--duration", "0.01", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert parses == {"machine.toml": 1}
    parses.clear()
    for args in (["evaluate", "-p", "rtf"], ["solve", "--format", "json"]):
        res = runner.invoke(app, [*args, "--config", str(cfg)])
        assert res.exit_code == 0, res.output
        assert parses == {"pump.toml": 1}, args
        parses.clear()


# ---------------------------------------------------------------------- one layout
def _body(text: str) -> list[str]:
    return [line for line in text.splitlines() if not line.startswith("#") and line.strip()]


def test_the_fitted_config_and_the_checked_copy_have_the_one_layout(tmp_path):
    """Every file the toolkit writes is what the one writer makes of its own values (comments aside)."""
    cfg = _pump_with_psa(tmp_path)
    case = example("pump")
    write_logs(simulate_logs(case.problem, case.source.observation_model(), 40, 60, inspect_every=4, seed=7),
               tmp_path / "logs.csv")
    fitted = tmp_path / "fitted.toml"
    assert runner.invoke(app, ["fit", "--logs", str(tmp_path / "logs.csv"), "--config", str(cfg), "--out",
                               str(fitted), "--bootstrap", "3", "--no-progress", "--fit-detect"]).exit_code == 0
    shown = runner.invoke(app, ["config", "show", "--config", str(fitted)])
    default = runner.invoke(app, ["config", "show"])
    for text in (fitted.read_text(), shown.stdout, default.stdout):
        assert _body(text) == _body(dumps(tomllib.loads(text)))
    text = fitted.read_text()
    assert text.startswith("# Fitted by `cbm fit` from the log ")
    n = len(case.problem.states)
    for key in ("transition", "transition_counts", "transition_lo", "transition_hi"):
        start = text.index(f"\n{key} = [\n") + 1
        assert text[start:].split("\n")[1 + n] == "]", key  # one row per line, n rows


def test_the_python_example_of_the_configuration_docs_runs(tmp_path, monkeypatch):
    doc = (Path(__file__).resolve().parents[3] / "docs" / "configuration.md").read_text(encoding="utf-8")
    block = doc.split("## From Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    from simulator.config import Operation

    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, "configuration.md", "exec"), scope)  # the project's own docs (it writes the pump example)
    assert scope["case"].problem.states == ("new", "worn", "severe", "failed")
    assert scope["operation"] == Operation() and "operation" not in scope["doc"]  # defaults where absent
    assert scope["text"] == "# my costs\n\n[costs]\npreventive = 10.0\n"
    assert tomllib.loads((tmp_path / "my_costs.toml").read_text()) == {"costs": {"preventive": 10.0}}


# ---------------------------------------------------------------------- every section, any values
_WORDS = ["H", "O", "I", "B", "F", "new", "worn", "failed", "ok", "alarm", "bins", "argmax", "confusion", "none",
          "bank", "average", "discounted", "cosine", "paper", "fit", "uniform", "lognormal", "gamma", "1 week"]
_KEYS = ["H", "O", "I", "B", "F", "new", "worn", "failed", "ok", "alarm", "concentration", "dist", "low", "high",
         "median", "sdlog", "mean", "sd", "inspection", "preventive", "corrective", "operating", "frequency_hz",
         "damping", "gain"]
_leaf = st.one_of(st.integers(-3, 12), st.sampled_from([0.0, 0.05, 0.2, 0.5, 0.95, 1.0, 1.5, -1.0, 1e300]),
                  st.floats(allow_nan=True), st.booleans(), st.sampled_from(_WORDS), st.text(max_size=3))
_any = st.recursive(_leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.sampled_from(_KEYS), inner, max_size=4)), max_leaves=16)


def _section(schema):
    keys = [*schema.keys, f"{schema.keys[0]}x"]  # now and then a misspelt key
    nested = {k: st.dictionaries(st.sampled_from([*sub.keys, "x"]), _any, max_size=3) for k, sub in
              schema.nested.items()}
    return st.dictionaries(st.sampled_from(keys), _any, max_size=4).flatmap(
        lambda t: st.fixed_dictionaries({k: nested[k] if k in nested and isinstance(v, dict) else st.just(v)
                                         for k, v in t.items()}))


_configs = st.fixed_dictionaries({}, optional={s.name: _section(s) for s in config_schemas()})


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_configs)
def test_any_document_is_either_checked_or_refused_with_one_input_error(data):
    """Whatever the values in whichever sections (wrong types, nesting, NaN, misspelt keys), checking a
    document ends in its checked copy or in one InputError naming a section's entry, never a crash."""
    from analysis.cli.commands.config import checked_config

    doc = parse_config(dumps(data))
    try:
        checked = checked_config(doc)
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and " (got " in msg, msg
        assert re.split(r"[.\[]", str(exc.field))[0] in {*data, "bank", "model"}, msg
        return
    assert same_values(tomllib.loads(dumps(checked)), checked)


_FULL = PUMP + """
[operation]
fs_hz = 48000.0

[transfer]
resonances = [[9000.0, 0.03, 10.0]]

[background]
broadband_m_s2 = 0.5
shaft_harmonics_m_s2 = [0.1, 0.05]

[fit]
logs = "logs.csv"
states = ["new", "worn", "severe", "failed"]
n_assets = 40
level = 0.9
transition_counts = [[100.0, 8.0, 0.0, 0.0], [0.0, 85.0, 12.0, 3.0], [0.0, 0.0, 30.0, 10.0], [0.0, 0.0, 0.0, 0.0]]
transition_lo = [[0.9, 0.05, 0.0, 0.0], [0.0, 0.8, 0.1, 0.01], [0.0, 0.0, 0.7, 0.2], [0.0, 0.0, 0.0, 1.0]]
transition_hi = [[0.95, 0.1, 0.0, 0.0], [0.0, 0.9, 0.15, 0.05], [0.0, 0.0, 0.8, 0.3], [0.0, 0.0, 0.0, 1.0]]
confusion_counts = [[90.0, 8.0, 2.0], [25.0, 60.0, 15.0], [5.0, 25.0, 70.0]]
inspection_counts = {new = [10.0, 1.0], worn = [2.0, 8.0], severe = [1.0, 9.0]}
detection_lo = {new = 0.01, worn = 0.7, severe = 0.9}

[psa]
transition = "fit"
observation = "fit"

[psa.costs]
corrective = { dist = "uniform", low = 100, high = 140 }
"""


def _paths(value, prefix=()):
    """Every path into a parsed document (tables by key, lists by index)."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_a_full_config_with_any_entry_changed_is_checked_or_refused_with_one_input_error(data):
    """The full config (every section, valid) with one entry anywhere replaced by any value: the
    checks reach deep into each stage, and still end in a checked copy or one InputError."""
    from analysis.cli.commands.config import checked_config

    base = tomllib.loads(_FULL)
    path = data.draw(st.sampled_from(list(_paths(base))))
    target = base
    for step in path[:-1]:
        target = target[step]
    target[path[-1]] = data.draw(_any)
    try:
        checked_config(parse_config(dumps(base)))
    except InputError as exc:
        assert "\n" not in str(exc) and " (got " in str(exc), str(exc)


def test_the_full_config_is_valid():
    from analysis.cli.commands.config import checked_config

    checked = checked_config(parse_config(_FULL))
    # every section but [bearing] and [objective] (defaults, so not printed) and [diagnosis] (it needs cbm
    # calibrate's OOD file beside the config: tests/analysis/cli/test_envelope.py shows a calibrated one)
    assert set(checked) == set(SECTIONS) - {"bearing", "objective", "diagnosis"} and checked["fit"]["n_assets"] == 40
