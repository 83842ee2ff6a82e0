"""The pipeline's outputs as a map, rendered by QGIS: each pipeline algorithm runs the real
engine, its layers load with their styles as Processing loads them, and the map is drawn far
out, close up and over the whole stand. Checked: the CHM ramp spans the CHM's own heights,
crowns show in their species hues on the grey CHM, labels only close up.

With FORESTFUEL_DOCS_IMAGES=docs/images the maps are also saved there (the README's).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from qgis.core import (
    QgsMapRendererSequentialJob,
    QgsMapSettings,
    QgsProcessingContext,
    QgsProcessingFeedback,
    QgsProcessingUtils,
    QgsProject,
    QgsRasterLayer,
    QgsRectangle,
    QgsVectorLayer,
)
from qgis.PyQt.QtCore import QSize
from qgis.PyQt.QtGui import QColor

from plugin.styles import style_path

DATA = Path(__file__).parents[1] / "data"
KOOTENAY_CHM = DATA / "ForestTools" / "kootenayCHM.tif"
MIXED_CONIFER = DATA / "lidR" / "MixedConifer.laz"
MAP_SIZE_PX = (900, 700)
CLOSE_SCALE = 400.0
"""A scale at which the fuel (1:1000) and treetop height (1:500) labels show."""
FAR_SCALE = 5000.0
"""A scale at which none shows."""


def run_and_load(name: str, parameters: dict) -> dict[str, object]:
    """Run forestfuel:NAME and load its layers as Processing does when it finishes (each
    with its post-processor, i.e. its style); {layer name: layer}."""
    from qgis.core import QgsApplication

    algorithm = QgsApplication.processingRegistry().createAlgorithmById(f"forestfuel:{name}")
    context, feedback = QgsProcessingContext(), QgsProcessingFeedback()
    project = QgsProject.instance()
    context.setProject(project)
    results, ok = algorithm.run(parameters, context, feedback)
    assert ok, results
    layers = {}
    for uri, details in context.layersToLoadOnCompletion().items():
        raster = details.layerTypeHint == QgsProcessingUtils.LayerHint.Raster
        layer = (
            QgsRasterLayer(uri, details.name)
            if raster
            else QgsVectorLayer(uri, details.name, "ogr")
        )
        assert layer.isValid(), uri
        project.addMapLayer(layer)
        details.postProcessor().postProcessLayer(layer, context, feedback)
        layers[details.name] = layer
    return layers


def render(layers: list, extent: QgsRectangle, scale: float | None = None):
    """The map image of `layers` (top first) over `extent`, or around its centre at
    1:`scale`; (image, labels drawn)."""
    settings = QgsMapSettings()
    settings.setLayers(layers)
    settings.setDestinationCrs(layers[-1].crs())
    settings.setOutputSize(QSize(*MAP_SIZE_PX))
    settings.setOutputDpi(96)
    settings.setBackgroundColor(QColor("white"))
    settings.setExtent(extent)
    if scale is not None:
        visible = settings.visibleExtent()
        factor = scale / settings.scale()
        visible.scale(factor)
        settings.setExtent(visible)
    job = QgsMapRendererSequentialJob(settings)
    job.start()
    job.waitForFinished()
    labels = job.takeLabelingResults().labelsWithinRect(settings.visibleExtent())
    return job.renderedImage(), len(labels), settings.scale()


def hue_share(image, hue: int, tolerance: int = 15) -> float:
    """Share of the pixels whose hue is within `tolerance` of `hue` and that are coloured."""
    step, hits, total = 3, 0, 0
    for y in range(0, image.height(), step):
        for x in range(0, image.width(), step):
            colour = QColor(image.pixel(x, y))
            total += 1
            if colour.hslSaturation() > 60 and abs(colour.hslHue() - hue) <= tolerance:
                hits += 1
    return hits / total


def chm_range(path: Path) -> tuple[float, float]:
    """The raster's exact minimum and maximum, read with GDAL (not through QGIS)."""
    from osgeo import gdal

    dataset = gdal.Open(str(path))
    low, high = dataset.GetRasterBand(1).ComputeRasterMinMax(False)
    return low, high


def save(image, tmp_path: Path, name: str) -> Path:
    path = tmp_path / f"{name}.png"
    assert image.save(str(path))
    folder = os.environ.get("FORESTFUEL_DOCS_IMAGES")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, Path(folder) / path.name)
    return path


def hues(style: str) -> dict[str, int]:
    """The crown style's fill hue per species."""
    layer = QgsVectorLayer("Polygon?field=species:string", "hues", "memory")
    layer.loadNamedStyle(str(style_path(style)))
    return {
        c.value(): c.symbol().color().hslHue() for c in layer.renderer().categories() if c.value()
    }


