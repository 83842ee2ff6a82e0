"""The QGIS plugin as an installable zip, and its installation into a QGIS profile.

The zip has one top folder, `forestfuel/`: the plugin package (plugin/), metadata.txt,
LICENSE, the icon and the QML styles. Installing copies the same files into
`<QGIS config>/profiles/<profile>/python/plugins/forestfuel`, records which engine to run
(engine.json) and enables the plugin in the profile's QGIS3.ini. Nothing here imports QGIS.
"""

from __future__ import annotations

import configparser
import json
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

from forestfuel_core import __version__
from forestfuel_core.atomic import atomic_file, check_output
from forestfuel_core.errors import ForestFuelError, InputError

PLUGIN_NAME = "forestfuel"
"""The plugin's folder name in a QGIS profile and the top folder of the zip."""
SOURCE_ROOT = Path(__file__).resolve().parents[1]
ENGINE_RECORD = "engine.json"
"""Read by plugin/engine.py: {"command": [argv...]}, how the plugin starts the engine."""

REQUIRED_METADATA = (
    "name",
    "qgisMinimumVersion",
    "description",
    "about",
    "version",
    "author",
    "email",
    "repository",
    "tracker",
)
"""What the plugins.qgis.org validator refuses a plugin without."""
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
"""Every entry gets this time stamp, so the same sources make the same zip."""


def plugin_files(root: Path = SOURCE_ROOT) -> list[tuple[Path, str]]:
    """Each file of the plugin and its path below the plugin folder, sorted by that path."""
    if not (root / "plugin" / "__init__.py").is_file():
        raise ForestFuelError(
            f"no QGIS plugin sources in {root} (plugin/__init__.py); "
            "`forestfuel qgis` works from a source checkout or an editable "
            "install (bash scripts/setup.sh)"
        )
    files = [(root / "metadata.txt", "metadata.txt"), (root / "LICENSE", "LICENSE")]
    files += [
        (path, path.relative_to(root / "plugin").as_posix())
        for path in _tree(root / "plugin")
        if path.suffix == ".py"
    ]
    files += [
        (path, path.relative_to(root).as_posix())
        for folder in ("resources/icons", "resources/styles")
        for path in _tree(root / folder)
        if path.suffix in (".svg", ".png", ".qml")
    ]
    for path, _ in files:
        if not path.is_file():
            raise ForestFuelError(f"{path}: missing from the plugin sources")
    return sorted(files, key=lambda item: item[1])


def read_metadata(path: Path = SOURCE_ROOT / "metadata.txt") -> dict[str, str]:
    """The [general] section of metadata.txt, checked for the fields QGIS's plugin
    repository requires and for the engine's version."""
    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str
    try:
        parser.read_string(path.read_text(encoding="utf-8"), source=str(path))
    except (OSError, configparser.Error) as exc:
        raise InputError(f"cannot read plugin metadata: {exc}", path) from exc
    if not parser.has_section("general"):
        raise InputError("no [general] section", path)
    metadata = dict(parser["general"])
    for field in REQUIRED_METADATA:
        if not metadata.get(field, "").strip():
            raise InputError("required by plugins.qgis.org but missing", path, field)
    if metadata["version"] != __version__:
        raise InputError(
            f"plugin version {metadata['version']} differs from the engine's {__version__}",
            path,
            "version",
        )
    return metadata


def build_zip(out_dir: str | Path, root: Path = SOURCE_ROOT) -> Path:
    """Write `forestfuel-<version>.zip` into `out_dir`; returns its path."""
    metadata = read_metadata(root / "metadata.txt")
    target = Path(out_dir) / f"{PLUGIN_NAME}-{metadata['version']}.zip"
    with atomic_file(target) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zipped:
        for path, name in plugin_files(root):
            entry = zipfile.ZipInfo(f"{PLUGIN_NAME}/{name}", date_time=ZIP_DATE)
            entry.external_attr = 0o644 << 16
            entry.compress_type = zipfile.ZIP_DEFLATED
            zipped.writestr(entry, path.read_bytes())
    return target


