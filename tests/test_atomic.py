from __future__ import annotations

import pytest

from forestfuel_core.atomic import atomic_file, atomic_output_dir


def test_output_dir_appears_only_on_success(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), atomic_output_dir(out) as stage:
        (stage / "a.txt").write_text("half")
        raise RuntimeError("stage failed")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    with atomic_output_dir(out) as stage:
        (stage / "a.txt").write_text("whole")
    assert (out / "a.txt").read_text() == "whole"


def test_existing_dir_keeps_other_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "a.txt").write_text("old")
    with atomic_output_dir(out) as stage:
        (stage / "a.txt").write_text("new")
    assert (out / "keep.txt").read_text() == "mine"
    assert (out / "a.txt").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_atomic_file_keeps_old_on_error(tmp_path):
    target = tmp_path / "x.json"
    target.write_text("old")
    with pytest.raises(ValueError), atomic_file(target) as tmp:
        tmp.write_text("new")
        raise ValueError
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_output_dir_gets_ordinary_permissions(tmp_path):
    import os
    import stat

    with atomic_output_dir(tmp_path / "out") as stage:
        (stage / "a.txt").write_text("x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o777 & ~mask
