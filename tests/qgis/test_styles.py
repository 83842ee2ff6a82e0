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

RASTER_STYLES = ("chm", "elevation", "density")

LAYERS = {
    "crowns": (
        "Polygon?crs=EPSG:32633&field=tree_id:integer&field=species:string"
        "&field=fuel_kg:double&field=at_survey_edge:boolean",
        "categorizedSymbol",
    ),
    "crowns_fuel": (
        "Polygon?crs=EPSG:32633&field=tree_id:integer&field=species:string"
        "&field=fuel_kg:double&field=at_survey_edge:boolean",
        "graduatedSymbol",
    ),
    "treetops": (
        "Point?crs=EPSG:32633&field=tree_id:integer&field=height_m:double",
        "singleSymbol",
    ),
    "cameras": ("Point?crs=EPSG:32633&field=frame:integer", "singleSymbol"),
    "flight_path": ("LineString?crs=EPSG:32633", "singleSymbol"),
    "footprints": (
        "Polygon?crs=EPSG:32633&field=overlap_next:double&field=horizon_clamped:boolean",
        "RuleRenderer",
    ),
    "aoi": ("Polygon?crs=EPSG:32633", "singleSymbol"),
    "target": ("Point?crs=EPSG:32633", "singleSymbol"),
    "evaluation_matched": ("LineString?crs=EPSG:32633&field=distance_m:double", "singleSymbol"),
    "evaluation_missed": ("Point?crs=EPSG:32633&field=height_m:double", "singleSymbol"),
    "evaluation_false": ("Point?crs=EPSG:32633&field=height_m:double", "singleSymbol"),
    "tiles": ("Polygon?crs=EPSG:32633&field=problems:string", "RuleRenderer"),
    "chunks": ("Polygon?crs=EPSG:32633&field=status:string", "RuleRenderer"),
}


def test_every_style_is_tested():
    from plugin.styles import resources_dir

    styles = {path.stem for path in (resources_dir() / "styles").glob("*.qml")}
    assert styles == {*LAYERS, *RASTER_STYLES}


@pytest.mark.parametrize("style", sorted(LAYERS))
def test_vector_styles_load(style):
    uri, renderer = LAYERS[style]
    layer = QgsVectorLayer(uri, style, "memory")
    StyleLoader(style).postProcessLayer(layer, QgsProcessingContext(), QgsProcessingFeedback())
    assert layer.renderer().type() == renderer


@pytest.mark.parametrize(
    ("style", "field", "values"),
    [("tiles", "problems", ["", "overlaps b.las"]), ("chunks", "status", ["done", "failed"])],
)
def test_problem_tiles_and_failed_chunks_stand_out(style, field, values):
    from qgis.core import QgsFeature, QgsGeometry, QgsRenderContext

    layer = QgsVectorLayer(LAYERS[style][0], style, "memory")
    message, ok = layer.loadNamedStyle(str(style_path(style)))
    assert ok, message
    renderer = layer.renderer().clone()
    context = QgsRenderContext()
    renderer.startRender(context, layer.fields())
    labels = []
    for value in values:
        feature = QgsFeature(layer.fields())
        feature.setAttribute(field, value)
        feature.setGeometry(QgsGeometry.fromWkt("POLYGON((0 0, 1 0, 1 1, 0 1, 0 0))"))
        labels.append(
            [rule.label() for rule in renderer.rootRule().rulesForFeature(feature, context)]
        )
    renderer.stopRender(context)
    assert labels == [["No problem" if style == "tiles" else "Done"], [labels[1][0]]]
    assert labels[1][0].startswith(("Problem", "Failed"))


