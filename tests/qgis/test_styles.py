"""The QML styles load into QGIS layers, and outputs are registered to load with them."""

from __future__ import annotations

import pytest
from qgis.core import (
    QgsApplication,
    QgsExpression,
    QgsExpressionContext,
    QgsFeature,
    QgsProcessingContext,
    QgsProcessingFeedback,
    QgsProcessingOutputLayerDefinition,
    QgsProject,
    QgsRasterLayer,
    QgsSymbolLayer,
    QgsVectorLayer,
)

from plugin.styles import StyleLoader, style_path

LAYERS = {
    "crowns": ("Polygon?crs=EPSG:32633&field=tree_id:integer&field=species:string"
               "&field=fuel_kg:double&field=at_survey_edge:boolean", "categorizedSymbol"),
    "treetops": ("Point?crs=EPSG:32633&field=tree_id:integer", "singleSymbol"),
    "cameras": ("Point?crs=EPSG:32633&field=frame:integer", "singleSymbol"),
    "flight_path": ("LineString?crs=EPSG:32633", "singleSymbol"),
    "footprints": ("Polygon?crs=EPSG:32633&field=overlap_next:double"
                   "&field=horizon_clamped:boolean", "RuleRenderer"),
    "aoi": ("Polygon?crs=EPSG:32633", "singleSymbol"),
    "target": ("Point?crs=EPSG:32633", "singleSymbol"),
}


def test_every_style_is_tested():
    from plugin.styles import resources_dir

    styles = {path.stem for path in (resources_dir() / "styles").glob("*.qml")}
    assert styles == {*LAYERS, "chm"}


@pytest.mark.parametrize("style", sorted(LAYERS))
def test_vector_styles_load(style):
    uri, renderer = LAYERS[style]
    layer = QgsVectorLayer(uri, style, "memory")
    StyleLoader(style).postProcessLayer(layer, QgsProcessingContext(), QgsProcessingFeedback())
    assert layer.renderer().type() == renderer


def test_crowns_by_species_with_fuel_labels():
    layer = QgsVectorLayer(LAYERS["crowns"][0], "crowns", "memory")
    message, ok = layer.loadNamedStyle(str(style_path("crowns")))
    assert ok, message
    assert layer.renderer().classAttribute() == "species"
    assert {category.value() for category in layer.renderer().categories()} >= {
        "conifer", "broadleaf"}
    assert layer.labelsEnabled()
    assert "fuel_kg" in layer.labeling().settings().fieldName
    context = QgsExpressionContext()
    feature = QgsFeature(layer.fields())
    for category in layer.renderer().categories():  # dashed where the survey cuts the crown
        outline = category.symbol().symbolLayer(0).dataDefinedProperties().property(
            QgsSymbolLayer.PropertyStrokeStyle)
        assert outline.isActive()
        expression = QgsExpression(outline.expressionString())
        for at_edge, style in ((True, "dash"), (False, "solid")):
            feature["at_survey_edge"] = at_edge
            context.setFeature(feature)
            assert expression.evaluate(context) == style


def test_chm_style_is_a_height_ramp(small_chm):
    layer = QgsRasterLayer(str(small_chm), "chm")
    StyleLoader("chm").postProcessLayer(layer, QgsProcessingContext(), QgsProcessingFeedback())
    renderer = layer.renderer()
    assert renderer.type() == "singlebandpseudocolor"
    ramp = renderer.shader().rasterShaderFunction().colorRampItemList()
    assert ramp[0].value == 0 and ramp[-1].value >= 30
    assert renderer.classificationMin() == 0


@pytest.fixture
def with_fake_engine(loaded_plugin, engine_setting, fake_engine):
    engine_setting(str(fake_engine))


def test_raster_destination_loads_with_its_style(with_fake_engine, tmp_path, small_chm):
    cloud = small_chm.with_name("cloud.laz")  # the fake engine does not read it
    cloud.write_bytes(b"")
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:canopy")
    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    chm = str(tmp_path / "chm.tif")
    results, ok = algorithm.run(
        {"CLOUD": str(cloud), "CHM": QgsProcessingOutputLayerDefinition(
            chm, QgsProject.instance()), "DSM": str(tmp_path / "dsm.tif")},
        context, QgsProcessingFeedback())
    assert ok
    assert sorted(path.name for path in tmp_path.iterdir()) == ["chm.tif", "dsm.tif"]
    assert results["CHM"] == chm and "DTM" not in results
    assert context.willLoadLayerOnCompletion(chm)
    styler = context.layerToLoadOnCompletionDetails(chm).postProcessor()
    assert isinstance(styler, StyleLoader)
    layer = QgsRasterLayer(str(small_chm), "chm")
    styler.postProcessLayer(layer, context, QgsProcessingFeedback())
    assert layer.renderer().type() == "singlebandpseudocolor"


def test_geopackage_layers_load_with_their_styles(with_fake_engine, tmp_path, small_chm):
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:segment")
    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    trees = tmp_path / "trees.gpkg"
    results, ok = algorithm.run({"CHM": str(small_chm), "OUTPUT": str(trees)}, context,
                                QgsProcessingFeedback())
    assert ok
    assert results["CROWNS"] == f"{trees}|layername=tree_crowns"
    assert results["TREETOPS"] == f"{trees}|layername=tree_tops"
    to_load = context.layersToLoadOnCompletion()
    crowns = to_load[results["CROWNS"]]
    assert crowns.name == "Tree crowns"
    assert isinstance(crowns.postProcessor(), StyleLoader)
    assert crowns.postProcessor().qml.name == "crowns.qml"
    assert to_load[results["TREETOPS"]].postProcessor().qml.name == "treetops.qml"
