"""Tests that run inside real QGIS 3.22 (pytest-qgis in this process, qgis_process.bin in a
child). Without QGIS they are skipped with how to install it, except in CI or as root, where
`bash scripts/setup.sh --qgis` installs it: there a missing QGIS fails the run.
"""

from __future__ import annotations

import os
import shutil
import sys
import textwrap
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
QGIS_PROCESS = Path("/usr/bin/qgis_process.bin")
"""/usr/bin/qgis_process on Debian's 3.22 passes --noversioncheck, which this build rejects."""
INSTALL_QGIS = "install it with `sudo bash scripts/setup.sh --qgis` (Debian: qgis, python3-qgis)"


def qgis_required() -> bool:
    """CI and root runs can install QGIS, so they never skip its tests."""
    in_ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    return in_ci or (hasattr(os, "geteuid") and os.geteuid() == 0)


def missing(what: str) -> None:
    """Skip (a developer's machine) or fail (CI, root) because `what` is not installed."""
    if qgis_required():
        pytest.fail(
            f"{what}; CI and root runs must not skip the QGIS tests: {INSTALL_QGIS}", pytrace=False
        )
    pytest.skip(f"{what}: {INSTALL_QGIS}")


try:
    import qgis.core  # noqa: F401

    QGIS_MISSING = ""
except ImportError as exc:
    QGIS_MISSING = f"QGIS is not importable ({exc})"
    if qgis_required():
        pytest.fail(
            f"{QGIS_MISSING}; CI and root runs must not skip the QGIS tests: {INSTALL_QGIS}",
            pytrace=False,
        )


class QgisMissing(pytest.File):
    """Stands for a test module that cannot be imported without QGIS, and skips it."""

    def collect(self):
        pytest.skip(f"{QGIS_MISSING}: {INSTALL_QGIS}")


def pytest_pycollect_makemodule(module_path, parent):
    if QGIS_MISSING:
        return QgisMissing.from_parent(parent, path=module_path)
    return None


@pytest.fixture(autouse=True)
def _pytest_qgis_loaded(request):
    if not request.config.pluginmanager.hasplugin("pytest_qgis"):
        missing("pytest-qgis is not installed")


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.qgis)


@pytest.fixture(scope="session")
def engine_executable(tmp_path_factory) -> Path:
    """A `forestfuel` executable that runs this checkout's engine with this interpreter.

    (The shared virtualenv's own `forestfuel` may point at another checkout.)
    """
    path = tmp_path_factory.mktemp("engine") / "forestfuel"
    path.write_text(
        textwrap.dedent(f"""\
        #!{sys.executable}
        import sys
        sys.path.insert(0, {str(REPO_ROOT)!r})
        from forestfuel_core.cli import main
        if __name__ == "__main__":  # a tiled run's worker processes import this file
            sys.exit(main())
        """),
        encoding="utf-8",
    )
    path.chmod(0o755)
    return path


@pytest.fixture(scope="session")
def fake_engine(tmp_path_factory) -> Path:
    """An executable running tests/qgis/fake_engine.py (the engine's protocol, no stages)."""
    path = tmp_path_factory.mktemp("fake-engine") / "forestfuel"
    path.write_text(
        f"#!{sys.executable}\n"
        f"import runpy\n"
        f"runpy.run_path({str(Path(__file__).with_name('fake_engine.py'))!r}, "
        f"run_name='__main__')\n",
        encoding="utf-8",
    )
    path.chmod(0o755)
    return path


@pytest.fixture(scope="session")
def qgis_process() -> Path:
    if not QGIS_PROCESS.exists() and not shutil.which("qgis_process.bin"):
        missing("qgis_process.bin is not installed")
    return QGIS_PROCESS if QGIS_PROCESS.exists() else Path(shutil.which("qgis_process.bin"))


@pytest.fixture
def engine_setting(qgis_processing, engine_executable):
    """Sets the provider's engine setting (while the provider is loaded); reset afterwards."""
    from processing.core.ProcessingConfig import ProcessingConfig
    from qgis.core import QgsSettings

    from plugin.settings import ENGINE_SETTING

    def set_engine(value: str) -> None:
        if ENGINE_SETTING in ProcessingConfig.settings:
            ProcessingConfig.setSettingValue(ENGINE_SETTING, value)

    yield set_engine
    set_engine("")
    QgsSettings().remove(f"Processing/Configuration/{ENGINE_SETTING}")


@pytest.fixture(scope="session")
def _engine_config_once():
    """The provider asks the engine for `config --describe` on every load (seconds, as the engine
    imports its stages); the tests ask each engine once."""
    import functools

    import plugin.provider

    original = plugin.provider.engine_config
    cached = functools.cache(lambda command: original(list(command)))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(plugin.provider, "engine_config", lambda command: cached(tuple(command)))
        yield


@pytest.fixture
def loaded_plugin(
    qgis_processing, qgis_iface, engine_executable, engine_setting, _engine_config_once
):
    """The plugin loaded as the desktop loads it, running this checkout's engine."""
    import plugin

    instance = plugin.classFactory(qgis_iface)
    instance.initGui()
    engine_setting(str(engine_executable))
    instance.provider.refreshAlgorithms()
    yield instance
    instance.unload()


@pytest.fixture
def dialog(loaded_plugin, qgis_iface, monkeypatch):
    """Opens an algorithm's dialog as Processing does (the mock iface gets a browser model)."""
    from processing.gui.AlgorithmDialog import AlgorithmDialog
    from qgis.core import QgsApplication
    from qgis.gui import QgsBrowserGuiModel

    model = QgsBrowserGuiModel()
    monkeypatch.setattr(qgis_iface, "browserModel", lambda: model, raising=False)
    opened = []

    def open_dialog(name: str):
        algorithm = QgsApplication.processingRegistry().createAlgorithmById(f"forestfuel:{name}")
        opened.append(AlgorithmDialog(algorithm, False, None))
        return opened[-1]

    yield open_dialog
    for window in opened:
        window.close()


@pytest.fixture(scope="session")
def small_chm(tmp_path_factory) -> Path:
    """A small synthetic canopy height model with five trees (see qgis_samples.py)."""
    from qgis_samples import write_small_chm

    return write_small_chm(tmp_path_factory.mktemp("chm") / "chm.tif")
