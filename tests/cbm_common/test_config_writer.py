"""The one config writer: its layout, and every written document reading back to the same values."""

from __future__ import annotations

import datetime
import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbm_common.config import dumps, write_config
from cbm_common.config.writer import LINE_WIDTH, plain, same_values


def test_the_layout_matrices_one_row_per_line_inline_tables_and_comments():
    data = {"model": {"states": ["new", "very worn", "failed"],
                      "transition": [[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [0.0, 0.0, 1.0]]},
            "costs": {"preventive": {"new": 15.0, "very worn": 25.0}, "corrective": 120}}
    text = dumps(data, header="fitted by hand\n\nsecond paragraph", comments={"model.transition": "rows new, ..."})
    assert text == (
        "# fitted by hand\n#\n# second paragraph\n\n"
        "[model]\n"
        'states = ["new", "very worn", "failed"]\n'
        "# rows new, ...\n"
        "transition = [\n    [0.9, 0.1, 0.0],\n    [0.0, 0.8, 0.2],\n    [0.0, 0.0, 1.0],\n]\n\n"
        "[costs]\n"
        'preventive = {new = 15.0, "very worn" = 25.0}\n'
        "corrective = 120\n")


def test_a_table_too_wide_for_a_line_becomes_a_sub_table_after_the_plain_keys():
    wide = {f"state_{k}": 0.123456789 for k in range(12)}
    text = dumps({"costs": {"operating": wide, "corrective": 50.0}})
    assert text.startswith("[costs]\ncorrective = 50.0\n\n[costs.operating]\nstate_0 = 0.123456789\n")
    assert max(len(line) for line in dumps({"costs": {"preventive": {"a": 1.0}}}).splitlines()) <= LINE_WIDTH
    rows = dumps({"fit": {"inspection_counts": {"new": [3.0, 1.0]}, "m": {"x": [[1, 2]]}}})
    assert "inspection_counts = {new = [3.0, 1.0]}" in rows and "[fit.m]\nx = [\n    [1, 2],\n]" in rows


def test_numbers_are_written_exactly_and_in_toml_spelling():
    values = {"a": 0.1, "b": 1.129e-05, "c": 8375000000.0, "d": math.inf, "e": -math.inf, "f": 2**62, "g": -0.0,
              "h": True, "i": 1e300}
    text = dumps({"operation": values})
    for key, spelt in {"a": "0.1", "b": "1.129e-05", "c": "8375000000.0", "d": "inf", "e": "-inf",
                       "f": str(2**62), "g": "-0.0", "h": "true", "i": "1e+300"}.items():
        assert f"\n{key} = {spelt}\n" in text
    assert "nan" in dumps({"fit": {"x": math.nan}})
    back = tomllib.loads(text)["operation"]
    assert all(type(back[k]) is type(v) and back[k] == v for k, v in values.items())


def test_numpy_values_tuples_and_dates_are_written_as_toml_and_none_is_refused():
    data = {"fit": {"counts": np.array([[1.5, 0.0], [2.0, 3.0]]), "n": np.int64(7), "ok": np.bool_(True),
                    "pair": (1, 2), "when": datetime.date(2024, 5, 1)}}
    back = tomllib.loads(dumps(data))["fit"]
    assert back == {"counts": [[1.5, 0.0], [2.0, 3.0]], "n": 7, "ok": True, "pair": [1, 2],
                    "when": datetime.date(2024, 5, 1)}
    assert type(back["n"]) is int and plain({"x": np.float32(0.5)}) == {"x": 0.5}
    with pytest.raises(TypeError, match=r"^fit\.rows\[1\]: NoneType None has no TOML form"):
        dumps({"fit": {"rows": [1.0, None]}})
    with pytest.raises(TypeError, match="key 3 is not a string"):
        dumps({"fit": {3: 1}})


def test_write_config_is_atomic_and_reads_back(tmp_path):
    out = tmp_path / "m.toml"
    write_config(out, {"background": {"broadband_m_s2": 0.5}}, header="h")
    assert out.read_text() == "# h\n\n[background]\nbroadband_m_s2 = 0.5\n"
    with pytest.raises(TypeError):
        write_config(out, {"background": {"broadband_m_s2": None}})
    assert out.read_text() == "# h\n\n[background]\nbroadband_m_s2 = 0.5\n"  # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["m.toml"]


def test_same_values_keeps_types_and_takes_nan_as_equal():
    assert same_values({"a": [math.nan]}, {"a": [math.nan]})
    assert not same_values({"a": 1}, {"a": 1.0}) and not same_values({"a": True}, {"a": 1})
    assert not same_values([1, 2], [1]) and not same_values({"a": 1}, {"b": 1})


# ---------------------------------------------------------------------- round trip
_text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=10)
_scalar = st.one_of(st.integers(-(2**63), 2**63 - 1), st.floats(), st.booleans(), _text,
                    st.dates(), st.datetimes(), st.times())
_value = st.recursive(_scalar, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                         st.dictionaries(_text, inner, max_size=5)), max_leaves=25)
_matrix = st.integers(1, 5).flatmap(lambda n: st.lists(st.lists(st.floats(), min_size=n, max_size=n), max_size=6))
_tables = st.dictionaries(_text, st.one_of(_value, _matrix), max_size=6)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_text, st.one_of(_tables, _value), max_size=5), _text, st.dictionaries(_text, _text))
def test_every_written_document_reads_back_to_the_same_values(data, header, comments):
    """Any TOML-representable document (any keys, nested tables, matrices, lists of tables, special
    floats, dates), with any header and comments, reads back identically (types included)."""
    text = dumps(data, header, comments)
    assert same_values(tomllib.loads(text), plain(data))
