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


def test_staging_errors_name_the_output(tmp_path):
    from forestfuel_core.errors import InputError

    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(InputError, match="existing file") as error, atomic_output_dir(a_file):
        pass
    assert error.value.path == a_file
    with pytest.raises(InputError) as error, atomic_file(a_file / "below.json"):
        pass
    assert error.value.path == a_file / "below.json"
    assert a_file.read_text() == "x"


def test_failed_step_leaves_no_folder_it_made(tmp_path):
    with pytest.raises(RuntimeError), atomic_output_dir(tmp_path / "a" / "b" / "out"):
        raise RuntimeError
    with pytest.raises(RuntimeError), atomic_file(tmp_path / "c" / "d" / "x.json"):
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_output_must_not_be_or_hold_an_input(tmp_path):
    import os

    from forestfuel_core.atomic import check_output
    from forestfuel_core.errors import InputError

    folder = tmp_path / "in"
    folder.mkdir()
    chm = folder / "chm.tif"
    chm.write_bytes(b"chm")
    os.link(chm, tmp_path / "hard_link.tif")
    (tmp_path / "link").symlink_to(folder)
    for out, kind in (
        (folder, "dir"),
        (tmp_path, "dir"),
        (tmp_path / "link", "dir"),
        (chm, "file"),
        (tmp_path / "hard_link.tif", "file"),
    ):
        with pytest.raises(InputError, match="would overwrite the input") as error:
            check_output(out, kind, inputs=[None, chm])
        assert error.value.path == out and "chm.tif" in str(error.value)
    assert check_output(tmp_path / "new" / "out", "dir", inputs=[chm]) == tmp_path / "new" / "out"
    assert not (tmp_path / "new").exists()


def test_read_only_file_is_not_rewritten(tmp_path):
    from forestfuel_core.atomic import check_rewritable
    from forestfuel_core.errors import InputError

    path = tmp_path / "trees.gpkg"
    path.write_bytes(b"gpkg")
    assert check_rewritable(path) == path
    path.chmod(0o444)
    with pytest.raises(InputError, match="read-only"):
        check_rewritable(path, "--crowns")
