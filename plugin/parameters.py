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

UNITS = {"_m": "m", "_m2": "m²", "_deg": "°", "_kg": "kg", "_s": "s", "_px": "px"}
"""Key suffix -> unit shown in the parameter's description."""

WORDING = {
    "align.robust": "Robust alignment: down-weight and reject outlier frames "
                    "(off: plain Umeyama, as in the paper)",
    "align.outlier_threshold_m": "Outlier residual threshold (0: chosen from the residuals)",
    "align.outlier_sigmas": "Outlier rule: reject beyond this many robust σ of the residuals",
    "align.min_outlier_threshold_m": "Outlier rule: never reject a frame with a residual below",
    "align.crs": "Output CRS (projected, in metres; empty: the scene's WGS 84 / UTM zone)",
    "raster.cell_size_m": "Raster cell size",
    "raster.height_normalized": "Cloud heights are already above ground (airborne LiDAR tile)",
    "raster.leveling": "Levelling of the cloud before projection (pca: the paper's)",
    "raster.terrain": "Terrain model (ground_class: the LAS file's ground points; lowest: flat "
                      "ground at the lowest cell, the paper's)",
    "raster.ground_cell_size_m": "Ground filter: cell size of the lowest-point grid",
    "raster.ground_max_window_m": "Ground filter: largest window (wider than any canopy gap "
                                  "with no ground seen)",
    "raster.ground_slope": "Ground filter: terrain slope tolerated (m per m)",
    "raster.ground_initial_distance_m": "Ground filter: height above the opened surface that "
                                        "ends ground, smallest window",
    "raster.ground_max_distance_m": "Ground filter: largest such height",
    "raster.ground_low_outlier_m": "Ground filter: drop a lowest point this far below all its "
                                   "neighbours' (0: keep every cell)",
    "raster.canopy_threshold": "Canopy rule (relative: the paper's)",
    "raster.min_height_m": "Minimum canopy height (absolute rule)",
    "raster.relative_threshold": "Canopy threshold as a share of the normalised height "
                                 "range (relative rule)",
    "raster.min_relative_density": "Leave no-data where the point density is below this share "
                                   "of the cloud's median (0: keep every cell)",
    "raster.fill_holes": "Fill empty CHM cells before segmentation (a hole that reaches the "
                         "ground fills at ground level)",
    "raster.fill_max_distance_m": "Leave no-data where the nearest point is farther than",
    "segmentation.method": "Segmentation method (core_watershed: the paper's)",
    "segmentation.min_tree_height_m": "Minimum tree height",
    "segmentation.core_alpha": "Tree core threshold α: cores are h > μ + α·σ (paper method)",
    "segmentation.window_slope": "Treetop window growth with height: radius = slope × h + "
                                 "intercept (m per m)",
    "segmentation.window_intercept_m": "Treetop window radius at zero height",
    "segmentation.window_max_radius_m": "Largest treetop window radius",
    "segmentation.prominence_ratio": "Merge a treetop whose dip to a taller one is below this "
                                     "share of its height",
    "segmentation.min_prominence_m": "Merge a treetop whose dip to a taller one is below",
    "segmentation.min_crown_radius_ratio": "Merge a crown smaller than a disc of this radius "
                                           "(share of its height)",
    "segmentation.smoothing_sigma_m": "Gaussian smoothing σ of the CHM before the treetop "
                                      "search",
    "segmentation.watershed_halo_m": "Watershed tile overlap (0: one flood of the whole "
                                     "raster)",
    "fuel.species_rule": "Species rule (height_stats: the paper's)",
    "fuel.conifer_apex_slope_min": "Crown shape rule: conifer when the crown falls off from "
                                   "its top by at least (m per m)",
    "fuel.conifer_mean_ratio": "Height rule: conifer when mean crown height exceeds this "
                               "share of its maximum",
    "fuel.conifer_std_max_m": "Height rule: … and its height standard deviation is below (δ)",
    "fuel.lai_broadleaf": "Leaf area index, broadleaf (m²/m²)",
    "fuel.lai_conifer": "Leaf area index, conifer (m²/m²)",
    "fuel.rho_broadleaf": "Fuel coefficient ρ, broadleaf (kg per m² of leaf area)",
    "fuel.rho_conifer": "Fuel coefficient ρ, conifer (kg per m² of leaf area)",
    "fuel.alpha_geo_boreal": "Latitude factor α_geo, boreal latitudes",
    "fuel.alpha_geo_tropical": "Latitude factor α_geo, tropical latitudes",
    "fuel.alpha_geo_temperate": "Latitude factor α_geo, temperate latitudes",
    "fuel.boreal_latitude_deg": "Boreal from |latitude|",
    "fuel.tropical_latitude_deg": "Tropical below |latitude|",
    "reconstruction.backend": "Reconstruction backend",
    "reconstruction.weights": "Pi3 weights file, model.safetensors (empty: the user cache)",
    "reconstruction.chunk_size": "Pi-Long chunk length (frames)",
    "reconstruction.chunk_overlap": "Pi-Long chunk overlap (frames)",
    "reconstruction.pilong_mode": "Pi-Long chunk alignment (chain: the paper's)",
    "reconstruction.pilong_image_width": "Pi-Long: frame width fed to Pi3 (px)",
    "reconstruction.pilong_loop_closure": "Pi-Long chain mode: close loops between revisits",
    "reconstruction.pilong_loop_chunk_size": "Pi-Long: frames taken around each end of a loop "
                                             "pair",
    "reconstruction.pilong_outlier_refit": "Pi-Long: refit chunk alignments without outlier "
                                           "pixels (off: the paper's)",
    "reconstruction.pilong_conf_threshold_coef": "Pi-Long: keep points with confidence ≥ this "
                                                 "× the chunk's mean",
    "reconstruction.pilong_sample_ratio": "Pi-Long: share of the confident points kept",
    "reconstruction.pilong_precision": "Pi3 trunk precision",
    "reconstruction.pilong_device": "Torch device (auto: CUDA when available, else CPU)",
    "reconstruction.mvs_max_width_px": "MVS: downscale frames wider than",
    "reconstruction.mvs_max_frames":
        "MVS: frames that get a depth map, spread over the flight (0: all)",
    "reconstruction.mvs_neighbours": "MVS: source frames matched against each reference frame",
    "reconstruction.mvs_triangulation_deg":
        "MVS: preferred angle between reference and neighbour rays",
    "reconstruction.mvs_min_triangulation_deg":
        "MVS: smallest angle between reference and neighbour rays",
    "reconstruction.mvs_max_triangulation_deg":
        "MVS: largest angle between reference and neighbour rays",
    "reconstruction.mvs_window_px": "MVS: side of the NCC matching window (odd)",
    "reconstruction.mvs_support_gamma":
        "MVS: colour difference (0..1) at which a window pixel's weight falls to 1/e",
    "reconstruction.mvs_search_range_m": "MVS: height range searched around the look-at point",
    "reconstruction.mvs_range_downscale":
        "MVS: resolution divisor of the coarse height-range sweep",
    "reconstruction.mvs_range_planes": "MVS: planes of the coarse height-range sweep",
    "reconstruction.mvs_range_min_ncc": "MVS: score a coarse estimate needs to bound the sweep",
    "reconstruction.mvs_range_margin_m": "MVS: margin added to the coarse height range",
    "reconstruction.mvs_sweep_step_px": "MVS: plane spacing of the full sweep, as parallax",
    "reconstruction.mvs_min_ncc": "MVS: drop pixels whose best NCC score (-1..1) is lower",
    "reconstruction.mvs_consistency_frames": "MVS: frames whose depth maps check each point",
    "reconstruction.mvs_consistent_views": "MVS: depth maps that must agree to keep a point",
    "reconstruction.mvs_reprojection_px":
        "MVS: reprojection error allowed in the consistency check",
    "reconstruction.mvs_depth_tolerance":
        "MVS: relative depth difference allowed in the consistency check",
    "reconstruction.mvs_visibility_frames":
        "MVS: frames that check each point for free-space violations",
    "reconstruction.mvs_visibility_violations":
        "MVS: drop a point seen through by this many frames",
    "reconstruction.mvs_visibility_tolerance":
        "MVS: relative depth by which a violating surface lies behind",
    "reconstruction.mvs_roi_radius_m":
        "MVS: keep points within this distance of the look-at point "
        "(0: the orbit radius; negative: all)",
    "reconstruction.mvs_voxel_m": "MVS: voxel size for averaging fused points (0: no thinning)",
    "reconstruction.mvs_device": "MVS: torch device (auto: CUDA when available)",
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

    @property
    def name(self) -> str:
        return f"{self.section}_{self.key}".upper()

    @property
    def dotted(self) -> str:
        return f"{self.section}.{self.key}"

    @property
    def is_crs(self) -> bool:
        """A CRS key (text the engine reads as EPSG code or WKT): a CRS selector in QGIS."""
        return self.key == "crs" and isinstance(self.default, str)

    def description(self) -> str:
        text = WORDING.get(self.dotted, self.key.replace("_", " ").capitalize())
        unit = next((unit for suffix, unit in UNITS.items() if self.key.endswith(suffix)), None)
        return f"{text} ({unit})" if unit else text

    def definition(self, advanced: bool = True) -> QgsProcessingParameterDefinition:
        """The Processing parameter; `advanced` ones sit in the dialog's Advanced section."""
        name, text, default = self.name, self.description(), self.default
        if self.is_crs:
            param = QgsProcessingParameterCrs(name, text, defaultValue=default or None,
                                              optional=True)
        elif self.choices:
            param = QgsProcessingParameterEnum(name, text, list(self.choices),
                                               defaultValue=self.choices.index(default))
        elif isinstance(default, bool):
            param = QgsProcessingParameterBoolean(name, text, defaultValue=default)
        elif isinstance(default, int):
            param = QgsProcessingParameterNumber(name, text, QgsProcessingParameterNumber.Integer,
                                                 defaultValue=default)
        elif isinstance(default, float):
            param = QgsProcessingParameterNumber(name, text, QgsProcessingParameterNumber.Double,
                                                 defaultValue=default)
        else:
            param = QgsProcessingParameterString(name, text, defaultValue=str(default),
                                                 optional=True)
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


def config_parameters(engine_config: dict[str, Any], sections: tuple[str, ...]
                      ) -> list[ConfigParameter]:
    """The scalar keys of `sections` in the engine's configuration (`engine.engine_config`),
    in the engine's order."""
    found = []
    for section in sections:
        for key, described in engine_config.get(section, {}).items():
            default = described["value"]
            if isinstance(default, bool | int | float | str):
                choices = described.get("choices")
                found.append(ConfigParameter(section, key, default,
                                             tuple(choices) if choices else None,
                                             described.get("doc", "")))
    return found


def preset_and_file_parameters() -> list[QgsProcessingParameterDefinition]:
    preset = QgsProcessingParameterEnum(
        PRESET, "Preset (parameters left at their defaults follow it)", list(PRESETS),
        defaultValue=0)
    config_file = QgsProcessingParameterFile(
        CONFIG_FILE, "Configuration file (TOML, from `forestfuel config --dump`)",
        extension="toml", optional=True)
    config_file.setFlags(config_file.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
    return [preset, config_file]


def toml_text(document: dict[str, Any]) -> str:
    """`document` (top-level scalars and one level of tables of scalars or lists) as TOML.

    QGIS's Python has no TOML writer, and the engine's configuration needs nothing more.
    """
    lines = [f"{key} = {_toml_value(value)}" for key, value in document.items()
             if not isinstance(value, dict)]
    for section, table in document.items():
        if isinstance(table, dict):
            lines.append(f"\n[{section}]")
            lines.extend(f"{key} = {_toml_value(value)}" for key, value in table.items())
    return "\n".join(lines) + "\n"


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
