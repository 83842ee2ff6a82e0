"""A method's parameters show only while it is chosen: each method-choosing combo box in
Processing's own AlgorithmDialog (offscreen) hides the other methods' parameters, label and
field, and shows them again when the choice changes; a choice left at its default follows the
configuration file, else the preset (the paper's: all show). What the dialog hides never
reaches the engine. The batch dialog keeps a
plain combo box per row, the modeler Processing's own widget.

With FORESTFUEL_DOCS_IMAGES=docs/images the dialog is also saved there, with the default
treetop detector and with another one.
"""

from __future__ import annotations

import os
import shutil
import tomllib
from pathlib import Path

import pytest
from qgis.core import QgsApplication, QgsProcessingContext, QgsProcessingFeedback
from qgis.PyQt.QtCore import QPoint, QRect, Qt
from qgis.PyQt.QtWidgets import QComboBox

from plugin.method_choice import MethodChoiceWrapper
from plugin.parameters import DELEGATING_CHOICES

ALGORITHMS = ("fuel_from_ges", "fuel_from_cloud", "fuel_from_chm", "canopy", "align", "fuel")


def method_choices(window) -> dict[str, MethodChoiceWrapper]:
    wrappers = window.mainWidget().wrappers
    return {n: w for n, w in wrappers.items() if isinstance(w, MethodChoiceWrapper)}


def shown(window, name: str) -> bool:
    """Whether the parameter's field and label (if it has one) show in the dialog."""
    wrapper = window.mainWidget().wrappers[name]
    parts = [wrapper.wrappedWidget(), wrapper.wrappedLabel()]
    visible = {part.isVisibleTo(window) for part in parts if part is not None}
    assert len(visible) == 1, name  # never a label without its field
    return visible.pop()


def choose(wrapper: MethodChoiceWrapper, method: str) -> None:
    """Pick `method` in the combo box, as the user does."""
    wrapper.wrappedWidget().setCurrentIndex(wrapper.step.choices.index(method))


def test_the_methods_steps_have_the_choice_combo(dialog):
    expected = {
        "fuel_from_ges": {
            "RASTER_TERRAIN",
            "RASTER_CANOPY_THRESHOLD",
            "SEGMENTATION_TREETOPS",
            "SEGMENTATION_CROWNS",
            "FUEL_SPECIES_RULE",
            "RECONSTRUCTION_BACKEND",
            "ALIGN_ESTIMATOR",
        },
        "fuel_from_chm": {
            "RASTER_CANOPY_THRESHOLD",
            "SEGMENTATION_TREETOPS",
            "SEGMENTATION_CROWNS",
            "FUEL_SPECIES_RULE",
        },
        "reconstruct": {"RECONSTRUCTION_BACKEND"},
        "plan_point": set(),  # choices without methods: plain combo boxes
    }
    for name, steps in expected.items():
        assert set(method_choices(dialog(name))) == steps, name


@pytest.mark.parametrize("name", ALGORITHMS)
def test_each_choice_shows_exactly_its_methods_parameters(dialog, name):
    window = dialog(name)
    choices = method_choices(window)
    assert choices
    for wrapper in choices.values():
        default = wrapper.step.default
        for method in (*wrapper.step.choices, default):  # and back to the default
            choose(wrapper, method)
            delegating = DELEGATING_CHOICES.get(wrapper.step.dotted) == method
            for parameter, its_method in wrapper.parameters.items():
                assert shown(window, parameter) == (delegating or its_method == method), (
                    wrapper.step.dotted,
                    method,
                    parameter,
                )


def test_the_default_dialog_shows_the_default_methods(dialog):
    window = dialog("fuel_from_chm")
    assert shown(window, "SEGMENTATION_PROMINENCE_RATIO")
    assert not shown(window, "SEGMENTATION_VARIABLE_WINDOW_SLOPE")
    assert not shown(window, "SEGMENTATION_TREE_CORES_ALPHA")
    assert shown(window, "FUEL_CROWN_SHAPE_MIN_APEX_SLOPE")
    assert not shown(window, "FUEL_HEIGHT_STATS_MAX_STD_M")
    assert not shown(window, "RASTER_RELATIVE_THRESHOLD")  # absolute canopy rule
    assert shown(window, "SEGMENTATION_MIN_TREE_HEIGHT_M")  # applies to every method


