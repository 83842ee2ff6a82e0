"""Staging the engine's outputs and moving them to the destinations the user chose.

The engine writes into a hidden folder beside the first destination. Only when it has
finished successfully are its files moved into place, each with one rename (or a copy to a
hidden name and a rename, across file systems). On error or cancel the folder is deleted, so
a destination never holds a partial output. No QGIS imports.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

STAGING_PREFIX = ".forestfuel-"


@contextmanager
def staging_folder(beside: Path) -> Iterator[Path]:
    """A new hidden folder in `beside` (created if needed), deleted with all it holds after.

    Its name holds this process's id, so that folders left by a QGIS that died are removed
    by the next run in the same place.
    """
    beside.mkdir(parents=True, exist_ok=True)
    remove_orphaned_staging(beside)
    stage = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=beside))
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def remove_orphaned_staging(folder: Path) -> None:
    """Delete staging folders in `folder` whose process no longer exists (POSIX only)."""
    if os.name != "posix":
        return
    for candidate in folder.glob(f"{STAGING_PREFIX}*-*"):
        pid = candidate.name[len(STAGING_PREFIX) :].split("-", 1)[0]
        if candidate.is_dir() and pid.isdigit() and not _process_exists(int(pid)):
            shutil.rmtree(candidate, ignore_errors=True)


def _process_exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def deliver(staged: Path, destination: Path) -> None:
    """Move a staged file or folder to `destination`.

    A file replaces `destination`. A folder becomes `destination` when that does not exist;
    otherwise each staged file replaces its namesake inside it and other files stay.
    """
    destination.parent.mkdir(parents=True, exist_ok=True)
    if staged.is_dir():
        if not destination.exists():
            _replace(staged, destination)
            return
        for item in sorted(staged.rglob("*")):
            target = destination / item.relative_to(staged)
            if item.is_dir():
                target.mkdir(exist_ok=True)
            else:
                _replace(item, target)
        return
    _replace(staged, destination)


def _replace(source: Path, target: Path) -> None:
    try:
        os.replace(source, target)
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
        # Another file system: copy next to the target under a hidden name, then rename.
        hidden = target.with_name(f".{target.name}.partial")
        try:
            if source.is_dir():
                shutil.copytree(source, hidden)
            else:
                shutil.copy2(source, hidden)
            os.replace(hidden, target)
        finally:
            if hidden.is_dir():
                shutil.rmtree(hidden, ignore_errors=True)
            elif hidden.exists():
                hidden.unlink()
