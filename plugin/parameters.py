"""Processing parameters for the engine's configuration, from `forestfuel config --describe`.

Defaults, types, choices and the help text come from the engine at provider load, so they
are never copied here; this module only adds short labels (with units). A key the engine
gains later still gets a parameter, named after the key. Values the user leaves at their
defaults are not passed on, so they follow the chosen preset.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
)

PRESET = "PRESET"
CONFIG_FILE = "CONFIG_FILE"
PRESETS = ("default", "paper")
"""The engine's presets: ForestFuel's recommended settings, and the paper's method exactly."""
PRESET_LABELS = ("ForestFuel default (measured improvements)", "The paper's method exactly")

UNITS = {"_m": "m", "_m2": "m²", "_deg": "°", "_kg": "kg", "_s": "s", "_px": "px"}
"""Key suffix -> unit shown in the parameter's description."""

WORDING = {
    "align.estimator": "Sim3 estimator",
    "align.robust.outlier_threshold_m": "Outlier residual threshold (0: from the residuals)",
    "align.robust.outlier_sigmas": "Outlier rule: robust σ beyond which a frame is dropped",
    "align.robust.min_outlier_threshold_m": "Outlier rule: never drop a frame with a residual "
    "below",
    "align.crs": "Output CRS (empty: the UTM zone or a metric cloud's own)",
    "raster.cell_size_m": "Raster cell size",
    "raster.height_normalized": "Cloud heights are already above ground",
    "raster.cell_top": "Height of a cell's top surface",
    "raster.leveling": "Levelling of the cloud",
    "raster.terrain": "Terrain model",
    "raster.ground_filter.cell_size_m": "Ground filter: cell size",
    "raster.ground_filter.max_window_m": "Ground filter: largest window",
    "raster.ground_filter.slope": "Ground filter: terrain slope tolerated (m per m)",
    "raster.ground_filter.initial_distance_m": "Ground filter: height that ends ground, first",
    "raster.ground_filter.max_distance_m": "Ground filter: height that ends ground, largest",
    "raster.ground_filter.low_outlier_m": "Ground filter: drop a point this far below (0: keep)",
    "raster.ground_filter.trend": "Ground filter: trend under the canopy",
    "raster.ground_class.cell_size_m": "Ground class: cell size",
    "raster.ground_class.trend": "Ground class: trend under the canopy",
    "raster.canopy_threshold": "Canopy rule",
    "raster.min_height_m": "Minimum canopy height",
    "raster.relative.threshold": "Relative canopy rule: share of the height range",
    "raster.min_relative_density": "No data below this share of the median density",
    "raster.fill_holes": "Fill empty CHM cells before finding trees",
    "raster.fill_max_distance_m": "No data farther than this from any point",
    "raster.drop_noise": "Leave out LAS noise (classes 7, 18) and withheld points",
    "segmentation.treetops": "Treetop detector",
    "segmentation.crowns": "Crown grower",
    "segmentation.min_tree_height_m": "Minimum tree height",
    "segmentation.tree_cores.alpha": "Tree cores: h > μ + α·σ, α (paper method)",
    "segmentation.variable_window.slope": "Treetop window: growth with height (m per m)",
    "segmentation.variable_window.intercept_m": "Treetop window: radius at zero height",
    "segmentation.variable_window.max_radius_m": "Treetop window: largest radius",
    "segmentation.prominence.ratio": "Prominence: merge a top whose dip is below this share",
    "segmentation.prominence.min_prominence_m": "Prominence: merge a top whose dip is below",
    "segmentation.prominence.min_crown_radius_ratio": "Prominence: merge a crown smaller than "
    "this radius share",
    "segmentation.prominence.slope": "Prominence: treetop window growth (m per m)",
    "segmentation.prominence.smooth_slope": "Prominence: treetop window growth on a smooth CHM",
    "segmentation.prominence.smooth_noise_m": "Prominence: CHM noise up to the smooth growth",
    "segmentation.prominence.rough_noise_m": "Prominence: CHM noise for the full window growth",
    "segmentation.prominence.intercept_m": "Prominence: treetop window at zero height",
    "segmentation.prominence.max_radius_m": "Prominence: largest treetop window radius",
    "segmentation.prominence.halo_m": "Prominence: basin tile overlap",
    "segmentation.prominence.plateau_slope": "Prominence: flat top below this fall (m per m)",
    "segmentation.prominence.plateau_window_ratio": "Prominence: flat-top window growth (m per m)",
    "segmentation.prominence.plateau_intercept_m": "Prominence: flat-top window at zero height",
    "segmentation.prominence.bump_ratio": "Prominence: merge a flat-top bump below this share",
    "segmentation.prominence.bump_crease": "Prominence: a bump's trough rises less than (m per m)",
    "segmentation.treetop_at": "Treetop position",
    "segmentation.smoothing_sigma_m": "CHM smoothing before finding trees, σ",
    "segmentation.watershed.halo_m": "Watershed tile overlap (0: one flood)",
    "fuel.species_rule": "Species rule",
    "fuel.crown_shape.min_apex_slope": "Crown shape rule: conifer apex slope (m per m)",
    "fuel.height_stats.mean_ratio": "Height rule: conifer mean / maximum height above",
    "fuel.height_stats.max_std_m": "Height rule: conifer height deviation below, δ",
    "fuel.lai_broadleaf": "Leaf area index, broadleaf (m²/m²)",
    "fuel.lai_conifer": "Leaf area index, conifer (m²/m²)",
    "fuel.rho_broadleaf": "Fuel per leaf area ρ, broadleaf (kg/m²)",
    "fuel.rho_conifer": "Fuel per leaf area ρ, conifer (kg/m²)",
    "fuel.alpha_geo_boreal": "Latitude factor α_geo, boreal",
    "fuel.alpha_geo_tropical": "Latitude factor α_geo, tropical",
    "fuel.alpha_geo_temperate": "Latitude factor α_geo, temperate",
    "fuel.boreal_latitude_deg": "Boreal from |latitude|",
    "fuel.tropical_latitude_deg": "Tropical below |latitude|",
    "reconstruction.backend": "Reconstruction backend",
    "reconstruction.pilong.weights": "Pi3 weights, model.safetensors (empty: user cache)",
    "reconstruction.pilong.chunk_size": "Pi-Long: chunk length (frames)",
    "reconstruction.pilong.chunk_overlap": "Pi-Long: chunk overlap (frames)",
    "reconstruction.pilong.mode": "Pi-Long: chunk alignment",
    "reconstruction.pilong.image_width": "Pi-Long: frame width fed to Pi3 (px)",
    "reconstruction.pilong.loop_closure": "Pi-Long chain: close loops between revisits",
    "reconstruction.pilong.loop_chunk_size": "Pi-Long: frames around each loop end",
    "reconstruction.pilong.outlier_refit": "Pi-Long: refit without outlier pixels",
    "reconstruction.pilong.conf_threshold_coef": "Pi-Long: confidence kept, × chunk mean",
    "reconstruction.pilong.sample_ratio": "Pi-Long: share of confident points kept",
    "reconstruction.pilong.precision": "Pi-Long: Pi3 trunk precision",
    "reconstruction.pilong.device": "Pi-Long: torch device (auto: CUDA if available)",
    "reconstruction.mvs.max_width_px": "MVS: downscale frames wider than",
    "reconstruction.mvs.max_frames": "MVS: frames with a depth map (0: all)",
    "reconstruction.mvs.neighbours": "MVS: source frames per reference frame",
    "reconstruction.mvs.triangulation_deg": "MVS: preferred angle between rays",
    "reconstruction.mvs.min_triangulation_deg": "MVS: smallest angle between rays",
    "reconstruction.mvs.max_triangulation_deg": "MVS: largest angle between rays",
    "reconstruction.mvs.window_px": "MVS: matching window side (odd)",
    "reconstruction.mvs.support_gamma": "MVS: colour difference for weight 1/e (0..1)",
    "reconstruction.mvs.search_range_m": "MVS: height range searched",
    "reconstruction.mvs.range_downscale": "MVS: coarse sweep resolution divisor",
    "reconstruction.mvs.range_min_ncc": "MVS: coarse sweep score kept",
    "reconstruction.mvs.range_margin_m": "MVS: margin on the coarse height range",
    "reconstruction.mvs.sweep_step_px": "MVS: plane spacing of the sweep (pixels)",
    "reconstruction.mvs.sweep_downscale": "MVS: sweep resolution divisor (power of 2)",
    "reconstruction.mvs.refine_planes": "MVS: heights tried per surface when refining",
    "reconstruction.mvs.min_ncc": "MVS: lowest matching score kept (-1..1)",
    "reconstruction.mvs.consistency_frames": "MVS: depth maps that check each point",
    "reconstruction.mvs.consistent_views": "MVS: depth maps that must agree",
    "reconstruction.mvs.reprojection_px": "MVS: consistency reprojection error",
    "reconstruction.mvs.depth_tolerance": "MVS: consistency relative depth difference",
    "reconstruction.mvs.visibility_frames": "MVS: frames checking free space",
    "reconstruction.mvs.visibility_violations": "MVS: drop a point seen through by",
    "reconstruction.mvs.visibility_tolerance": "MVS: relative depth of a violation",
    "reconstruction.mvs.roi_radius_m": "MVS: keep points within (0: orbit; <0: all)",
    "reconstruction.mvs.voxel_m": "MVS: voxel size of fused points (0: all)",
    "reconstruction.mvs.device": "MVS: torch device",
    "plan.pattern": "Flight pattern",
    "plan.direction": "Direction of flight seen from above",
    "plan.radius_m": "Distance from the target (0: derived)",
    "plan.altitude_m": "Camera height above ground (0: derived)",
    "plan.tilt_deg": "Camera tilt from straight down (0: 45° or derived)",
    "plan.frames": "Number of images",
    "plan.frame_rate": "Frame rate (frames per second)",
    "plan.width": "Image width (px)",
    "plan.height": "Image height (px)",
    "plan.fov_deg": "Vertical field of view",
    "plan.turns": "Spiral: revolutions",
    "plan.inner_radius_m": "Spiral: final radius (0: a quarter of the radius)",
    "plan.start_bearing_deg": "Bearing of the first camera from the target",
    "plan.area_radius_m": "Radius of the area around the point",
    "plan.min_overlap": "Refuse below this overlap of consecutive frames",
    "plan.min_coverage": "Refuse below this share of the area well seen",
    "plan.min_views": "Frames that must see each point of the area",
    "plan.max_view_step_deg": "Refuse above this angle between neighbouring views",
}
"""Wording of the engine's configuration keys; a key missing here is named after itself."""


