"""The plugin inside QGIS (pytest-qgis): it loads, registers its provider and algorithms once,
their parameters are valid, and it unloads cleanly."""

from __future__ import annotations

import pytest
from qgis.core import (
    QgsApplication,
    QgsProcessingContext,
    QgsProcessingParameterDefinition,
)
from qgis_samples import EXPECTED_ALGORITHMS

import plugin


def forestfuel_provider():
    return QgsApplication.processingRegistry().providerById("forestfuel")


def test_class_factory_does_not_touch_iface(qgis_processing):
    instance = plugin.classFactory(None)  # what qgis_process passes
    instance.initProcessing()
    try:
        assert forestfuel_provider() is instance.provider
    finally:
        instance.unload()
    assert forestfuel_provider() is None


def test_provider_registered_once_and_removed_on_unload(qgis_processing, qgis_iface):
    instance = plugin.classFactory(qgis_iface)
    instance.initProcessing()
    first = instance.provider
    instance.initGui()  # the desktop calls both
    instance.initProcessing()
    ids = [provider.id() for provider in QgsApplication.processingRegistry().providers()]
    assert ids.count("forestfuel") == 1
    assert instance.provider is first
    instance.unload()
    assert forestfuel_provider() is None
    instance.unload()  # twice is harmless


def test_provider_identity(loaded_plugin):
    provider = forestfuel_provider()
    assert provider.name() == "ForestFuel"
    assert not provider.icon().isNull()
    assert provider.supportedOutputRasterLayerExtensions() == ["tif"]
    assert provider.supportedOutputVectorLayerExtensions() == ["gpkg"]
    assert provider.warningMessage() == ""


def test_all_algorithms_registered(loaded_plugin):
    ids = {algorithm.name() for algorithm in forestfuel_provider().algorithms()}
    assert ids == EXPECTED_ALGORITHMS
    for name in EXPECTED_ALGORITHMS:
        algorithm = QgsApplication.processingRegistry().algorithmById(f"forestfuel:{name}")
        assert algorithm is not None, name
        assert algorithm.displayName()
        assert "Rapid Forest Fuel Load Estimation" in algorithm.shortHelpString()


@pytest.mark.parametrize("name", sorted(EXPECTED_ALGORITHMS))
def test_algorithm_parameters_valid(loaded_plugin, name):
    algorithm = QgsApplication.processingRegistry().algorithmById(f"forestfuel:{name}")
    assert algorithm.parameterDefinitions(), name
    context = QgsProcessingContext()
    for definition in algorithm.parameterDefinitions():
        assert definition.name().isupper() or definition.name().replace("_", "").isupper()
        assert definition.description(), definition.name()
        default = definition.defaultValue()
        if default is not None and not definition.isDestination():
            assert definition.checkValueIsAcceptable(default, context), definition.name()
    destinations = algorithm.destinationParameterDefinitions()
    assert destinations, f"{name} has no destination"
    outputs = {output.name() for output in algorithm.outputDefinitions()}
    assert {destination.name() for destination in destinations} <= outputs


def test_config_parameters_come_from_the_engine(loaded_plugin):
    """Defaults, choices and help are the engine's (`config --describe`), not copies in the
    plugin."""
    from forestfuel_core.config import Config, describe_config

    defaults = Config()
    described = describe_config(defaults)
    algorithm = QgsApplication.processingRegistry().algorithmById("forestfuel:canopy")
    cell = algorithm.parameterDefinition("RASTER_CELL_SIZE_M")
    assert cell.defaultValue() == defaults.raster.cell_size_m
    assert "(m)" in cell.description()
    assert not cell.flags() & QgsProcessingParameterDefinition.FlagAdvanced  # a main choice
    threshold = algorithm.parameterDefinition("RASTER_MIN_HEIGHT_M")
    assert threshold.flags() & QgsProcessingParameterDefinition.FlagAdvanced
    leveling = algorithm.parameterDefinition("RASTER_LEVELING")
    leveling_labels = described["raster"]["leveling"]["labels"]
    assert leveling.options()[leveling.defaultValue()] == leveling_labels[defaults.raster.leveling]
    terrain = algorithm.parameterDefinition("RASTER_TERRAIN")  # the engine's labels, in order
    terrain_labels = described["raster"]["terrain"]["labels"]
    assert terrain.options() == [
        terrain_labels[choice] for choice in described["raster"]["terrain"]["choices"]
    ]
    assert terrain.help() == described["raster"]["terrain"]["doc"] and "class 2" in terrain.help()
    segment = QgsApplication.processingRegistry().algorithmById("forestfuel:segment")
    assert (
        segment.parameterDefinition("FUEL_RHO_CONIFER").defaultValue() == defaults.fuel.rho_conifer
    )