FAMILIES = {
    "fuel_from_chm": lambda inputs: {"CHM": str(inputs.copy(KOOTENAY_CHM))},
    "fuel_from_cloud": lambda inputs: {
        "CLOUD": str(MIXED_CONIFER),
        "RASTER_HEIGHT_NORMALIZED": True,
        "RASTER_CELL_SIZE_M": 0.5,
    },
    "fuel_from_ges": lambda inputs: {
        "TRACK": str(inputs.ges_export()),
        "RECONSTRUCTION_BACKEND": 1,
    },  # mvs
}


class Inputs:
    """Inputs made on demand (a synthetic GES export takes a while)."""

    def __init__(self, folder: Path, engine: Path):
        self.folder, self.engine = folder, engine

    def copy(self, path: Path) -> Path:
        """A copy of test data (QGIS and GDAL may write statistics beside a raster)."""
        return Path(shutil.copy(path, self.folder / path.name))

    def ges_export(self) -> Path:
        from qgis_samples import write_ges_export

        return write_ges_export(self.folder / "export", self.engine)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_pipeline_outputs_as_a_map(loaded_plugin, engine_executable, tmp_path, family):
    parameters = {
        **FAMILIES[family](Inputs(tmp_path, engine_executable)),
        "OUTPUT": str(tmp_path / "run"),
    }
    layers = run_and_load(family, parameters)
    try:
        chm, crowns, tops = (
            layers[name] for name in ("Canopy height model", "Tree crowns", "Treetops")
        )
        # the ramp spans the CHM's own heights
        renderer = chm.renderer()
        low, high = chm_range(tmp_path / "run" / "chm.tif")
        assert renderer.classificationMin() == pytest.approx(low, abs=1e-4)
        assert renderer.classificationMax() == pytest.approx(high, abs=1e-4)
        ramp = renderer.shader().rasterShaderFunction().colorRampItemList()
        assert ramp[0].value == pytest.approx(low, abs=1e-4)
        assert ramp[-1].value == pytest.approx(high, abs=1e-4)
        assert ramp[-1].label == f"{high:.1f} m"
        # labels only close up
        assert crowns.labeling().settings().scaleVisibility
        assert crowns.labeling().settings().minimumScale == 1000
        assert tops.labeling().settings().minimumScale == 500
        # the aliases reached the GeoPackage layer
        assert crowns.attributeDisplayName(crowns.fields().indexOf("fuel_kg")) == "Fuel load (kg)"
        stack = [tops, crowns, chm]
        _, far_labels, far_scale = render(stack, chm.extent(), FAR_SCALE)
        assert far_scale == pytest.approx(FAR_SCALE, rel=0.01) and far_labels == 0
        _, labels, scale = render(stack, chm.extent(), CLOSE_SCALE)
        assert scale == pytest.approx(CLOSE_SCALE, rel=0.01) and labels > 0
        image, _, _ = render(stack, chm.extent())  # the whole stand
        seen = {species: hue_share(image, hue) for species, hue in hues("crowns").items()}
        assert sum(seen.values()) > 0.01, seen  # crowns in their hues on the grey CHM
        assert sum(seen.values()) < 0.9  # and the CHM shows between them
        save(image, tmp_path, f"qgis_{family}")
    finally:
        QgsProject.instance().removeAllMapLayers()


def test_flight_plan_as_a_map(loaded_plugin, engine_executable, tmp_path):
    """The planner's preview loads styled: cameras, path, footprints, area and target, all
    drawn (the map in docs/images)."""
    parameters = {
        "TARGET": "500000.0,5400000.0 [EPSG:32633]",
        "GROUND_M": 312.5,
        "OUTPUT": str(tmp_path / "stand.esp"),
        "PREVIEW": str(tmp_path / "stand_preview.gpkg"),
    }
    layers = run_and_load("plan_point", parameters)
    try:
        names = (
            "Planned target",
            "Planned cameras",
            "Planned flight path",
            "Planned footprints",
            "Planned area",
        )
        assert set(names) <= set(layers)
        stack = [layers[name] for name in names]
        assert layers["Planned cameras"].featureCount() >= 2
        extent = QgsRectangle(layers["Planned footprints"].extent())
        extent.combineExtentWith(layers["Planned cameras"].extent())
        extent.scale(1.1)
        image, _, _ = render(stack, extent)
        coloured = sum(
            QColor(image.pixel(x, y)) != QColor("white")
            for y in range(0, image.height(), 4)
            for x in range(0, image.width(), 4)
        )
        assert coloured > 0.05 * (image.width() // 4) * (image.height() // 4)
        save(image, tmp_path, "qgis_plan_point")
    finally:
        QgsProject.instance().removeAllMapLayers()