def qgis_config_root() -> Path:
    """QGIS's settings root: QGIS_CUSTOM_CONFIG_PATH when set, else the platform's default."""
    custom = os.environ.get("QGIS_CUSTOM_CONFIG_PATH")
    if custom:
        return Path(custom)
    if sys.platform == "win32":
        return (
            Path(os.environ.get("APPDATA", Path.home() / "AppData" / "Roaming")) / "QGIS" / "QGIS3"
        )
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Application Support" / "QGIS" / "QGIS3"
    data_home = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(data_home) / "QGIS" / "QGIS3"


def default_engine_command() -> list[str]:
    """How this engine is started: the `forestfuel` script beside this Python, else the one
    on PATH, else this Python with `-m forestfuel_core`."""
    scripts = Path(sys.executable).parent
    for name in ("forestfuel.exe", "forestfuel") if sys.platform == "win32" else ("forestfuel",):
        if (scripts / name).is_file():
            return [str(scripts / name)]
    on_path = shutil.which("forestfuel")
    if on_path:
        return [str(Path(on_path).resolve())]
    return [sys.executable, "-m", "forestfuel_core"]


def install(
    profile: str = "default",
    engine_command: list[str] | None = None,
    config_root: Path | None = None,
    root: Path = SOURCE_ROOT,
) -> Path:
    """Install the plugin into a QGIS profile, record the engine and enable the plugin.

    Replaces an installed ForestFuel plugin in one rename. Returns the plugin folder.
    """
    read_metadata(root / "metadata.txt")
    command = engine_command or default_engine_command()
    if not Path(command[0]).is_file():
        raise InputError("engine executable not found", command[0])
    if not profile or any(part in profile for part in ("/", "\\", "..")):
        raise InputError(f"not a profile name: {profile!r}", field="profile")
    profile_dir = (config_root or qgis_config_root()) / "profiles" / profile
    plugins_dir = profile_dir / "python" / "plugins"
    where = "QGIS_CUSTOM_CONFIG_PATH" if os.environ.get("QGIS_CUSTOM_CONFIG_PATH") else "profile"
    check_output(plugins_dir, "dir", field=where)
    check_output(profile_dir / "QGIS" / "QGIS3.ini", "file", field=where)
    plugins_dir.mkdir(parents=True, exist_ok=True)
    target = plugins_dir / PLUGIN_NAME
    stage = Path(tempfile.mkdtemp(prefix=f".{PLUGIN_NAME}.install.", dir=plugins_dir))
    try:
        staged = stage / PLUGIN_NAME
        for path, name in plugin_files(root):
            (staged / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, staged / name)
        (staged / ENGINE_RECORD).write_text(
            json.dumps({"command": command, "engine_version": __version__}, indent=2) + "\n",
            encoding="utf-8",
        )
        previous = stage / "previous"
        if target.exists():
            os.replace(target, previous)
        try:
            os.replace(staged, target)
        except OSError:
            if previous.exists():
                os.replace(previous, target)
            raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    enable_plugin(profile_dir / "QGIS" / "QGIS3.ini")
    return target


def enable_plugin(ini_path: Path) -> None:
    """Set `forestfuel=true` in the [PythonPlugins] section of a QGIS3.ini.

    Edits the one line and keeps every other line as it is: the file is QSettings' format,
    which a general INI writer would reformat.
    """
    ini_path.parent.mkdir(parents=True, exist_ok=True)
    lines = ini_path.read_text(encoding="utf-8").splitlines() if ini_path.exists() else []
    entry = f"{PLUGIN_NAME}=true"
    section = next((i for i, line in enumerate(lines) if line.strip() == "[PythonPlugins]"), None)
    if section is None:
        lines += ["", "[PythonPlugins]", entry] if lines else ["[PythonPlugins]", entry]
    else:
        end = next(
            (i for i in range(section + 1, len(lines)) if lines[i].strip().startswith("[")),
            len(lines),
        )
        keys = [
            i for i in range(section + 1, end) if lines[i].split("=", 1)[0].strip() == PLUGIN_NAME
        ]
        if keys:
            lines[keys[0]] = entry
        else:
            lines.insert(section + 1, entry)
    with atomic_file(ini_path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _tree(folder: Path) -> list[Path]:
    """Files under `folder`, without caches, compiled files or hidden entries."""
    return [
        path
        for path in folder.rglob("*")
        if path.is_file()
        and path.suffix != ".pyc"
        and not any(
            part.startswith(".") or part == "__pycache__" for part in path.relative_to(folder).parts
        )
    ]
