"""The one base class of the ForestFuel algorithms: it runs the engine and delivers outputs.

A subclass declares its inputs and destinations in `initAlgorithm`, maps parameters to the
engine's arguments in `engine_arguments`, and lists which staged files go to which
destination (`deliveries`) and which layers to load with which style (`layers`). Everything
else (engine lookup, configuration, progress, cancel, errors, styling) happens here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qgis.core import (
    QgsProcessingAlgorithm,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterRasterDestination,
    QgsProcessingUtils,
)
from qgis.PyQt.QtGui import QIcon

from .engine import EngineError
from .outputs import deliver, staging_folder
from .parameters import (
    CONFIG_FILE,
    PRESET,
    PRESETS,
    ConfigParameter,
    chosen_method,
    config_parameters,
    method_parameters,
    methods_in_use,
    preset_and_file_parameters,
    read_toml,
    toml_text,
)
from .runner import StageProgress, run_engine
from .settings import engine_command
from .styles import StyleLoader, icon_path

PAPER = (
    "Wu, Gao, Sun, Xu, Sun, Xu, Chen et al.: Rapid Forest Fuel Load Estimation via "
    "Virtual Remote Sensing and Metric-Scale Feed-Forward 3D Reconstruction"
)

README_URL = "https://github.com/forestfuel/forestfuel#"
"""The README on the project's homepage (metadata.txt); an algorithm's help links a section."""
UNITS_NOTE = (
    "Units: heights, distances and cell sizes in metres (m), areas in square "
    "metres (m²), fuel load in kilograms (kg) per tree and tonnes (t) per stand, "
    "angles in degrees (°)."
)

METHOD_CHOICE_WRAPPER = f"{__package__}.method_choice.MethodChoiceWrapper"
"""The dialog widget of a key that chooses a method (by name: Processing imports it when a
dialog opens, so qgis_process never loads the GUI)."""

GROUPS = {
    "acquisition": "1. Virtual acquisition",
    "reconstruction": "2. Reconstruction",
    "inventory": "3. Canopy, trees and fuel",
    "pipeline": "Pipeline",
}


@dataclass(frozen=True)
class Delivery:
    """A file or folder the engine writes (relative to the staging folder) and the
    destination parameter it is moved to."""

    staged: str
    parameter: str
    in_place: bool = False
    """The engine writes into the destination itself (a tiled run keeps its finished
    chunks there, so that running it again resumes); nothing is moved."""


@dataclass(frozen=True)
class OutputLayer:
    """A layer in a delivered output, returned as `output` and loaded with `style`.

    `inside` is its file inside a folder destination; `sublayer` its GeoPackage layer name.
    A raster destination that is itself the layer has neither.
    """

    output: str
    parameter: str
    name: str
    style: str | None = None
    inside: str | None = None
    sublayer: str | None = None
    raster: bool = False


@dataclass(frozen=True)
class ReportValue:
    """A number the engine writes into a JSON report in a folder destination, returned as
    a numeric output (for the results panel and for models)."""

    output: str
    description: str
    parameter: str
    file: str
    key: str
    """Its key in the report; "table.key" for a key of a table."""


class ForestFuelAlgorithm(QgsProcessingAlgorithm):
    algorithm_id = ""
    display_name = ""
    group_key = ""
    command = ""
    """The engine subcommand."""
    short_description = ""
    """One line: the toolbox's tooltip."""
    summary = ""
    """What the algorithm does; the preset and paper notes are added to it."""
    paper_section = ""
    readme_section = "qgis-plugin"
    """The README section (its anchor) the help links to."""
    config_keys: tuple[str, ...] = ()
    """The engine's configuration offered as parameters, in dialog order: sections or
    "section.key" entries (see `parameters.config_parameters`)."""
    excluded_config_keys: tuple[str, ...] = ()
    """Keys of those sections that do not apply to this algorithm's input."""
    main_config_keys: tuple[str, ...] = ()
    """Configuration keys ("section.key") shown outside the dialog's Advanced section."""
    uses_preset = True
    """Whether the engine's presets change this step (the planner has none)."""
    expected_stages = 1
    """Progress stages the engine reports (each restarts its fraction at 0)."""
    deliveries: tuple[Delivery, ...] = ()
    layers: tuple[OutputLayer, ...] = ()
    report_values: tuple[ReportValue, ...] = ()

    def __init__(self, engine_config: dict[str, Any] | None = None):
        super().__init__()
        self.engine_config = engine_config or {}

    # -- what a subclass provides --------------------------------------------------------
    def engine_arguments(
        self, parameters: dict, context: QgsProcessingContext, feedback, stage: Path
    ) -> list[str]:
        """The subcommand's arguments; outputs go under `stage` (see `deliveries`)."""
        raise NotImplementedError

    def engine_steps(
        self, parameters: dict, context: QgsProcessingContext, feedback, stage: Path
    ) -> list[list[str]]:
        """The engine runs, in order: by default the one subcommand. The configuration
        options go to the steps whose subcommand is in `configured_commands`."""
        return [[self.command, *self.engine_arguments(parameters, context, feedback, stage)]]

    @property
    def configured_commands(self) -> set[str]:
        return {self.command}

    def stage_count(self, parameters: dict) -> int:
        return self.expected_stages

    # -- QgsProcessingAlgorithm ----------------------------------------------------------
    def createInstance(self):
        return type(self)(self.engine_config)

    def name(self) -> str:
        return self.algorithm_id

    def displayName(self) -> str:
        return self.display_name

    def group(self) -> str:
        return GROUPS[self.group_key]

    def groupId(self) -> str:
        return self.group_key

    def icon(self) -> QIcon:
        return QIcon(str(icon_path()))

    def svgIconPath(self) -> str:
        return str(icon_path())

    def shortDescription(self) -> str:
        return self.short_description

    def helpUrl(self) -> str:
        return README_URL + self.readme_section

    def shortHelpString(self) -> str:
        parts = [self.summary, UNITS_NOTE]
        if self.config_keys and self.uses_preset:
            parts.append(
                "Advanced parameters are the engine's configuration (their "
                "defaults come from `forestfuel config --describe`). Left at their "
                "defaults they follow the preset: 'paper' is the published method "
                "exactly, 'default' is ForestFuel's measured improvement. A "
                "configuration file is applied on top of the preset, changed "
                "parameters on top of the file."
            )
        parts.append(
            f"Runs <code>forestfuel {self.command}</code> as a separate process. "
            "Reference: "
            + PAPER
            + (f", section {self.paper_section}." if self.paper_section else ".")
        )
        parts.append(f'More in the <a href="{self.helpUrl()}">ForestFuel README</a>.')
        return "<p>" + "</p><p>".join(parts) + "</p>"

    def add_config_parameters(self) -> None:
        """One parameter per engine key (advanced but for `main_config_keys`), then the preset
        and a configuration file. A key that chooses a method gets the combo box that shows
        that method's parameters only."""
        if not self.config_keys:
            return
        config = self._config_parameters()
        methods = method_parameters(config)
        for config_parameter in config:
            definition = config_parameter.definition(
                advanced=config_parameter.dotted not in self.main_config_keys
            )
            if config_parameter.dotted in methods:
                definition.setMetadata(
                    {
                        "widget_wrapper": {
                            "class": METHOD_CHOICE_WRAPPER,
                            "step": config_parameter,
                            "parameters": methods[config_parameter.dotted],
                        }
                    }
                )
            self.addParameter(definition)
        for definition in preset_and_file_parameters(self.uses_preset):
            self.addParameter(definition)

    def add_report_outputs(self) -> None:
        for value in self.report_values:
            self.addOutput(QgsProcessingOutputNumber(value.output, value.description))

    def processAlgorithm(self, parameters: dict, context: QgsProcessingContext, feedback):
        try:
            command = engine_command()
        except EngineError as exc:
            raise QgsProcessingException(str(exc)) from None
        destinations = self._destinations(parameters, context)
        anchor = next(iter(destinations.values()), None)
        beside = anchor.parent if anchor else Path(QgsProcessingUtils.tempFolder())
        with staging_folder(beside) as stage:
            steps = self.engine_steps(parameters, context, feedback, stage)
            config_arguments = self._config_arguments(parameters, context, stage)
            progress = StageProgress(self.stage_count(parameters))
            try:
                for step in steps:
                    configured = step[0] in self.configured_commands
                    run_engine(
                        command,
                        [*step, *(config_arguments if configured else [])],
                        feedback,
                        progress,
                    )
            except EngineError as exc:
                raise QgsProcessingException(str(exc)) from None
            feedback.setProgress(100.0)
            for delivery in self.deliveries:
                if delivery.parameter not in destinations or delivery.in_place:
                    continue
                staged = stage / delivery.staged
                if not staged.exists():
                    raise QgsProcessingException(
                        f"The engine finished but wrote no {delivery.staged}."
                    )
                deliver(staged, destinations[delivery.parameter])
        results: dict[str, Any] = {name: str(path) for name, path in destinations.items()}
        results.update(self._load_layers(destinations, context))
        results.update(self._read_report_values(destinations))
        return results

    # -- helpers ---------------------------------------------------------------------------
    def _config_parameters(self) -> list[ConfigParameter]:
        return config_parameters(self.engine_config, self.config_keys, self.excluded_config_keys)

    def _config_arguments(self, parameters: dict, context, stage: Path) -> list[str]:
        """--preset and, when anything differs from the defaults, --config with a TOML file:
        the user's configuration file with the changed parameters on top."""
        if not self.config_keys:
            return []
        document: dict[str, Any] = {}
        config_file = self.parameterAsFile(parameters, CONFIG_FILE, context)
        if config_file:
            try:
                document = read_toml(Path(config_file))
            except (OSError, ValueError) as exc:
                raise QgsProcessingException(
                    f"{config_file}: cannot read the configuration file: {exc}"
                ) from None
        document.pop("preset", None)
        preset = (
            PRESETS[self.parameterAsEnum(parameters, PRESET, context)] if self.uses_preset else None
        )
        config = self._config_parameters()
        values = {p.dotted: p.engine_value(self, parameters, context) for p in config}
        in_use = {
            step.dotted: methods_in_use(
                step, chosen_method(step, values[step.dotted], document, preset)
            )
            for step in config
            if step.chooses_method
        }
        for config_parameter in config:
            value = values[config_parameter.dotted]
            if config_parameter.method not in in_use.get(
                config_parameter.step_dotted, {config_parameter.method}
            ):
                continue  # another method's parameter (hidden in the dialog): not for this run
            if value != config_parameter.default:
                # a method's parameter is "method.key": its table in the section
                *tables, key = config_parameter.dotted.split(".")
                table = document
                for name in tables:
                    table = table.setdefault(name, {})
                table[key] = value
        arguments = ["--preset", preset] if self.uses_preset else []
        if document:
            path = stage / "parameters.toml"
            path.write_text(toml_text(document), encoding="utf-8")
            arguments += ["--config", str(path)]
        return arguments

    def _destinations(self, parameters: dict, context) -> dict[str, Path]:
        """Path of each requested destination parameter (optional ones may be skipped)."""
        found = {}
        for delivery in self.deliveries:
            definition = self.parameterDefinition(delivery.parameter)
            if isinstance(definition, QgsProcessingParameterRasterDestination):
                value = self.parameterAsOutputLayer(parameters, delivery.parameter, context)
            else:
                value = self.parameterAsFileOutput(parameters, delivery.parameter, context)
            if value:
                found[delivery.parameter] = Path(value)
        return found

    def _read_report_values(self, destinations: dict[str, Path]) -> dict[str, Any]:
        values, reports = {}, {}
        for value in self.report_values:
            path = destinations[value.parameter] / value.file
            if path not in reports:
                try:
                    reports[path] = json.loads(path.read_text(encoding="utf-8"))
                except (OSError, ValueError) as exc:
                    raise QgsProcessingException(
                        f"{path}: cannot read the engine's report: {exc}"
                    ) from None
            found: Any = reports[path]
            for key in value.key.split("."):
                found = found.get(key) if isinstance(found, dict) else None
            values[value.output] = found
        return values

    def _load_layers(self, destinations: dict[str, Path], context) -> dict[str, str]:
        """Register the output layers to be loaded, styled, when the algorithm finishes."""
        results = {}
        for layer in self.layers:
            base = destinations.get(layer.parameter)
            if base is None:
                continue
            path = base / layer.inside if layer.inside else base
            if not path.exists():
                continue
            uri = f"{path}|layername={layer.sublayer}" if layer.sublayer else str(path)
            results[layer.output] = uri
            definition = self.parameterDefinition(layer.parameter)
            own_destination = (
                layer.inside is None
                and layer.sublayer is None
                and not isinstance(definition, QgsProcessingParameterFolderDestination)
            )
            if own_destination:
                # Processing loads a raster destination itself when the user asked for it.
                if layer.style and context.willLoadLayerOnCompletion(str(path)):
                    context.layerToLoadOnCompletionDetails(str(path)).setPostProcessor(
                        StyleLoader(layer.style)
                    )
                continue
            details = QgsProcessingContext.LayerDetails(layer.name, context.project(), layer.output)
            details.forceName = True
            details.layerTypeHint = (
                QgsProcessingUtils.LayerHint.Raster
                if layer.raster
                else QgsProcessingUtils.LayerHint.Vector
            )
            if layer.style:
                details.setPostProcessor(StyleLoader(layer.style))
            context.addLayerToLoadOnCompletion(uri, details)
        return results