def test_switching_the_detector_switches_its_parameters(dialog):
    window = dialog("fuel_from_chm")
    treetops = method_choices(window)["SEGMENTATION_TREETOPS"]
    treetops.wrappedWidget().setCurrentIndex(
        treetops.wrappedWidget().findText("Variable", Qt.MatchStartsWith)
    )
    assert treetops.value() == treetops.step.choices.index("variable_window")
    assert shown(window, "SEGMENTATION_VARIABLE_WINDOW_SLOPE")
    assert not shown(window, "SEGMENTATION_PROMINENCE_RATIO")
    choose(treetops, "tree_cores")
    assert shown(window, "SEGMENTATION_TREE_CORES_ALPHA")
    assert not shown(window, "SEGMENTATION_VARIABLE_WINDOW_SLOPE")
    # a value set as Processing sets one (restoring the last run's parameters)
    context = QgsProcessingContext()
    treetops.setParameterValue(treetops.step.choices.index("prominence"), context)
    assert shown(window, "SEGMENTATION_PROMINENCE_RATIO")
    assert not shown(window, "SEGMENTATION_TREE_CORES_ALPHA")


def test_auto_backend_shows_both_backends(dialog):
    window = dialog("reconstruct")
    backend = method_choices(window)["RECONSTRUCTION_BACKEND"]
    assert backend.step.default == "auto"
    assert shown(window, "RECONSTRUCTION_PILONG_WEIGHTS") and shown(
        window, "RECONSTRUCTION_MVS_MAX_FRAMES"
    )
    choose(backend, "mvs")
    assert not shown(window, "RECONSTRUCTION_PILONG_WEIGHTS")
    assert shown(window, "RECONSTRUCTION_MVS_MAX_FRAMES")


def test_a_choice_left_at_its_default_follows_the_file_else_the_preset(dialog, tmp_path):
    """The paper preset picks its own methods for the choices left at their defaults (not
    known to the plugin: every method shows); a configuration file's choice is read."""
    window = dialog("fuel_from_chm")
    wrappers = window.mainWidget().wrappers
    context = QgsProcessingContext()
    wrappers["PRESET"].setParameterValue(1, context)
    assert shown(window, "SEGMENTATION_TREE_CORES_ALPHA") and shown(
        window, "SEGMENTATION_PROMINENCE_RATIO"
    )
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "variable_window")  # the user's
    assert not shown(window, "SEGMENTATION_TREE_CORES_ALPHA")
    assert shown(window, "SEGMENTATION_VARIABLE_WINDOW_SLOPE")
    assert shown(window, "FUEL_HEIGHT_STATS_MAX_STD_M") and shown(
        window, "FUEL_CROWN_SHAPE_MIN_APEX_SLOPE"
    )
    wrappers["PRESET"].setParameterValue(0, context)
    assert not shown(window, "FUEL_HEIGHT_STATS_MAX_STD_M")
    # a configuration file that chooses: its method, whatever the preset
    config = tmp_path / "mine.toml"
    config.write_text('[fuel]\nspecies_rule = "height_stats"\n')
    wrappers["CONFIG_FILE"].setParameterValue(str(config), context)
    wrappers["PRESET"].setParameterValue(1, context)
    assert shown(window, "FUEL_HEIGHT_STATS_MAX_STD_M")
    assert not shown(window, "FUEL_CROWN_SHAPE_MIN_APEX_SLOPE")
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "prominence")  # the default
    assert shown(window, "SEGMENTATION_PROMINENCE_RATIO")  # the file leaves it to the preset
    assert shown(window, "SEGMENTATION_TREE_CORES_ALPHA")


def engine_config_of(window, tmp_path: Path) -> dict:
    """The configuration the dialog's current values give the engine (its --config file)."""
    algorithm = window.algorithm()
    parameters = window.mainWidget().createProcessingParameters()
    arguments = algorithm._config_arguments(parameters, QgsProcessingContext(), tmp_path)
    if "--config" not in arguments:
        return {}
    return tomllib.loads(Path(arguments[arguments.index("--config") + 1]).read_text())


