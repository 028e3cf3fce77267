"""The one config reader: file problems, bytes, syntax and section names, each one InputError."""

from __future__ import annotations

import re
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cbm_common import InputError
from cbm_common.config import SECTIONS, ConfigDocument, Section, dumps, parse_config, read_config

PUMP_LIKE = (
    '[model]\nstates = ["new", "worn", "failed"]\ntransition = [\n    [0.9, 0.1, 0.0],\n    [0.0, 0.8, 0.2],\n'
    '    [0.0, 0.0, 1.0],\n]\n\n[costs]\ninspection = 2.0\npreventive = {new = 15.0, worn = 25.0}\n\n'
    '[operation]\nfs_hz = 48000.0\n\n[psa]\ntransition = {concentration = inf}\n'
)
STYLE = re.compile(r"^(?P<field>[^:\n]+): (?P<problem>[^\n]+) \(got (?P<value>[^\n]+)\)$")


def test_a_document_is_the_parsed_toml_and_hands_out_copies(tmp_path):
    path = tmp_path / "case.toml"
    path.write_text(PUMP_LIKE, encoding="utf-8")
    doc = read_config(path)
    assert dict(doc) == tomllib.loads(PUMP_LIKE) and doc.name == "case" and doc.base_dir == tmp_path
    doc["costs"]["inspection"] = -1.0  # a reader that edits its copy changes nothing for the next one
    assert doc["costs"]["inspection"] == 2.0
    assert read_config(doc) is doc  # a document already read is not read again
    assert parse_config(PUMP_LIKE).path is None and parse_config(PUMP_LIKE).name == "config"


def test_file_problems_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(InputError, match="file not found") as err:
        read_config(tmp_path / "missing.toml")
    assert err.value.field == "config" and err.value.value == str(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="is a directory"):
        read_config(tmp_path)
    with pytest.raises(InputError, match="file not found") as err:
        read_config(tmp_path / "x.toml", field="--structure")
    assert err.value.field == "--structure"


def test_an_unreadable_file_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "secret.toml"
    path.write_text("[model]\n")

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(type(path), "read_bytes", denied)  # as for a file without read permission (root reads all)
    with pytest.raises(InputError, match=r"^config: cannot be read \(Permission denied\) \(got '.*secret.toml'\)$"):
        read_config(path)


def test_a_latin1_file_names_the_offset_of_its_first_bad_byte(tmp_path):
    text = '[model]\nstep = "1 semaine"\n# usé\n'
    raw = text.encode("latin-1")
    path = tmp_path / "latin.toml"
    path.write_bytes(raw)
    offset = raw.index("é".encode("latin-1"))
    with pytest.raises(InputError) as err:
        read_config(path)
    msg = str(err.value)
    assert f"byte 0xe9 at offset {offset} (line 3, column 5)" in msg and str(path) in msg and "UTF-8" in msg
    assert "\n" not in msg


def test_a_binary_file_names_the_offset_of_its_first_control_byte(tmp_path):
    raw = b"[model]\nx = 1\n\x89PNG\x00\x01"
    path = tmp_path / "figure.toml"
    path.write_bytes(raw)
    with pytest.raises(InputError) as err:
        read_config(path)
    assert f"offset {raw.index(0x89)}" in str(err.value)  # 0x89 is no UTF-8 start byte: the first bad one
    path.write_bytes(b"[model]\n\x00\x00")
    with pytest.raises(InputError, match=r"control character 0x00 at byte offset 8 \(line 2, column 1\)"):
        read_config(path)


def test_a_utf8_byte_order_mark_is_accepted_and_counted_in_offsets():
    assert dict(parse_config(b"\xef\xbb\xbf[costs]\ninspection = 3.0\n")) == {"costs": {"inspection": 3.0}}
    with pytest.raises(InputError, match="at byte offset 3 "):
        parse_config(b"\xef\xbb\xbf\x01")


@pytest.mark.parametrize(("text", "where"), [
    ("[model\n", "line 1, column 7"),
    ("[costs]\ninspection = 2.0\npreventive = = 3\n", "line 3, column 14"),
    ("[costs]\ninspection = 2.0\ninspection = 3.0\n", "line 3, column 17"),
    ("[model]\ntransition = [[1, 0],\n", "the end of the file (line 3)"),
])
def test_toml_syntax_errors_name_line_and_column(text, where):
    with pytest.raises(InputError) as err:
        parse_config(text)
    assert f"invalid TOML at {where}" in str(err.value) and err.value.field == "config"


def test_pathological_toml_is_refused_as_input_not_as_a_crash():
    for text in ("x = " + "[" * 20000 + "]" * 20000, "x = " + "9" * 5000):
        with pytest.raises(InputError, match="invalid TOML") as err:
            parse_config(text)
        assert err.value.field == "config"


