"""The plugin's resources (icon, QML styles) and the post-processor that styles loaded outputs.

Processing does not apply sidecar .qml files to the layers it loads, so each output layer
gets a post-processor that loads its style from resources/styles/, then fits it to the layer:
a raster's colour ramp spans the layer's own value range, a graduated style gets classes from
the layer's values. Some layers get further named styles (Layer Properties > Style).
"""

from __future__ import annotations

from pathlib import Path

from qgis.core import (
    QgsColorRampShader,
    QgsGraduatedSymbolRenderer,
    QgsMapLayerStyle,
    QgsProcessingLayerPostProcessorInterface,
    QgsRasterBandStats,
    QgsRasterLayer,
    QgsSingleBandPseudoColorRenderer,
    QgsVectorLayer,
)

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


NAMED_STYLES = {"crowns": (("Species", "crowns"), ("Fuel load", "crowns_fuel"))}
"""Layers with more than one style: (name in the style manager, QML), the first the one shown."""
GRADUATED_CLASSES = 5
UNIT_SUFFIXES = {"_kg": " kg", "_m2": " m²", "_m": " m"}
"""Field name ending -> the unit in a graduated legend."""


def stretch_ramp(layer: QgsRasterLayer) -> None:
    """Spread a pseudocolour ramp over the layer's own range (exact band statistics), keeping
    its colours and their relative positions: a 13 m stand uses the whole ramp, as a 35 m one
    does. The legend labels are the stop values with the ramp's unit suffix."""
    renderer = layer.renderer()
    if not isinstance(renderer, QgsSingleBandPseudoColorRenderer):
        return
    stats = layer.dataProvider().bandStatistics(
        renderer.band(), QgsRasterBandStats.Min | QgsRasterBandStats.Max
    )
    low, high = stats.minimumValue, stats.maximumValue
    if not low < high:
        return  # empty or constant: keep the style's own range
    shader = renderer.shader().rasterShaderFunction()
    old_low, old_high = shader.minimumValue(), shader.maximumValue()
    suffix = shader.legendSettings().suffix() if shader.legendSettings() else ""
    precision = shader.labelPrecision()
    scale = (high - low) / (old_high - old_low)
    items = []
    for item in shader.colorRampItemList():
        value = low + (item.value - old_low) * scale
        items.append(
            QgsColorRampShader.ColorRampItem(value, item.color, f"{value:.{precision}f}{suffix}")
        )
    shader.setColorRampItemList(items)
    shader.setMinimumValue(low)
    shader.setMaximumValue(high)
    renderer.setClassificationMin(low)
    renderer.setClassificationMax(high)


def classify(layer: QgsVectorLayer) -> None:
    """Classes of a graduated style from the layer's own values (the style's method), with
    legend labels such as "12.5 – 40.0 kg" (the unit from the field's name). QGIS 3.22 does
    not read a label format back from a QML file, hence here."""
    renderer = layer.renderer()
    if not isinstance(renderer, QgsGraduatedSymbolRenderer):
        return
    unit = next(
        (
            unit
            for suffix, unit in UNIT_SUFFIXES.items()
            if renderer.classAttribute().endswith(suffix)
        ),
        "",
    )
    method = renderer.classificationMethod()
    method.setLabelFormat(f"%1 – %2{unit}")
    method.setLabelPrecision(1)
    method.setLabelTrimTrailingZeroes(False)
    renderer.updateClasses(layer, GRADUATED_CLASSES)


def load_style(layer, style: str) -> tuple[str, bool]:
    """Load resources/styles/STYLE.qml into `layer` and fit it to the layer's values."""
    message, loaded = layer.loadNamedStyle(str(style_path(style)))
    if loaded:
        if isinstance(layer, QgsRasterLayer):
            stretch_ramp(layer)
        elif isinstance(layer, QgsVectorLayer):
            classify(layer)
    return message, loaded


def add_named_styles(layer, style: str) -> None:
    """The further styles of `style` (NAMED_STYLES) in the layer's style manager, fitted to
    the layer; the one loaded stays current, under its name."""
    named = NAMED_STYLES.get(style)
    if not named:
        return
    manager = layer.styleManager()
    manager.renameStyle(manager.currentStyle(), named[0][0])
    for name, qml in named[1:]:
        other = layer.clone()
        load_style(other, qml)
        saved = QgsMapLayerStyle()
        saved.readFromLayer(other)
        manager.addStyle(name, saved)


class StyleLoader(QgsProcessingLayerPostProcessorInterface):
    """Loads one QML style into a layer once Processing has loaded it.

    The layer details keep only a C++ pointer: without a Python reference the object would
    be collected before Processing calls it, so every instance stays in `alive` (a few small
    objects per algorithm run).
    """

    alive: list[StyleLoader] = []

    def __init__(self, style: str):
        super().__init__()
        self.style = style
        self.qml = style_path(style)
        StyleLoader.alive.append(self)

    def postProcessLayer(self, layer, context, feedback) -> None:
        message, loaded = load_style(layer, self.style)
        if not loaded:
            feedback.pushWarning(f"Could not apply the style {self.qml.name}: {message}")
        else:
            add_named_styles(layer, self.style)
        layer.triggerRepaint()
