"""The "ForestFuel" Processing provider: its engine setting and its algorithms."""

from __future__ import annotations

from processing.core.ProcessingConfig import ProcessingConfig, Setting
from qgis.core import Qgis, QgsMessageLog, QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from .algorithms import ALGORITHMS
from .engine import EngineError, engine_config
from .settings import ENGINE_SETTING, engine_command
from .styles import icon_path
from .tiled import TILED_ALGORITHMS

LOG_TAG = "ForestFuel"


class ForestFuelProvider(QgsProcessingProvider):
    def __init__(self):
        super().__init__()
        self._warning = ""

    def id(self) -> str:
        return "forestfuel"

    def name(self) -> str:
        return "ForestFuel"

    def longName(self) -> str:
        return "ForestFuel: forest fuel load from a Google Earth Studio flight"

    def icon(self) -> QIcon:
        return QIcon(str(icon_path()))

    def svgIconPath(self) -> str:
        return str(icon_path())

    def load(self) -> bool:
        ProcessingConfig.settingIcons[self.name()] = self.icon()
        ProcessingConfig.addSetting(
            Setting(
                self.name(),
                ENGINE_SETTING,
                "Engine executable (the `forestfuel` command)",
                "",
                valuetype=Setting.FILE,
                placeholder="found automatically",
            )
        )
        ProcessingConfig.readSettings()
        self.refreshAlgorithms()
        return True

    def unload(self) -> None:
        ProcessingConfig.removeSetting(ENGINE_SETTING)

    def loadAlgorithms(self) -> None:
        """One instance of each algorithm, with the parameters and defaults the engine
        reports. Without an engine they are still listed and fail with how to install it."""
        config: dict = {}
        try:
            command = engine_command()
            config = engine_config(command)
            self._warning = ""
            QgsMessageLog.logMessage(f"ForestFuel engine: {' '.join(command)}", LOG_TAG, Qgis.Info)
        except EngineError as exc:
            self._warning = str(exc)
            QgsMessageLog.logMessage(self._warning, LOG_TAG, Qgis.Warning)
        except Exception as exc:  # noqa: BLE001 (raising here from C++ would abort QGIS)
            self._warning = f"Asking the ForestFuel engine for its parameters failed: {exc!r}"
            QgsMessageLog.logMessage(self._warning, LOG_TAG, Qgis.Critical)
        for algorithm in (*ALGORITHMS, *TILED_ALGORITHMS):
            self.addAlgorithm(algorithm(config))

    def warningMessage(self) -> str:
        return self._warning

    def supportedOutputRasterLayerExtensions(self) -> list[str]:
        return ["tif"]

    def defaultRasterFileExtension(self) -> str:
        return "tif"

    def supportedOutputVectorLayerExtensions(self) -> list[str]:
        return ["gpkg"]

    def defaultVectorFileExtension(self, hasGeometry: bool = True) -> str:
        return "gpkg"
