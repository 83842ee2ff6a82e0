"""Atomic outputs: nothing half-written is ever left at a path the user asked for.

Every writer stages its files in a hidden temporary folder beside the destination and moves
them into place only when the whole step has succeeded.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it replaces `path`, on error it is removed.

    The temporary name keeps the suffix, so drivers that pick a format by extension still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    tmp.unlink()  # writers such as GDAL refuse to overwrite an empty non-dataset file
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextmanager
def atomic_output_dir(out_dir: str | Path) -> Iterator[Path]:
    """Yield a staging folder for a step that writes several files into `out_dir`.

    On success: if `out_dir` did not exist, the staging folder is renamed to it (one atomic
    step); otherwise each staged file replaces its namesake in `out_dir` (each file atomic,
    other files in `out_dir` untouched). On error the staging folder is deleted and `out_dir`
    is left as it was.
    """
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial.", dir=out_dir.parent))
    os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 would hide the results from others
    try:
        yield stage
        if not out_dir.exists():
            os.replace(stage, out_dir)
            return
        for staged in sorted(stage.rglob("*")):
            target = out_dir / staged.relative_to(stage)
            if staged.is_dir():
                target.mkdir(exist_ok=True)
            else:
                os.replace(staged, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