def test_an_unknown_section_names_the_nearest_known_one():
    with pytest.raises(InputError) as err:
        parse_config("[cost]\ninspection = 5\n")
    assert err.value.field == "cost"
    assert "unknown section; did you mean [costs]? (sections: model, costs," in str(err.value)
    with pytest.raises(InputError, match=r"^zzz: unknown section \(sections: ") as err:
        parse_config("[zzz]\n")
    with pytest.raises(InputError, match=r"^model: must be a table"):
        parse_config("model = 3\n")


def test_an_unknown_key_names_the_nearest_known_one_at_any_depth():
    psa = Section("psa", ("transition", "costs"), {"costs": Section("psa.costs", ("inspection", "corrective"))})
    doc = parse_config("[psa]\ntransition = 'fit'\n[psa.costs]\ncorective = {dist = 'gamma'}\n")
    with pytest.raises(InputError, match=r"^psa\.costs\.corective: unknown key; did you mean corrective\? "
                                         r"\(keys: inspection, corrective\) \(got \{'dist': 'gamma'\}\)$"):
        doc.table(psa)
    res = Section("transfer.resonances", ("frequency_hz", "gain"))
    transfer = Section("transfer", ("resonances",), {"resonances": res})
    doc = parse_config("[[transfer.resonances]]\nfrequency_hz = 1.0\n[[transfer.resonances]]\ngian = 2.0\n")
    with pytest.raises(InputError, match=r"^transfer\.resonances\[1\]\.gian: unknown key; did you mean gain\?"):
        doc.check(transfer)
    assert parse_config("[costs]\n").table(Section("model", ("states",))) == {}  # absent: empty


def test_a_stage_cannot_declare_a_section_the_reader_does_not_know():
    with pytest.raises(ValueError, match="not in cbm_common.config.SECTIONS"):
        Section("costz", ("a",))
    with pytest.raises(ValueError, match="not its keys"):
        Section("costs", ("a",), {"b": Section("costs.b", ())})


# ---------------------------------------------------------------------- properties
_name = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
_scalar = st.one_of(st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=False), st.booleans(), _name)
_value = st.recursive(_scalar, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(_name, inner, max_size=4)), max_leaves=12)
_documents = st.dictionaries(st.sampled_from(list(SECTIONS)), st.dictionaries(_name, _value, max_size=5), max_size=4)


@settings(max_examples=150, deadline=None)
@given(_documents)
def test_every_written_document_reads_back_as_a_document(data):
    doc = parse_config(dumps(data))
    assert isinstance(doc, ConfigDocument) and dict(doc) == data


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(_name.filter(lambda s: s not in SECTIONS), st.dictionaries(_name, _scalar, max_size=2),
                       min_size=1, max_size=3))
def test_a_document_with_an_unknown_section_is_refused_naming_it(data):
    with pytest.raises(InputError) as err:
        parse_config(dumps(data))
    assert err.value.field in data and "unknown section" in err.value.problem


def _outcome(raw: bytes) -> None:
    """Parsing gives a document or one single-line InputError in the common style, naming the file
    (``config``) or a top-level name of the document."""
    try:
        doc = parse_config(raw)
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and STYLE.match(msg), msg
        assert exc.field == "config" or "unknown section" in exc.problem or "must be a table" in exc.problem
        return
    assert set(doc) <= set(SECTIONS)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=200))
def test_garbage_bytes_give_a_document_or_one_input_error(raw):
    _outcome(raw)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_damaged_configs_give_a_document_or_one_input_error(data):
    """A valid file with bytes overwritten, inserted or cut at random places (truncated downloads,
    editor accidents, an encoding converter run on it)."""
    raw = bytearray(PUMP_LIKE.encode("utf-8"))
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(raw)))
        op = data.draw(st.sampled_from(("set", "insert", "cut")))
        junk = data.draw(st.binary(min_size=1, max_size=3))
        if op == "set" and at < len(raw):
            raw[at:at + len(junk)] = junk
        elif op == "insert":
            raw[at:at] = junk
        else:
            del raw[at:at + len(junk)]
    _outcome(bytes(raw))


def test_the_hint_falls_back_to_a_name_that_begins_with_or_contains_the_typo():
    from cbm_common.config.sections import hint

    assert hint("fs", ("speed_rpm", "fs_hz"), "key") == "unknown key; did you mean fs_hz? (keys: speed_rpm, fs_hz)"
    assert hint("balls", ("n_balls", "pitch_diameter_m"), "key").startswith("unknown key; did you mean n_balls?")
    assert hint("colour", ("speed_rpm", "fs_hz"), "key") == "unknown key (keys: speed_rpm, fs_hz)"