def test_a_hidden_methods_values_do_not_reach_the_engine(dialog, small_chm, tmp_path):
    window = dialog("fuel_from_chm")
    wrappers = window.mainWidget().wrappers
    context = QgsProcessingContext()
    wrappers["CHM"].setParameterValue(str(small_chm), context)
    wrappers["SEGMENTATION_PROMINENCE_RATIO"].setParameterValue(0.05, context)
    wrappers["SEGMENTATION_VARIABLE_WINDOW_SLOPE"].setParameterValue(0.1, context)  # hidden
    assert engine_config_of(window, tmp_path)["segmentation"] == {"prominence": {"ratio": 0.05}}
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "variable_window")
    assert engine_config_of(window, tmp_path)["segmentation"] == {
        "treetops": "variable_window",
        "variable_window": {"slope": 0.1},
    }
    # the paper preset picks the detector of a choice left at its default: all values go
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "prominence")
    wrappers["PRESET"].setParameterValue(1, context)
    assert engine_config_of(window, tmp_path)["segmentation"] == {
        "prominence": {"ratio": 0.05},
        "variable_window": {"slope": 0.1},
    }


def test_processing_run_drops_another_methods_values_too(loaded_plugin, tmp_path):
    """Without the dialog (processing.run, a model): the same rule."""
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:segment")
    treetops = algorithm.parameterDefinition("SEGMENTATION_TREETOPS")
    parameters = {
        "SEGMENTATION_TREETOPS": treetops.options().index(
            next(o for o in treetops.options() if o.startswith("Tree cores"))
        ),
        "SEGMENTATION_TREE_CORES_ALPHA": 0.7,
        "SEGMENTATION_PROMINENCE_HALO_M": 30.0,
    }
    arguments = algorithm._config_arguments(parameters, QgsProcessingContext(), tmp_path)
    config = tomllib.loads((tmp_path / "parameters.toml").read_text())
    assert arguments[-2:] == ["--config", str(tmp_path / "parameters.toml")]
    assert config == {"segmentation": {"treetops": "tree_cores", "tree_cores": {"alpha": 0.7}}}
    # the configuration file's choice, the detector left at its default
    mine = tmp_path / "mine.toml"
    mine.write_text('[segmentation]\ntreetops = "variable_window"\n')
    parameters = {
        "CONFIG_FILE": str(mine),
        "SEGMENTATION_PROMINENCE_HALO_M": 30.0,
        "SEGMENTATION_VARIABLE_WINDOW_MAX_RADIUS_M": 6.0,
    }
    algorithm._config_arguments(parameters, QgsProcessingContext(), tmp_path)
    assert tomllib.loads((tmp_path / "parameters.toml").read_text()) == {
        "segmentation": {"treetops": "variable_window", "variable_window": {"max_radius_m": 6.0}}
    }


def test_batch_dialog_keeps_a_plain_combo_per_row(loaded_plugin, qgis_iface, monkeypatch):
    from processing.gui.BatchAlgorithmDialog import BatchAlgorithmDialog
    from qgis.gui import QgsBrowserGuiModel

    model = QgsBrowserGuiModel()
    monkeypatch.setattr(qgis_iface, "browserModel", lambda: model, raising=False)
    algorithm = QgsApplication.processingRegistry().algorithmById("forestfuel:fuel_from_chm")
    batch = BatchAlgorithmDialog(algorithm.create())
    panel = batch.mainWidget()
    panel.addRow()
    column = panel.parameter_to_column["SEGMENTATION_TREETOPS"]
    for row in range(panel.batchRowCount()):
        wrapper = panel.wrappers[row][column]
        assert isinstance(wrapper, MethodChoiceWrapper)
        combo = panel.tblParameters.cellWidget(row + 1, column)
        assert isinstance(combo, QComboBox) and combo is wrapper.wrappedWidget()
        labels = [combo.itemText(i) for i in range(combo.count())]
        assert labels == algorithm.parameterDefinition("SEGMENTATION_TREETOPS").options()
        wrapper.setParameterValue(2, QgsProcessingContext())
        assert panel.parametersForRow(row, None, False)[0]["SEGMENTATION_TREETOPS"] == 2
        # every method's parameters keep their columns
        alpha = panel.wrappers[row][panel.parameter_to_column["SEGMENTATION_TREE_CORES_ALPHA"]]
        assert alpha.wrappedWidget() is not None
    batch.close()


