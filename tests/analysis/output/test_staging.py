"""Output directories given as symbolic links: written where the link points, refused up front when that
place is not an output (the run would otherwise end with a raw ``[Errno 20] Not a directory``)."""

from __future__ import annotations

import json

import pytest

from analysis.output.staging import OutputKind, check_output_dir, staged_dir
from cbm_common import InputError

KIND = OutputKind("test output", "test-kind")


def _run(out):
    check_output_dir(out, KIND)
    with staged_dir(out, "--out", "test") as (new, _scratch):
        (new / "summary.json").write_text(json.dumps({"kind": "test-kind"}))
        (new / "result.txt").write_text("done")


@pytest.mark.parametrize("target_exists", [True, False])
def test_a_link_to_an_empty_or_missing_folder_elsewhere_is_written_there(tmp_path, target_exists):
    elsewhere = tmp_path / "disk" / "results"
    elsewhere.parent.mkdir()
    if target_exists:
        elsewhere.mkdir()
    link = tmp_path / "work" / "out"
    link.parent.mkdir()
    link.symlink_to(elsewhere)
    _run(link)
    assert link.is_symlink() and (elsewhere / "result.txt").read_text() == "done"
    _run(link)  # a previous output behind the link is replaced, the link kept
    assert link.is_symlink() and sorted(p.name for p in elsewhere.iterdir()) == ["result.txt", "summary.json"]
    assert not [p for p in link.parent.iterdir() if p.name.startswith(".")]  # nothing staged beside the link


def test_a_link_to_a_foreign_folder_or_a_loop_is_refused_up_front(tmp_path):
    foreign = tmp_path / "thesis"
    foreign.mkdir()
    (foreign / "chapter.tex").write_text("mine")
    link = tmp_path / "out"
    link.symlink_to(foreign)
    with pytest.raises(InputError, match="is a link to .*thesis.*, which is a non-empty directory"):
        check_output_dir(link, KIND)
    a, b = tmp_path / "a", tmp_path / "b"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(InputError, match="loop of symbolic links"):
        check_output_dir(a, KIND)
    orphan = tmp_path / "orphan"
    orphan.symlink_to(tmp_path / "no" / "such" / "dir")
    with pytest.raises(InputError, match="parent directory .* does not exist"):
        check_output_dir(orphan, KIND)
    assert (foreign / "chapter.tex").read_text() == "mine"