def test_crowns_by_species_with_fuel_labels():
    layer = QgsVectorLayer(LAYERS["crowns"][0], "crowns", "memory")
    message, ok = layer.loadNamedStyle(str(style_path("crowns")))
    assert ok, message
    assert layer.renderer().classAttribute() == "species"
    assert {category.value() for category in layer.renderer().categories()} >= {
        "conifer",
        "broadleaf",
    }
    assert layer.labelsEnabled()
    assert "fuel_kg" in layer.labeling().settings().fieldName
    context = QgsExpressionContext()
    feature = QgsFeature(layer.fields())
    for category in layer.renderer().categories():  # dashed where the survey cuts the crown
        outline = (
            category.symbol()
            .symbolLayer(0)
            .dataDefinedProperties()
            .property(QgsSymbolLayer.PropertyStrokeStyle)
        )
        assert outline.isActive()
        expression = QgsExpression(outline.expressionString())
        for at_edge, style in ((True, "dash"), (False, "solid")):
            feature["at_survey_edge"] = at_edge
            context.setFeature(feature)
            assert expression.evaluate(context) == style


@pytest.mark.parametrize("style", RASTER_STYLES)
def test_raster_ramps_span_the_layers_own_range(small_chm, style):
    """A 13 m stand uses the whole ramp as a 35 m one does; the legend reads in metres."""
    from qgis.core import QgsRasterBandStats

    layer = QgsRasterLayer(str(small_chm), "chm")
    StyleLoader(style).postProcessLayer(layer, QgsProcessingContext(), QgsProcessingFeedback())
    renderer = layer.renderer()
    assert renderer.type() == "singlebandpseudocolor"
    stats = layer.dataProvider().bandStatistics(1, QgsRasterBandStats.Min | QgsRasterBandStats.Max)
    ramp = renderer.shader().rasterShaderFunction().colorRampItemList()
    assert (ramp[0].value, ramp[-1].value) == (stats.minimumValue, stats.maximumValue)
    assert (renderer.classificationMin(), renderer.classificationMax()) == (
        stats.minimumValue,
        stats.maximumValue,
    )
    assert len({item.color.name() for item in ramp}) == len(ramp)
    labels = [label for label, _ in renderer.legendSymbologyItems()]
    unit = " points" if style == "density" else " m"
    assert all(label.endswith(unit) and not label.startswith("Band") for label in labels)
    assert labels[-1] == f"{stats.maximumValue:.{0 if style == 'density' else 1}f}{unit}"


def crowns_with_fuel(values_kg: list[float]) -> QgsVectorLayer:
    layer = QgsVectorLayer(LAYERS["crowns"][0], "crowns", "memory")
    for tree_id, fuel_kg in enumerate(values_kg):
        feature = QgsFeature(layer.fields())
        feature.setAttributes([tree_id, "conifer" if tree_id % 2 else "broadleaf", fuel_kg, False])
        layer.dataProvider().addFeature(feature)
    return layer


def test_crowns_have_a_second_style_by_fuel_classed_on_their_own_values():
    layer = crowns_with_fuel([1.5, 4.0, 9.0, 20.0, 35.0, 60.0, 90.0, 140.0, 200.0, 310.0])
    StyleLoader("crowns").postProcessLayer(layer, QgsProcessingContext(), QgsProcessingFeedback())
    manager = layer.styleManager()
    assert sorted(manager.styles()) == ["Fuel load", "Species"]
    assert manager.currentStyle() == "Species"
    assert layer.renderer().classAttribute() == "species"
    assert manager.setCurrentStyle("Fuel load")
    renderer = layer.renderer()
    assert renderer.type() == "graduatedSymbol" and renderer.classAttribute() == "fuel_kg"
    ranges = renderer.ranges()
    assert len(ranges) == 5
    assert ranges[0].lowerValue() == 1.5 and ranges[-1].upperValue() == 310.0
    assert ranges[-1].label() == f"{ranges[-1].lowerValue():.1f} – 310.0 kg"
    colors = [r.symbol().color() for r in ranges]  # pale to dark
    assert colors[0].lightness() > colors[-1].lightness()
    assert layer.labelsEnabled() and layer.labeling().settings().minimumScale == 1000


