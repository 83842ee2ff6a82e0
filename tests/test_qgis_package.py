"""`forestfuel qgis package` and `forestfuel qgis install` (no QGIS needed)."""

from __future__ import annotations

import configparser
import json
import shutil
import zipfile
from pathlib import Path

import pytest

from forestfuel_core import __version__, qgis_package
from forestfuel_core.cli import main
from forestfuel_core.errors import InputError

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def plugin_zip(tmp_path) -> Path:
    assert main(["qgis", "package", "--out", str(tmp_path / "dist")]) == 0
    return tmp_path / "dist" / f"forestfuel-{__version__}.zip"


def test_zip_layout(plugin_zip):
    names = zipfile.ZipFile(plugin_zip).namelist()
    assert {name.split("/")[0] for name in names} == {"forestfuel"}
    assert not [
        name for name in names if "__pycache__" in name or name.endswith(".pyc") or "/." in name
    ]
    for required in (
        "__init__.py",
        "metadata.txt",
        "LICENSE",
        "provider.py",
        "algorithms.py",
        "resources/icons/forestfuel.svg",
        "resources/styles/chm.qml",
        "resources/styles/crowns.qml",
        "resources/styles/treetops.qml",
        "resources/styles/cameras.qml",
    ):
        assert f"forestfuel/{required}" in names, required
    source_modules = {path.name for path in (REPO_ROOT / "plugin").glob("*.py")}
    assert {
        name.split("/")[1] for name in names if name.count("/") == 1 and name.endswith(".py")
    } == source_modules


def test_zip_metadata_is_complete_and_points_at_its_icon(plugin_zip):
    with zipfile.ZipFile(plugin_zip) as zipped:
        parser = configparser.ConfigParser(interpolation=None)
        parser.optionxform = str
        parser.read_string(zipped.read("forestfuel/metadata.txt").decode("utf-8"))
        metadata = parser["general"]
        for field in (
            *qgis_package.REQUIRED_METADATA,
            "homepage",
            "tags",
            "category",
            "icon",
            "experimental",
            "hasProcessingProvider",
        ):
            assert metadata.get(field, "").strip(), field
        assert metadata["qgisMinimumVersion"] == "3.22"
        assert metadata["hasProcessingProvider"] == "yes"
        assert metadata["version"] == __version__
        assert f"forestfuel/{metadata['icon']}" in zipped.namelist()
        assert b"def classFactory(iface)" in zipped.read("forestfuel/__init__.py")


def test_zip_is_deterministic(plugin_zip, tmp_path):
    again = qgis_package.build_zip(tmp_path / "again")
    assert again.read_bytes() == plugin_zip.read_bytes()


def test_metadata_without_a_required_field_is_refused(tmp_path):
    root = tmp_path / "src"
    shutil.copytree(REPO_ROOT / "plugin", root / "plugin")
    shutil.copytree(REPO_ROOT / "resources", root / "resources")
    shutil.copy(REPO_ROOT / "LICENSE", root / "LICENSE")
    text = (REPO_ROOT / "metadata.txt").read_text(encoding="utf-8")
    (root / "metadata.txt").write_text(
        "\n".join(line for line in text.splitlines() if not line.startswith("tracker="))
    )
    with pytest.raises(InputError) as error:
        qgis_package.build_zip(tmp_path / "dist", root=root)
    assert error.value.field == "tracker"
    assert not (tmp_path / "dist").exists() or not list((tmp_path / "dist").iterdir())


def test_install_into_a_profile(tmp_path, monkeypatch):
    config_root = tmp_path / "qgis"
    monkeypatch.setenv("QGIS_CUSTOM_CONFIG_PATH", str(config_root))
    ini = config_root / "profiles" / "work" / "QGIS" / "QGIS3.ini"
    ini.parent.mkdir(parents=True)
    ini.write_text(
        "[qgis]\nsymbolsListGroupsIndex=0\n\n[PythonPlugins]\nforestfuel=false\n"
        "other=true\n\n[Processing]\nConfiguration\\X=1\n"
    )
    engine = tmp_path / "bin" / "forestfuel"
    engine.parent.mkdir()
    engine.write_text("#!/bin/sh\n")
    assert main(["qgis", "install", "--profile", "work", "--engine", str(engine)]) == 0
    target = config_root / "profiles" / "work" / "python" / "plugins" / "forestfuel"
    assert (target / "__init__.py").exists() and (target / "resources/styles/chm.qml").exists()
    assert json.loads((target / "engine.json").read_text())["command"] == [str(engine)]
    assert ini.read_text() == (
        "[qgis]\nsymbolsListGroupsIndex=0\n\n[PythonPlugins]\n"
        "forestfuel=true\nother=true\n\n[Processing]\n"
        "Configuration\\X=1\n"
    )
    # installing again replaces the plugin and leaves nothing staged beside it
    (target / "stale.py").write_text("")
    qgis_package.install("work", engine_command=[str(engine)])
    assert not (target / "stale.py").exists()
    assert sorted(path.name for path in target.parent.iterdir()) == ["forestfuel"]
    assert ini.read_text().count("forestfuel=true") == 1


def test_install_into_a_fresh_profile_records_this_engine(tmp_path, monkeypatch):
    monkeypatch.setenv("QGIS_CUSTOM_CONFIG_PATH", str(tmp_path))
    target = qgis_package.install()
    assert target == tmp_path / "profiles" / "default" / "python" / "plugins" / "forestfuel"
    command = json.loads((target / "engine.json").read_text())["command"]
    assert Path(command[0]).exists()
    assert (
        tmp_path / "profiles/default/QGIS/QGIS3.ini"
    ).read_text() == "[PythonPlugins]\nforestfuel=true\n"


def test_install_refuses_bad_profile_and_missing_engine(tmp_path):
    with pytest.raises(InputError):
        qgis_package.install("../elsewhere", config_root=tmp_path)
    with pytest.raises(InputError) as error:
        qgis_package.install(engine_command=[str(tmp_path / "none")], config_root=tmp_path)
    assert "engine executable not found" in str(error.value)
    assert not (tmp_path / "profiles").exists()


def test_default_config_root_follows_the_platform(monkeypatch, tmp_path):
    monkeypatch.delenv("QGIS_CUSTOM_CONFIG_PATH", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    monkeypatch.setattr(qgis_package.sys, "platform", "linux")
    assert qgis_package.qgis_config_root() == tmp_path / "QGIS" / "QGIS3"