def test_the_output_crs_is_a_crs_selector_passed_as_its_authority_code(loaded_plugin):
    from qgis.core import QgsProcessingContext, QgsProcessingParameterCrs

    from plugin.parameters import ConfigParameter

    algorithm = QgsApplication.processingRegistry().algorithmById("forestfuel:fuel_from_ges")
    definition = algorithm.parameterDefinition("ALIGN_CRS")
    assert isinstance(definition, QgsProcessingParameterCrs)
    assert definition.flags() & QgsProcessingParameterDefinition.FlagOptional
    assert "UTM" in definition.description() and "EPSG:25832" in definition.help()
    parameter, context = ConfigParameter("align", "crs", ""), QgsProcessingContext()
    assert parameter.engine_value(algorithm, {"ALIGN_CRS": "EPSG:2056"}, context) == "EPSG:2056"
    assert parameter.engine_value(algorithm, {}, context) == ""  # left empty: the UTM zone


def test_without_engine_algorithms_still_listed_with_a_warning(
    loaded_plugin, engine_setting, tmp_path, monkeypatch
):
    monkeypatch.setenv("PATH", str(tmp_path))
    not_a_program = tmp_path / "forestfuel"
    not_a_program.write_text("not executable")
    engine_setting(str(not_a_program))
    provider = forestfuel_provider()
    provider.refreshAlgorithms()
    assert {algorithm.name() for algorithm in provider.algorithms()} == EXPECTED_ALGORITHMS
    assert "cannot be run" in provider.warningMessage()
    assert "forestfuel qgis install" in provider.warningMessage()
    canopy = QgsApplication.processingRegistry().algorithmById("forestfuel:canopy")
    assert canopy.parameterDefinition("RASTER_CELL_SIZE_M") is None


def test_an_unexpected_engine_failure_does_not_take_qgis_down(loaded_plugin, monkeypatch):
    """An exception escaping loadAlgorithms (called from C++) would abort QGIS."""
    import plugin.provider

    def broken(command):
        raise UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte")

    monkeypatch.setattr(plugin.provider, "engine_config", broken)
    provider = forestfuel_provider()
    provider.refreshAlgorithms()
    assert "UnicodeDecodeError" in provider.warningMessage()
    assert {algorithm.name() for algorithm in provider.algorithms()} == EXPECTED_ALGORITHMS


def test_every_engine_parameter_is_worded(loaded_plugin, engine_executable):
    """A key the engine gains still gets a parameter named after itself; this keeps the
    wording (what it means, for which rule, in which unit) complete."""
    from plugin.engine import engine_config
    from plugin.parameters import WORDING

    described = engine_config([str(engine_executable)])
    keys = {f"{section}.{key}" for section, table in described.items() for key in table}
    assert not keys - set(WORDING), "add these keys to plugin/parameters.py WORDING"
    assert not set(WORDING) - keys, "these WORDING keys are no longer the engine's"
    from plugin.algorithms import ALGORITHMS
    from plugin.tiled import TILED_ALGORITHMS

    for algorithm in (*ALGORITHMS, *TILED_ALGORITHMS):
        assert set(algorithm.main_config_keys) <= keys, algorithm.algorithm_id
    for section, table in described.items():
        for key, parameter in table.items():
            assert parameter["doc"], f"{section}.{key} has no documentation in config.py"
