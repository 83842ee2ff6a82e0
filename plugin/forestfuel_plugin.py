"""The plugin object QGIS holds: it registers the provider and removes it again."""

from __future__ import annotations

from qgis.core import QgsApplication


class ForestFuelPlugin:
    def __init__(self, iface):
        self.iface = iface  # kept for QGIS; never used, so qgis_process (iface None) works
        self.provider = None

    def initProcessing(self) -> None:
        """Register the provider; called by qgis_process alone and by initGui. Idempotent."""
        if self.provider is not None:
            return
        from .provider import ForestFuelProvider

        self.provider = ForestFuelProvider()
        QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self) -> None:
        self.initProcessing()

    def unload(self) -> None:
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