@dataclass(frozen=True)
class ConfigParameter:
    """One engine configuration key offered as a Processing parameter."""

    section: str
    key: str
    default: Any
    choices: tuple[str, ...] | None = None
    """The values a text key takes, when it takes one of a few (else free text)."""
    doc: str = ""
    """What the key does, in the engine's words (the parameter's help)."""
    labels: tuple[str, ...] | None = None
    """What the dialog lists for each of `choices` (the engine's labels)."""
    step: str | None = None
    """The key of this section that chooses a method: on a method's parameter, the one that
    chooses its method; on the choosing key, the key itself (`config --describe`)."""
    method: str | None = None
    """The method this parameter belongs to (None: it applies whichever is chosen)."""

    @property
    def name(self) -> str:
        return f"{self.section}_{self.key}".replace(".", "_").upper()

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.key}"

    @property
    def chooses_method(self) -> bool:
        return self.step == self.key

    @property
    def step_dotted(self) -> str | None:
        """ "section.key" of the key that chooses this parameter's method, if it has one."""
        return f"{self.section}.{self.step}" if self.method else None

    @property
    def is_crs(self) -> bool:
        """A CRS key (text the engine reads as EPSG code or WKT): a CRS selector in QGIS."""
        return self.key == "crs" and isinstance(self.default, str)

    def description(self) -> str:
        text = WORDING.get(self.dotted, self.key.replace("_", " ").replace(".", ": ").capitalize())
        unit = next((unit for suffix, unit in UNITS.items() if self.key.endswith(suffix)), None)
        if unit and text.endswith(")"):  # "Overlap (0: none)" -> "Overlap (m; 0: none)"
            head, _, aside = text[:-1].rpartition(" (")
            return f"{head} ({unit}; {aside})"
        return f"{text} ({unit})" if unit else text

    def definition(self, advanced: bool = True) -> QgsProcessingParameterDefinition:
        """The Processing parameter; `advanced` ones sit in the dialog's Advanced section."""
        name, text, default = self.name, self.description(), self.default
        if self.is_crs:
            param = QgsProcessingParameterCrs(
                name, text, defaultValue=default or None, optional=True
            )
        elif self.choices:
            param = QgsProcessingParameterEnum(
                name,
                text,
                list(self.labels or self.choices),
                defaultValue=self.choices.index(default),
            )
        elif isinstance(default, bool):
            param = QgsProcessingParameterBoolean(name, text, defaultValue=default)
        elif isinstance(default, int):
            param = QgsProcessingParameterNumber(
                name, text, QgsProcessingParameterNumber.Integer, defaultValue=default
            )
        elif isinstance(default, float):
            param = QgsProcessingParameterNumber(
                name, text, QgsProcessingParameterNumber.Double, defaultValue=default
            )
        else:
            param = QgsProcessingParameterString(
                name, text, defaultValue=str(default), optional=True
            )
        if advanced:
            param.setFlags(param.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
        param.setHelp(self.doc)
        return param

    def engine_value(self, algorithm, parameters: dict, context) -> Any:
        """The value the user chose, typed as the engine's configuration expects it."""
        if self.is_crs:
            return crs_argument(algorithm.parameterAsCrs(parameters, self.name, context))
        if self.choices:
            return self.choices[algorithm.parameterAsEnum(parameters, self.name, context)]
        if isinstance(self.default, bool):
            return algorithm.parameterAsBoolean(parameters, self.name, context)
        if isinstance(self.default, int):
            return algorithm.parameterAsInt(parameters, self.name, context)
        if isinstance(self.default, float):
            return algorithm.parameterAsDouble(parameters, self.name, context)
        return algorithm.parameterAsString(parameters, self.name, context)


def crs_argument(crs: QgsCoordinateReferenceSystem) -> str:
    """A QGIS CRS as the engine reads one: its authority code (EPSG:25832), else its WKT
    (a custom CRS has no code); "" when none was chosen."""
    return (crs.authid() or crs.toWkt()) if crs.isValid() else ""


def config_parameters(
    engine_config: dict[str, Any], selection: tuple[str, ...], excluded: tuple[str, ...] = ()
) -> list[ConfigParameter]:
    """The scalar keys of the engine's configuration (`engine.engine_config`) that
    `selection` names, in its order: an entry is a section (its keys in the engine's order)
    or one "section.key"; a key named twice comes where it is first named. `excluded` keys
    ("section.key") are left out."""
    found: dict[str, ConfigParameter] = {}
    for entry in selection:
        section, _, only = entry.partition(".")
        for key, described in engine_config.get(section, {}).items():
            default, dotted = described["value"], f"{section}.{key}"
            if (
                (only and key != only)
                or dotted in found
                or dotted in excluded
                or not isinstance(default, bool | int | float | str)
            ):
                continue
            choices, labels = described.get("choices"), described.get("labels") or {}
            found[dotted] = ConfigParameter(
                section,
                key,
                default,
                tuple(choices) if choices else None,
                described.get("doc", ""),
                tuple(labels.get(choice, choice) for choice in choices) if choices else None,
                described.get("step"),
                described.get("method"),
            )
    return list(found.values())


DELEGATING_CHOICES = {"reconstruction.backend": "auto"}
"""Choices that run one of their step's other methods (picked at run time), so all of those
methods' parameters apply."""


def methods_in_use(step: ConfigParameter, chosen: str | None) -> frozenset[str]:
    """The methods of the choosing key `step` whose parameters apply when the run uses
    `chosen`: that one; every method where it picks one at run time, or where `chosen` is
    None (the preset or a configuration file decides)."""
    if chosen is None or chosen == DELEGATING_CHOICES.get(step.dotted):
        return frozenset(step.choices or ())
    return frozenset({chosen})


def chosen_method(
    step: ConfigParameter, value: str, document: dict[str, Any], preset: str | None
) -> str | None:
    """The method a run uses when the choosing key `step` is set to `value`: a changed value,
    else the configuration file's (`document`), else the default unless a `preset` other
    than "default" applies (None: the step has no preset); None where that preset decides
    (its choice is not known here)."""
    if value != step.default:
        return value
    in_file = document.get(step.section, {})
    if isinstance(in_file, dict) and step.key in in_file:
        return in_file[step.key]
    return step.default if preset in ("default", None) else None


def method_parameters(parameters: list[ConfigParameter]) -> dict[str, dict[str, str]]:
    """{"section.key" of a choosing key among `parameters`: {name of one of its methods'
    parameters: that method}}, for the choosing keys whose methods have parameters here."""
    steps = {p.dotted for p in parameters if p.chooses_method}
    found: dict[str, dict[str, str]] = {}
    for parameter in parameters:
        if parameter.step_dotted in steps:
            found.setdefault(parameter.step_dotted, {})[parameter.name] = parameter.method
    return found


def preset_and_file_parameters(with_preset: bool = True) -> list[QgsProcessingParameterDefinition]:
    """The preset (advanced: left at its default, the dialog shows ForestFuel's settings)
    and a configuration file (advanced)."""
    preset = QgsProcessingParameterEnum(
        PRESET,
        "Preset (parameters left at their defaults follow it)",
        list(PRESET_LABELS),
        defaultValue=0,
    )
    preset.setHelp(
        "default: ForestFuel's settings, each difference from the paper measured; "
        "paper: the published method exactly."
    )
    config_file = QgsProcessingParameterFile(
        CONFIG_FILE,
        "Configuration file (TOML, from `forestfuel config --dump`)",
        extension="toml",
        optional=True,
    )
    config_file.setFlags(config_file.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
    return [preset, config_file] if with_preset else [config_file]


def toml_text(document: dict[str, Any], table: str = "") -> str:
    """`document` (scalars, lists and tables of them, such as the engine's method tables
    `[segmentation.variable_window]`) as TOML; `table` is the name of the table it is.

    QGIS's Python has no TOML writer, and the engine's configuration needs nothing more.
    """
    lines = [
        f"{key} = {_toml_value(value)}"
        for key, value in document.items()
        if not isinstance(value, dict)
    ]
    text = "\n".join(lines) + "\n" if lines else ""
    for key, value in document.items():
        if isinstance(value, dict):
            name = f"{table}.{key}" if table else key
            text += f"\n[{name}]\n" + toml_text(value, name)
    return text


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as a TOML value")


def read_toml(path: Path) -> dict[str, Any]:
    with open(path, "rb") as stream:
        return tomllib.load(stream)
