from __future__ import annotations

import numpy as np
import pytest

from cbm_common import InputError, as_generator, atomic_output, spawn


def test_input_error_names_field_and_value():
    err = InputError("costs.preventive", -1.0, "must be >= 0")
    assert str(err) == "costs.preventive: must be >= 0 (got -1.0)"
    assert isinstance(err, ValueError)


def test_atomic_output_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_output_renames_on_success(tmp_path):
    target = tmp_path / "out.csv"
    with atomic_output(target) as tmp:
        assert tmp.suffix == ".csv"
        tmp.write_text("ok")
    assert target.read_text() == "ok"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_atomic_output_rejects_missing_directory(tmp_path):
    with pytest.raises(InputError, match="does not exist"), atomic_output(tmp_path / "no" / "x.csv"):
        pass


def test_spawn_is_deterministic():
    a = [as_generator(s).random() for s in spawn(7, 3)]
    b = [as_generator(s).random() for s in spawn(7, 3)]
    assert a == b and len(set(a)) == 3
    assert as_generator(np.random.default_rng(1)) is not None


def test_atomic_output_names_the_field_when_the_directory_refuses_files():
    with pytest.raises(InputError, match=r"^out: cannot create a file there"), atomic_output("/proc/x.csv"):
        pass


def test_atomic_output_gives_ordinary_permissions(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        with atomic_output(tmp_path / "r.csv") as tmp:
            tmp.write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "r.csv").stat().st_mode & 0o777 == 0o644
