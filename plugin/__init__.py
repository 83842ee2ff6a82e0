"""ForestFuel for QGIS: a Processing provider over the `forestfuel` engine.

QGIS calls `classFactory` on start (the desktop with its `iface`, `qgis_process` with None).
Nothing is imported or registered until QGIS asks for it.
"""


def classFactory(iface):  # noqa: N802 (QGIS's name)
    from .forestfuel_plugin import ForestFuelPlugin

    return ForestFuelPlugin(iface)
