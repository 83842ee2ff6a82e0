"""The plugin's resources (icon, QML styles) and the post-processor that styles loaded outputs.

Processing does not apply sidecar .qml files to the layers it loads, so each output layer
gets a post-processor that loads its style from resources/styles/.
"""

from __future__ import annotations

from pathlib import Path

from qgis.core import QgsProcessingLayerPostProcessorInterface

PLUGIN_DIR = Path(__file__).resolve().parent


def resources_dir() -> Path:
    """resources/ inside the installed plugin, or beside plugin/ in a source checkout."""
    for candidate in (PLUGIN_DIR / "resources", PLUGIN_DIR.parent / "resources"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"no resources folder in or beside {PLUGIN_DIR}")


def icon_path() -> Path:
    return resources_dir() / "icons" / "forestfuel.svg"


def style_path(style: str) -> Path:
    return resources_dir() / "styles" / f"{style}.qml"


class StyleLoader(QgsProcessingLayerPostProcessorInterface):
    """Loads one QML style into a layer once Processing has loaded it.

    The layer details keep only a C++ pointer: without a Python reference the object would
    be collected before Processing calls it, so every instance stays in `alive` (a few small
    objects per algorithm run).
    """

    alive: list[StyleLoader] = []

    def __init__(self, style: str):
        super().__init__()
        self.qml = style_path(style)
        StyleLoader.alive.append(self)

    def postProcessLayer(self, layer, context, feedback) -> None:
        message, loaded = layer.loadNamedStyle(str(self.qml))
        if not loaded:
            feedback.pushWarning(f"Could not apply the style {self.qml.name}: {message}")
        layer.triggerRepaint()
