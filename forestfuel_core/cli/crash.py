"""Crash reports: an unexpected exception becomes one line for the user and a file for us.

The traceback, the command line and the versions go into
$XDG_CACHE_HOME/forestfuel/crashes/ (or ~/.cache/..., else the temporary folder); the user
reads where it is and what went wrong in one line, never a bare traceback.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import sys
import tempfile
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

from forestfuel_core import __version__
from forestfuel_core.cli.info import LIBRARIES


def crash_folders() -> list[Path]:
    """Where a report may go, in order of preference."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return [Path(base) / "forestfuel" / "crashes", Path(tempfile.gettempdir())]


def write_crash_report(exc: BaseException, argv: Sequence[str] | None) -> Path | None:
    """Write the report of `exc` and return its path (None when no folder would take it)."""
    arguments = list(argv if argv is not None else sys.argv[1:])
    lines = [
        f"forestfuel {__version__} crash report",
        f"time: {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}",
        f"command: forestfuel {' '.join(arguments)}",
        f"python: {sys.version.split()[0]} ({sys.executable})",
        f"platform: {platform.platform()}",
        "libraries:",
    ]
    for name in LIBRARIES:
        try:
            lines.append(f"  {name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            lines.append(f"  {name} not installed")
    lines += ["", *traceback.format_exception(exc)]
    text = "\n".join(line.rstrip("\n") for line in lines) + "\n"
    for folder in crash_folders():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(prefix="forestfuel-crash-", suffix=".txt", dir=folder)
            with os.fdopen(fd, "w", encoding="utf-8") as report:
                report.write(text)
            return Path(name)
        except OSError:
            continue
    return None


def one_line(exc: BaseException, limit: int = 200) -> str:
    """`Type: first line of the message`, cut to `limit` characters."""
    message = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    text = f"{type(exc).__name__}: {message}" if message else type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."
