"""Atomic outputs: nothing half-written is ever left at a path the user asked for.

Every writer stages its files in a hidden temporary folder beside the destination and moves
them into place only when the whole step has succeeded.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

from forestfuel_core.errors import InputError

STAGING_ERRORS = (PermissionError, NotADirectoryError, IsADirectoryError, FileExistsError)
"""What the file system raises when an output cannot go where the user pointed it."""


def check_output(
    path: str | Path,
    kind: Literal["dir", "file"],
    *,
    inputs: Iterable[str | Path | None] = (),
    field: str = "--out",
) -> Path:
    """Refuse, before any work, an output the command could not write or that would destroy
    an input: `path` must be (or be creatable as) a folder (`kind` "dir") or a file, in a
    writable folder, and must not be an input, hold an input, or lie inside an input folder
    where something already is. `inputs` are every path the command reads (None ignored)."""
    path = Path(path)
    if kind == "dir" and path.exists() and not path.is_dir():
        raise InputError("is an existing file; the output must be a folder", path, field)
    if kind == "file" and path.is_dir():
        raise InputError("is an existing folder; the output must be a file", path, field)
    resolved = path.resolve()
    for given in inputs:
        if given is None:
            continue
        source = Path(given).resolve()
        same = resolved == source or (
            path.exists() and source.exists() and os.path.samefile(path, source)
        )  # hard links
        if (
            same
            or (kind == "dir" and source.is_relative_to(resolved))
            or (path.exists() and resolved.is_relative_to(source))
        ):
            raise InputError(
                f"would overwrite the input {given}; choose an output that is "
                "not an input and does not hold one",
                path,
                field,
            )
    folder = resolved if kind == "dir" and path.is_dir() else resolved.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise InputError(f"{folder} is a file, so the output cannot be made below it", path, field)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"cannot write in the folder {folder} (permission denied)", path, field)
    return path


def check_rewritable(path: str | Path, field: str | None = None) -> Path:
    """Refuse a file that is to be rewritten in place but is read-only (its mode or its
    folder): the user protected it, so it must not be replaced."""
    path = Path(path)
    if not path.is_file():
        raise InputError("not found" if not path.exists() else "is not a file", path, field)
    if not path.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) or not os.access(
        path, os.W_OK
    ):
        raise InputError(
            "is read-only; it is rewritten in place, so make it writable or work on a copy",
            path,
            field,
        )
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise InputError(
            f"cannot write in the folder {path.parent} (permission denied)", path, field
        )
    return path


@contextmanager
def _staging(path: Path) -> Iterator[None]:
    """File-system errors of the staging itself become an InputError naming the output."""
    try:
        yield
    except STAGING_ERRORS as exc:
        raise InputError(f"cannot write the output: {exc.strerror or exc}", path) from exc


@contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    The temporary name keeps the suffix, so drivers that pick a format by extension still work.
    """
    path = Path(path)
    with _staging(path):
        made = _make_parents(path)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent
        )
        os.close(fd)
    tmp = Path(tmp_name)
    tmp.unlink()  # writers such as GDAL refuse to overwrite an empty non-dataset file
    try:
        yield tmp
        with _staging(path):
            os.replace(tmp, path)
        made = []
    finally:
        if tmp.exists():
            tmp.unlink()
        _remove_empty(made)


@contextmanager
def atomic_output_dir(out_dir: str | Path) -> Iterator[Path]:
    """Yield a staging folder for a step that writes several files into `out_dir`.

    On success: if `out_dir` did not exist, the staging folder is renamed to it (one atomic
    step); otherwise each staged file replaces its namesake in `out_dir` (each file atomic,
    other files in `out_dir` untouched). On error the staging folder is deleted and `out_dir`
    is left as it was.
    """
    out_dir = Path(out_dir)
    with _staging(out_dir):
        if out_dir.exists() and not out_dir.is_dir():
            raise FileExistsError(17, "it is an existing file, not a folder")
        made = _make_parents(out_dir)
        stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial.", dir=out_dir.parent))
    os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 would hide the results from others
    try:
        yield stage
        with _staging(out_dir):
            if not out_dir.exists():
                os.replace(stage, out_dir)
            else:
                for staged in sorted(stage.rglob("*")):
                    target = out_dir / staged.relative_to(stage)
                    if staged.is_dir():
                        target.mkdir(exist_ok=True)
                    else:
                        os.replace(staged, target)
        made = []
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        _remove_empty(made)


def _make_parents(path: Path) -> list[Path]:
    """Create the missing folders above `path`; return them, deepest first."""
    missing = []
    parent = path.parent
    while not parent.exists():
        missing.append(parent)
        parent = parent.parent
    path.parent.mkdir(parents=True, exist_ok=True)
    return missing


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders a failed step created (deepest first), if they are still empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