def test_modeler_gets_processings_own_widget(loaded_plugin):
    from processing.modeler.ModelerParametersDialog import ModelerParametersDialog
    from qgis.core import QgsProcessingModelAlgorithm
    from qgis.gui import QgsProcessingModelerParameterWidget

    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:segment")
    window = ModelerParametersDialog(algorithm, QgsProcessingModelAlgorithm())
    wrappers = window.widget.widget.wrappers
    treetops = wrappers["SEGMENTATION_TREETOPS"]
    assert isinstance(treetops, QgsProcessingModelerParameterWidget)
    assert not isinstance(treetops, MethodChoiceWrapper)
    child = window.createAlgorithm()
    assert child.parameterSources()["SEGMENTATION_TREETOPS"][0].staticValue() == 0
    window.close()


def advanced_sections(window) -> list:
    from qgis.gui import QgsCollapsibleGroupBoxBasic
    from qgis.PyQt import sip
    from qgis.PyQt.QtWidgets import QGroupBox

    return [  # typed as their base class by findChildren
        sip.cast(group, QgsCollapsibleGroupBoxBasic)
        for group in window.findChildren(QGroupBox)
        if group.inherits("QgsCollapsibleGroupBoxBasic")
    ]


def test_expanding_the_advanced_section_keeps_other_methods_hidden(dialog):
    """A shown dialog's collapsible section hides all its widgets when collapsed and shows
    them all when expanded."""
    window = dialog("fuel_from_chm")
    window.show()
    (advanced,) = advanced_sections(window)
    advanced.setCollapsed(True)
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "tree_cores")  # while collapsed
    advanced.setCollapsed(False)
    assert shown(window, "SEGMENTATION_TREE_CORES_ALPHA")
    assert not shown(window, "SEGMENTATION_PROMINENCE_RATIO")
    assert not shown(window, "RASTER_RELATIVE_THRESHOLD")
    assert not shown(window, "FUEL_HEIGHT_STATS_MAX_STD_M")
    advanced.setCollapsed(True)
    advanced.setCollapsed(False)
    assert not shown(window, "SEGMENTATION_PROMINENCE_RATIO")
    window.hide()


def test_dialog_images(dialog, tmp_path):
    """The dialog's parameters with the Advanced section open: the default detector, then
    the paper's (one parameter of its own instead of seven)."""
    from qgis.PyQt.QtWidgets import QScrollArea

    window = dialog("fuel_from_chm")
    window.resize(760, 900)
    window.show()  # (showing restores the section's last collapsed state)
    for section in advanced_sections(window):
        section.setCollapsed(False)
    panel = window.mainWidget().findChild(QScrollArea).widget()
    wrappers = window.mainWidget().wrappers
    heights = {}
    for method in ("prominence", "tree_cores"):
        choose(method_choices(window)["SEGMENTATION_TREETOPS"], method)
        QgsApplication.processEvents()
        heights[method] = panel.sizeHint().height()
        panel.resize(panel.width(), heights[method])
        # from the detector to the crown grower's last parameter
        top = wrappers["SEGMENTATION_TREETOPS"].wrappedLabel().mapTo(panel, QPoint(0, 0)).y()
        last = wrappers["SEGMENTATION_WATERSHED_HALO_M"].wrappedWidget()
        bottom = last.mapTo(panel, QPoint(0, last.height())).y()
        path = tmp_path / f"qgis_dialog_{method}.png"
        image = panel.grab(QRect(0, top - 4, panel.width(), bottom - top + 8)).toImage()
        assert image.save(str(path))
        folder = os.environ.get("FORESTFUEL_DOCS_IMAGES")
        if folder:
            shutil.copyfile(path, Path(folder) / path.name)
    assert heights["tree_cores"] < heights["prominence"]
    window.hide()


def test_a_run_from_the_dialogs_values(dialog, small_chm, tmp_path):
    """The dialog's values, variable window chosen, run the real engine."""
    window = dialog("fuel_from_chm")
    choose(method_choices(window)["SEGMENTATION_TREETOPS"], "variable_window")
    context = QgsProcessingContext()
    wrappers = window.mainWidget().wrappers
    wrappers["CHM"].setParameterValue(str(small_chm), context)
    parameters = window.mainWidget().createProcessingParameters()
    parameters["OUTPUT"] = str(tmp_path / "run")
    results, ok = window.algorithm().run(parameters, context, QgsProcessingFeedback())
    assert ok, results
    assert results["TREE_COUNT"] > 0
