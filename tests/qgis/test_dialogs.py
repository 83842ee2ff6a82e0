"""The algorithm dialogs as a forester meets them: built with Processing's own AlgorithmDialog
and BatchAlgorithmDialog (offscreen), read through their widgets: which inputs are required,
the order of the parameters, the labels of the choice lists, the defaults in every field,
label lengths, help; and a batch run over two canopy height models."""

from __future__ import annotations

from pathlib import Path

import pytest
from qgis.core import (
    QgsApplication,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProject,
)

from plugin.algorithm import README_URL

PIPELINES = {"fuel_from_ges": "TRACK", "fuel_from_cloud": "CLOUD", "fuel_from_chm": "CHM"}
"""Each pipeline algorithm and its one input."""
REQUIRED_INPUTS = {
    **PIPELINES,
    "plan_point": "TARGET",
    "plan_area": "AOI",
    "track": "TRACK",
    "reconstruct": "EXPORT",
    "align": "TRACK",
    "canopy": "CLOUD",
    "segment": "CHM",
    "fuel": "CROWNS",
    "evaluate": "DETECTED",
}
TILED = ("catalog", "fuel_from_tiles")
"""Their input is files or folders (INPUTS or PATHS), checked when the dialog runs."""
MAX_LABEL_CHARACTERS = 60
"""Longer labels (a check box's text does not wrap) widen the dialog past its default size."""
OPTIONAL_WITHOUT_DEFAULT = {
    "RECON",
    "CRS",
    "ALIGN_CRS",
    "OUT_CRS",
    "CONFIG_FILE",
    "FOOTAGE",
    "TRAJECTORY",
    "LATITUDE",
    "GROUND_M",
    "DEM",
    "NAME",
    "RECONSTRUCTION_PILONG_WEIGHTS",
    "REFERENCE",
    "REFERENCE_LAYER",
    "REFERENCE_CRS",
    "MAX_DISTANCE_M",
    "TREE_ID",
    "INPUTS",
    "PATHS",
    "SCHEDULER",
}
"""Optional parameters whose empty field means something, which their label says."""


def wrappers(window) -> dict:
    return window.mainWidget().wrappers


def label_of(wrapper) -> str:
    """The text beside the widget; a check box carries it itself."""
    from qgis.PyQt.QtWidgets import QCheckBox

    label = wrapper.wrappedLabel()
    if label is not None:
        return label.text()
    widget = wrapper.wrappedWidget()
    return (widget if isinstance(widget, QCheckBox) else widget.findChild(QCheckBox)).text()


def algorithm(name: str):
    return QgsApplication.processingRegistry().algorithmById(f"forestfuel:{name}")


@pytest.mark.parametrize("name", sorted(REQUIRED_INPUTS))
def test_the_required_input_is_required(dialog, name):
    window = dialog(name)
    input_name = REQUIRED_INPUTS[name]
    definition = algorithm(name).parameterDefinition(input_name)
    assert not definition.flags() & QgsProcessingParameterDefinition.FlagOptional
    assert "[optional]" not in label_of(wrappers(window)[input_name])


def test_each_pipeline_shows_only_what_applies_to_its_input(loaded_plugin):
    names = {name: {d.name() for d in algorithm(name).parameterDefinitions()} for name in PIPELINES}
    inputs = set(PIPELINES.values())
    for name, own_input in PIPELINES.items():
        assert names[name] & inputs == {own_input}, name
    chm, cloud, ges = names["fuel_from_chm"], names["fuel_from_cloud"], names["fuel_from_ges"]
    assert not any(n.startswith(("RECONSTRUCTION_", "ALIGN_")) for n in chm | cloud)
    assert "RASTER_CELL_SIZE_M" not in chm and "RASTER_TERRAIN" not in chm
    assert {"RASTER_FILL_HOLES", "RASTER_MIN_HEIGHT_M"} <= chm  # they do apply to a CHM
    assert "RASTER_HEIGHT_NORMALIZED" in cloud and "RASTER_HEIGHT_NORMALIZED" not in ges
    assert "CRS" in cloud and "CRS" not in ges | chm  # a cloud's own CRS
    assert {"RECON", "RECONSTRUCTION_BACKEND", "ALIGN_CRS"} <= ges


def test_parameters_in_a_foresters_order(loaded_plugin):
    """Input, area/CRS, tree detection, species and fuel, then reconstruction; the forestry
    choices outside the Advanced section, and first within it too."""
    definitions = algorithm("fuel_from_ges").parameterDefinitions()
    order = [d.name() for d in definitions]
    assert (
        order.index("TRACK")
        < order.index("ALIGN_CRS")
        < order.index("SEGMENTATION_TREETOPS")
        < order.index("FUEL_SPECIES_RULE")
        < order.index("RECONSTRUCTION_BACKEND")
    )
    advanced = [
        d.name().split("_")[0]
        for d in definitions
        if d.flags() & QgsProcessingParameterDefinition.FlagAdvanced
        and d.name() not in ("PRESET", "CONFIG_FILE")
    ]
    sections = list(dict.fromkeys(advanced))
    assert sections == ["RASTER", "SEGMENTATION", "FUEL", "RECONSTRUCTION", "ALIGN"]
    main = [
        d.name()
        for d in definitions
        if not d.flags() & QgsProcessingParameterDefinition.FlagAdvanced and not d.isDestination()
    ]
    assert main == [
        "TRACK",
        "RECON",
        "ALIGN_CRS",
        "RASTER_CELL_SIZE_M",
        "SEGMENTATION_TREETOPS",
        "SEGMENTATION_MIN_TREE_HEIGHT_M",
        "FUEL_SPECIES_RULE",
        "RECONSTRUCTION_BACKEND",
        "PRESET",
    ]