def test_species_by_hue_with_contrast_to_the_chm():
    """Conifer and broadleaf fills differ in hue and are saturated; the CHM ramp is grey."""
    layer = QgsVectorLayer(LAYERS["crowns"][0], "crowns", "memory")
    layer.loadNamedStyle(str(style_path("crowns")))
    fills = {c.value(): c.symbol().color() for c in layer.renderer().categories()}
    conifer, broadleaf = fills["conifer"], fills["broadleaf"]
    assert abs(conifer.hslHue() - broadleaf.hslHue()) > 90
    assert min(conifer.hslSaturation(), broadleaf.hslSaturation()) > 150
    chm = QgsRasterLayer("", "chm", "gdal")
    chm.loadNamedStyle(str(style_path("chm")))
    ramp = chm.renderer().shader().rasterShaderFunction().colorRampItemList()
    assert all(item.color.hslSaturation() < 20 for item in ramp)


@pytest.mark.parametrize(
    ("style", "field", "alias", "precision", "value", "shown"),
    [
        ("crowns", "height_max_m", "Height, top (m)", 2, 3.2659032344818115, "3.27"),
        ("crowns", "area_m2", "Crown area (m²)", 1, 12.3456, "12.3"),
        ("crowns", "fuel_kg", "Fuel load (kg)", 1, 141.2871, "141.3"),
        ("crowns", "species", "Species group", None, "conifer", "conifer"),
        ("treetops", "height_m", "Height (m)", 2, 13.491207122802734, "13.49"),
    ],
)
def test_fields_have_aliases_and_display_precision(style, field, alias, precision, value, shown):
    """What the attribute table shows: field names in words, values rounded."""
    fields = {
        "crowns": "&field=height_max_m:double&field=area_m2:double",
        "treetops": "&field=height_m:double",
    }[style]
    uri = ("Polygon" if style == "crowns" else "Point") + (
        "?crs=EPSG:32633&field=tree_id:integer&field=species:string&field=fuel_kg:double" + fields
    )
    layer = QgsVectorLayer(uri, style, "memory")
    message, ok = layer.loadNamedStyle(str(style_path(style)))
    assert ok, message
    index = layer.fields().indexOf(field)
    assert layer.attributeDisplayName(index) == alias
    setup = layer.editorWidgetSetup(index)
    if precision is not None:
        assert setup.type() == "Range" and setup.config()["Precision"] == precision
    formatter = QgsApplication.fieldFormatterRegistry().fieldFormatter(setup.type())
    assert formatter.representValue(layer, index, setup.config(), None, value) == shown


def test_labels_only_below_a_map_scale():
    """Fuel labels at 1:1000 and closer, treetop heights at 1:500 and closer: crowns a few
    metres wide are a few millimetres on screen there."""
    for style, uri, scale in (
        ("crowns", LAYERS["crowns"][0], 1000),
        ("treetops", LAYERS["treetops"][0], 500),
    ):
        layer = QgsVectorLayer(uri, style, "memory")
        layer.loadNamedStyle(str(style_path(style)))
        settings = layer.labeling().settings()
        assert layer.labelsEnabled()
        assert settings.scaleVisibility and settings.minimumScale == scale, style
        assert settings.maximumScale == 0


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
        {
            "CLOUD": str(cloud),
            "CHM": QgsProcessingOutputLayerDefinition(chm, QgsProject.instance()),
            "DSM": str(tmp_path / "dsm.tif"),
        },
        context,
        QgsProcessingFeedback(),
    )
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
    results, ok = algorithm.run(
        {"CHM": str(small_chm), "OUTPUT": str(trees)}, context, QgsProcessingFeedback()
    )
    assert ok
    assert results["CROWNS"] == f"{trees}|layername=tree_crowns"
    assert results["TREETOPS"] == f"{trees}|layername=tree_tops"
    to_load = context.layersToLoadOnCompletion()
    crowns = to_load[results["CROWNS"]]
    assert crowns.name == "Tree crowns"
    assert isinstance(crowns.postProcessor(), StyleLoader)
    assert crowns.postProcessor().qml.name == "crowns.qml"
    assert to_load[results["TREETOPS"]].postProcessor().qml.name == "treetops.qml"
