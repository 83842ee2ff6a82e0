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
        pytest.fail(f"{what}; CI and root runs must not skip the QGIS tests: {INSTALL_QGIS}",
                    pytrace=False)
    pytest.skip(f"{what}: {INSTALL_QGIS}")


try:
    import qgis.core  # noqa: F401
except ImportError:
    if qgis_required():
        pytest.fail(f"QGIS is not importable; CI and root runs must not skip the QGIS tests: "
                    f"{INSTALL_QGIS}", pytrace=False)
    pytest.skip(f"QGIS is not importable: {INSTALL_QGIS}", allow_module_level=True)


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
    path.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import sys
        sys.path.insert(0, {str(REPO_ROOT)!r})
        from forestfuel_core.cli import main
        sys.exit(main())
        """), encoding="utf-8")
    path.chmod(0o755)
    return path


@pytest.fixture(scope="session")
def fake_engine(tmp_path_factory) -> Path:
    """An executable running tests/qgis/fake_engine.py (the engine's protocol, no stages)."""
    path = tmp_path_factory.mktemp("fake-engine") / "forestfuel"
    path.write_text(f"#!{sys.executable}\n"
                    f"import runpy\n"
                    f"runpy.run_path({str(Path(__file__).with_name('fake_engine.py'))!r}, "
                    f"run_name='__main__')\n", encoding="utf-8")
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

    from plugin.provider import ENGINE_SETTING

    def set_engine(value: str) -> None:
        if ENGINE_SETTING in ProcessingConfig.settings:
            ProcessingConfig.setSettingValue(ENGINE_SETTING, value)

    yield set_engine
    set_engine("")
    QgsSettings().remove(f"Processing/Configuration/{ENGINE_SETTING}")


@pytest.fixture
def loaded_plugin(qgis_processing, qgis_iface, engine_executable, engine_setting):
    """The plugin loaded as the desktop loads it, running this checkout's engine."""
    import plugin

    instance = plugin.classFactory(qgis_iface)
    instance.initGui()
    engine_setting(str(engine_executable))
    instance.provider.refreshAlgorithms()
    yield instance
    instance.unload()


TREES = ((12.0, 12.0, 14.0, 2.5), (28.0, 10.0, 18.0, 3.0), (20.0, 26.0, 9.0, 2.0),
         (8.0, 32.0, 16.0, 2.8), (33.0, 31.0, 12.0, 2.2))
"""Synthetic trees of `small_chm`: x_m, y_m from the north-west corner, height_m, crown radius_m."""
SMALL_CHM_CRS = "EPSG:32633"


@pytest.fixture(scope="session")
def small_chm(tmp_path_factory) -> Path:
    """A 40 m x 40 m canopy height model (0.5 m cells, UTM 33N) with five Gaussian crowns.

    Written with QGIS's own GDAL bindings (pip's rasterio must not load into a QGIS process).
    """
    import numpy as np
    from osgeo import gdal, osr

    cell_m, size = 0.5, 80
    centres = (np.arange(size) + 0.5) * cell_m
    x, y = np.meshgrid(centres, centres)
    height = np.zeros((size, size))
    for tree_x, tree_y, tree_h, radius in TREES:
        height = np.maximum(height, tree_h * np.exp(-((x - tree_x) ** 2 + (y - tree_y) ** 2)
                                                    / (2 * (radius / 1.5) ** 2)))
    path = tmp_path_factory.mktemp("chm") / "chm.tif"
    dataset = gdal.GetDriverByName("GTiff").Create(str(path), size, size, 1, gdal.GDT_Float32)
    dataset.SetGeoTransform((500000.0, cell_m, 0.0, 5400040.0, 0.0, -cell_m))
    srs = osr.SpatialReference()
    srs.SetFromUserInput(SMALL_CHM_CRS)
    dataset.SetProjection(srs.ExportToWkt())
    band = dataset.GetRasterBand(1)
    band.SetNoDataValue(-9999.0)
    band.WriteArray(height.astype(np.float32))
    dataset = None
    return path
