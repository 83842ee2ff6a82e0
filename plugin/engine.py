"""Where the ForestFuel engine is, and what parameters it has.

The plugin never imports `forestfuel_core`: inside QGIS, pip wheels of rasterio, pyogrio and
pyproj would bind half to QGIS's own GDAL and PROJ. It runs the `forestfuel` command instead,
the way QGIS wraps GDAL, SAGA and GRASS. This module has no QGIS imports.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

ENGINE_RECORD = "engine.json"
"""Written into the installed plugin by `forestfuel qgis install`: {"command": [argv...]}."""

ENGINE_NAMES = (
    ("forestfuel.exe", "forestfuel.bat", "forestfuel") if os.name == "nt" else ("forestfuel",)
)

INSTALL_HINT = (
    "Install the engine (in a ForestFuel checkout: `bash scripts/setup.sh`, which makes "
    "`.venv/bin/forestfuel`), then run `forestfuel qgis install` to record it in the plugin, "
    "or set its path in Processing > Options > Providers > ForestFuel > Engine executable."
)

# Variables that QGIS (notably OSGeo4W on Windows) sets for its own Python, GDAL and PROJ.
# The engine has its own stack; inheriting these would point it at the wrong proj.db.
QGIS_ONLY_VARIABLES = (
    "PYTHONHOME",
    "PYTHONPATH",
    "GDAL_DATA",
    "GDAL_DRIVER_PATH",
    "PROJ_LIB",
    "PROJ_DATA",
)


class EngineError(Exception):
    """The engine is missing or failed; the message is meant for the user."""


class EngineNotFoundError(EngineError):
    pass


def find_engine(setting: str, plugin_dir: Path) -> list[str]:
    """The argument list that starts the engine.

    In order: the provider setting (a path to the `forestfuel` executable) when it is set; the
    command recorded at install (`engine.json` in the plugin folder); a `forestfuel`
    executable next to the plugin (its folder or its `bin/`); `forestfuel` on PATH.
    """
    if setting.strip():
        path = Path(setting.strip()).expanduser()
        if not _is_executable(path):
            raise EngineNotFoundError(
                f"The engine executable set in the ForestFuel provider "
                f"settings does not exist or cannot be run: {path}. " + INSTALL_HINT
            )
        return [str(path)]
    recorded = recorded_engine(plugin_dir)
    if recorded is not None:
        return recorded
    for folder in (plugin_dir, plugin_dir / "bin"):
        for name in ENGINE_NAMES:
            if _is_executable(folder / name):
                return [str(folder / name)]
    on_path = shutil.which("forestfuel")
    if on_path:
        return [on_path]
    raise EngineNotFoundError(
        "The ForestFuel engine (the `forestfuel` command) was not found. " + INSTALL_HINT
    )


def recorded_engine(plugin_dir: Path) -> list[str] | None:
    """The command in `engine.json`, or None when there is none or its program has gone."""
    try:
        record = json.loads((plugin_dir / ENGINE_RECORD).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    command = record.get("command") if isinstance(record, dict) else None
    if (
        not isinstance(command, list)
        or not command
        or not all(isinstance(part, str) for part in command)
        or not _is_executable(Path(command[0]))
    ):
        return None
    return command


def engine_environment() -> dict[str, str]:
    """The environment for the engine: this one without QGIS's own Python/GDAL/PROJ paths."""
    env = {key: value for key, value in os.environ.items() if key not in QGIS_ONLY_VARIABLES}
    env["PYTHONIOENCODING"] = "utf-8"
    return env


def subprocess_flags() -> int:
    """No console window for the child on Windows."""
    return getattr(subprocess, "CREATE_NO_WINDOW", 0) if sys.platform == "win32" else 0


def engine_config(command: list[str], timeout_s: float = 120.0) -> dict[str, Any]:
    """The engine's parameters (`forestfuel config --describe`): {section: {key: {"value",
    "choices", "doc"}}}, the default preset's values."""
    try:
        result = subprocess.run(
            [*command, "--progress", "none", "config", "--describe"],
            capture_output=True,
            text=True,
            encoding="utf-8",
            errors="replace",
            timeout=timeout_s,
            env=engine_environment(),
            stdin=subprocess.DEVNULL,
            creationflags=subprocess_flags(),
        )
    except OSError as exc:
        raise EngineNotFoundError(
            f"Cannot run the ForestFuel engine {command[0]}: {exc}. " + INSTALL_HINT
        ) from exc
    except subprocess.TimeoutExpired as exc:
        raise EngineError(
            f"`{' '.join(command)} config --describe` did not answer within {timeout_s:.0f} s"
        ) from exc
    if result.returncode != 0:
        raise EngineError(engine_message(result.stderr.splitlines(), result.returncode))
    try:
        return json.loads(result.stdout)["sections"]
    except (ValueError, KeyError, TypeError) as exc:
        raise EngineError(
            f"`forestfuel config --describe` printed no parameter description "
            f"({exc!r}); is the engine older than the plugin?"
        ) from exc


def engine_message(stderr_lines: list[str], returncode: int) -> str:
    """The user-facing reason for a failed run: the engine's `forestfuel: error: ...` line,
    else the end of what it wrote to stderr."""
    errors = [line.strip() for line in stderr_lines if line.startswith("forestfuel: error:")]
    if errors:
        return errors[-1]
    tail = "\n".join(line.rstrip() for line in stderr_lines[-20:] if line.strip())
    return f"The ForestFuel engine stopped with exit status {returncode}." + (
        f"\n{tail}" if tail else ""
    )


def _is_executable(path: Path) -> bool:
    return path.is_file() and os.access(path, os.X_OK)