def test_choice_lists_show_the_engines_labels(dialog, engine_executable):
    """What the combo boxes list is the engine's labels (`config --describe`), never a key."""
    from qgis.PyQt.QtWidgets import QComboBox

    from plugin.engine import engine_config

    described = engine_config([str(engine_executable)])
    by_parameter = {
        f"{section}_{key.replace('.', '_')}".upper(): entry
        for section, keys in described.items()
        for key, entry in keys.items()
    }
    window = dialog("fuel_from_ges")
    seen = 0
    for name, wrapper in wrappers(window).items():
        definition = window.algorithm().parameterDefinition(name)
        if not isinstance(definition, QgsProcessingParameterEnum) or name == "PRESET":
            continue
        entry = by_parameter[name]
        combo = wrapper.wrappedWidget()
        assert isinstance(combo, QComboBox), name
        shown = [combo.itemText(i) for i in range(combo.count())]
        assert shown == [entry["labels"][choice] for choice in entry["choices"]], name
        assert combo.currentText() == entry["labels"][entry["value"]]  # the default
        assert not set(shown) & set(entry["choices"]), name
        seen += 1
    assert seen >= 6


@pytest.mark.parametrize("name", sorted({*REQUIRED_INPUTS, *TILED}))
def test_every_field_shows_its_default(dialog, name):
    """Numbers, switches and choices show the value the engine will use, never "Not set";
    only parameters whose emptiness means something (said in the label) are empty."""
    window = dialog(name)
    for parameter, wrapper in wrappers(window).items():
        definition = window.algorithm().parameterDefinition(parameter)
        optional = bool(definition.flags() & QgsProcessingParameterDefinition.FlagOptional)
        if definition.isDestination():
            continue
        if not optional and definition.defaultValue() is None:  # an input the user gives
            assert "[optional]" not in label_of(wrapper), parameter
            continue
        if parameter in OPTIONAL_WITHOUT_DEFAULT:
            assert optional, parameter
            continue
        value = wrapper.parameterValue()
        assert value is not None and value != "" and str(value) != "NULL", parameter
        assert value == definition.defaultValue(), parameter


def test_the_plans_defaults_are_the_engines(dialog, engine_executable):
    from plugin.engine import engine_config

    plan = engine_config([str(engine_executable)])["plan"]
    window = dialog("plan_point")
    shown = wrappers(window)
    for key, entry in plan.items():
        value = shown[f"PLAN_{key.upper()}"].parameterValue()
        if entry["choices"]:
            assert entry["choices"][value] == entry["value"], key
        else:
            assert value == entry["value"], key
    assert "PRESET" not in shown  # the presets do not change a plan


@pytest.mark.parametrize("name", sorted({*REQUIRED_INPUTS, *TILED}))
def test_labels_are_short_and_help_says_units_and_where_to_read_more(dialog, name):
    window = dialog(name)
    for parameter, wrapper in wrappers(window).items():
        text = label_of(wrapper).replace(" [optional]", "")
        assert len(text) <= MAX_LABEL_CHARACTERS, (parameter, text)
    definition = window.algorithm()
    assert definition.shortDescription()
    assert definition.helpUrl().startswith(README_URL)
    assert "metres (m)" in definition.shortHelpString()
    assert f'href="{definition.helpUrl()}"' in definition.shortHelpString()
    assert window.mainWidget().sizeHint().width() <= window.width()


@pytest.fixture
def two_chms(tmp_path) -> list[Path]:
    from qgis_samples import write_small_chm

    return [write_small_chm(tmp_path / f"stand {index}.tif") for index in (1, 2)]


def test_batch_process_over_two_chms(loaded_plugin, qgis_iface, monkeypatch, two_chms, tmp_path):
    """Processing's own batch dialog, two rows (two CHMs into two folders), run as the user's
    Run button does."""
    from processing.gui.BatchAlgorithmDialog import BatchAlgorithmDialog
    from qgis.gui import QgsBrowserGuiModel

    model = QgsBrowserGuiModel()
    monkeypatch.setattr(qgis_iface, "browserModel", lambda: model, raising=False)
    from processing.tools import dataobjects

    batch = BatchAlgorithmDialog(algorithm("fuel_from_chm").create())
    panel = batch.mainWidget()
    panel.clear()  # rows filled as the panel's own "Open" (a saved batch) fills them
    context = dataobjects.createContext()
    outputs = [tmp_path / f"run {index}" for index in (1, 2)]
    for row, (chm, out) in enumerate(zip(two_chms, outputs, strict=True)):
        panel.addRow()
        panel.wrappers[row][panel.parameter_to_column["CHM"]].setParameterValue(str(chm), context)
        panel.tblParameters.cellWidget(row + 1, panel.parameter_to_column["OUTPUT"]).setValue(
            str(out)
        )
    rows = [panel.parametersForRow(row, None, False)[0] for row in range(len(two_chms))]
    assert [Path(parameters["OUTPUT"]) for parameters in rows] == outputs
    batch.runAlgorithm()
    for out in outputs:
        assert sorted(path.name for path in out.iterdir()) == [
            "chm.tif",
            "labels.tif",
            "report.png",
            "summary.json",
            "trees.gpkg",
        ]
    assert (outputs[0] / "summary.json").read_bytes() != b""
    names = [layer.name() for layer in QgsProject.instance().mapLayers().values()]
    assert names.count("Tree crowns") == 2  # each run's outputs loaded
    QgsProject.instance().removeAllMapLayers()
