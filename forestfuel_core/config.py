"""Every parameter of the method, its two presets, and TOML reading and writing.

The *paper* preset is the method exactly as published (docs/method.md#presets); the *default*
preset is what ForestFuel recommends, each difference measured. A TOML file overrides any key
of a preset; unknown keys are errors, so a typo never silently does nothing.

A step that has several methods (treetop detection, crown growing, ...) is chosen by name
in its section (`step(...)` fields, names from `forestfuel_core.methods`); each method's
parameters live on its own class and are set in a table named after it:

    [segmentation]
    treetops = "variable_window"
    [segmentation.variable_window]
    slope = 0.07
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import math
import textwrap
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from forestfuel_core.errors import InputError
from forestfuel_core.methods import method_class, method_labels, method_names
from forestfuel_core.plausibility import check_config_values

PRESETS = ("default", "paper")

MOVED = {
    "segmentation.method": 'segmentation.treetops ("prominence", "variable_window", or '
    '"tree_cores" for the former "core_watershed")',
    "segmentation.core_alpha": "segmentation.tree_cores.alpha",
    "segmentation.window_slope": "segmentation.variable_window.slope",
    "segmentation.window_intercept_m": "segmentation.variable_window.intercept_m",
    "segmentation.window_max_radius_m": "segmentation.variable_window.max_radius_m",
    "segmentation.watershed_halo_m": "segmentation.watershed.halo_m",
    "align.robust": 'align.estimator ("robust", or "umeyama" for robust = false)',
    "align.outlier_threshold_m": "align.robust.outlier_threshold_m",
    "align.outlier_sigmas": "align.robust.outlier_sigmas",
    "align.min_outlier_threshold_m": "align.robust.min_outlier_threshold_m",
    "raster.relative_threshold": "raster.relative.threshold",
    "raster.ground_cell_size_m": "raster.ground_filter.cell_size_m (and "
    "raster.ground_class.cell_size_m)",
    "raster.ground_max_window_m": "raster.ground_filter.max_window_m",
    "raster.ground_slope": "raster.ground_filter.slope",
    "raster.ground_initial_distance_m": "raster.ground_filter.initial_distance_m",
    "raster.ground_max_distance_m": "raster.ground_filter.max_distance_m",
    "raster.ground_low_outlier_m": "raster.ground_filter.low_outlier_m",
    "reconstruction.weights": "reconstruction.pilong.weights",
    "reconstruction.chunk_size": "reconstruction.pilong.chunk_size",
    "reconstruction.chunk_overlap": "reconstruction.pilong.chunk_overlap",
    "reconstruction.pilong_mode": "reconstruction.pilong.mode",
    "reconstruction.pilong_image_width": "reconstruction.pilong.image_width",
    "reconstruction.pilong_loop_closure": "reconstruction.pilong.loop_closure",
    "reconstruction.pilong_loop_chunk_size": "reconstruction.pilong.loop_chunk_size",
    "reconstruction.pilong_outlier_refit": "reconstruction.pilong.outlier_refit",
    "reconstruction.pilong_conf_threshold_coef": "reconstruction.pilong.conf_threshold_coef",
    "reconstruction.pilong_sample_ratio": "reconstruction.pilong.sample_ratio",
    "reconstruction.pilong_precision": "reconstruction.pilong.precision",
    "reconstruction.pilong_device": "reconstruction.pilong.device",
    "reconstruction.mvs_max_width_px": "reconstruction.mvs.max_width_px",
    "reconstruction.mvs_max_frames": "reconstruction.mvs.max_frames",
    "reconstruction.mvs_neighbours": "reconstruction.mvs.neighbours",
    "reconstruction.mvs_triangulation_deg": "reconstruction.mvs.triangulation_deg",
    "reconstruction.mvs_min_triangulation_deg": "reconstruction.mvs.min_triangulation_deg",
    "reconstruction.mvs_max_triangulation_deg": "reconstruction.mvs.max_triangulation_deg",
    "reconstruction.mvs_window_px": "reconstruction.mvs.window_px",
    "reconstruction.mvs_support_gamma": "reconstruction.mvs.support_gamma",
    "reconstruction.mvs_search_range_m": "reconstruction.mvs.search_range_m",
    "reconstruction.mvs_range_downscale": "reconstruction.mvs.range_downscale",
    "reconstruction.mvs_range_planes": "gone: the coarse sweep's planes follow "
    "reconstruction.mvs.sweep_step_px",
    "reconstruction.mvs_range_min_ncc": "reconstruction.mvs.range_min_ncc",
    "reconstruction.mvs_range_margin_m": "reconstruction.mvs.range_margin_m",
    "reconstruction.mvs_sweep_step_px": "reconstruction.mvs.sweep_step_px",
    "reconstruction.mvs_min_ncc": "reconstruction.mvs.min_ncc",
    "reconstruction.mvs_consistency_frames": "reconstruction.mvs.consistency_frames",
    "reconstruction.mvs_consistent_views": "reconstruction.mvs.consistent_views",
    "reconstruction.mvs_reprojection_px": "reconstruction.mvs.reprojection_px",
    "reconstruction.mvs_depth_tolerance": "reconstruction.mvs.depth_tolerance",
    "reconstruction.mvs_visibility_frames": "reconstruction.mvs.visibility_frames",
    "reconstruction.mvs_visibility_violations": "reconstruction.mvs.visibility_violations",
    "reconstruction.mvs_visibility_tolerance": "reconstruction.mvs.visibility_tolerance",
    "reconstruction.mvs_roi_radius_m": "reconstruction.mvs.roi_radius_m",
    "reconstruction.mvs_voxel_m": "reconstruction.mvs.voxel_m",
    "reconstruction.mvs_device": "reconstruction.mvs.device",
    "fuel.conifer_apex_slope_min": "fuel.crown_shape.min_apex_slope",
    "fuel.conifer_mean_ratio": "fuel.height_stats.mean_ratio",
    "fuel.conifer_std_max_m": "fuel.height_stats.max_std_m",
}
"""Keys of earlier versions -> where they are now (a TOML file that sets one gets an error
that says so)."""


def choice(default: tuple[str, str], *others: tuple[str, str]) -> Any:
    """A text parameter that takes one of a few values, each given as (value, label): the
    default first. The label is what a dialog shows for the value (`config --describe`)."""
    options = (default, *others)
    return field(
        default=default[0],
        metadata={"choices": tuple(value for value, _ in options), "labels": dict(options)},
    )


def step(name: str, default: str) -> Any:
    """The parameter that chooses the method of step `name` (one of the registry's names for
    it, `forestfuel_core.methods`); `default` is the method the field starts with."""
    return field(default=default, metadata={"step": name})


@dataclass
class Section:
    """A section of the configuration: its own keys (the dataclass fields) and, for each of
    its `step` fields, one parameter object per registered method, in `methods` by name."""

    methods: dict[str, Any] = field(default_factory=dict, repr=False)
    """{method name: its parameters (a frozen method object)}, for every method of every
    step of the section; filled with the defaults of the methods not given."""

    def __post_init__(self) -> None:
        for step_name in self.steps().values():
            for method in method_names(step_name):
                self.methods.setdefault(method, method_class(step_name, method)())

    @classmethod
    def steps(cls) -> dict[str, str]:
        """{key: step} of the keys that choose a method."""
        return {f.name: f.metadata["step"] for f in dataclasses.fields(cls) if "step" in f.metadata}

    @classmethod
    def own_keys(cls) -> tuple[str, ...]:
        """The section's own keys, in order (the method tables aside)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "methods")

    def chosen(self, key: str) -> Any:
        """The method object that `key` (a `step` field) names, with its parameters."""
        return self.methods[check_choice(self, key)]

    def tune(self, method: str, **parameters: Any) -> None:
        """Set parameters of `method` (as a preset does). The section gets a new `methods`
        dict, so a copy made with `dataclasses.replace` keeps its own."""
        self.methods = {
            **self.methods,
            method: dataclasses.replace(self.methods[method], **parameters),
        }

    def to_dict(self) -> dict[str, Any]:
        """The section's keys, then a table per method that has parameters (what TOML and
        summary.json hold)."""
        return {
            **{key: getattr(self, key) for key in self.own_keys()},
            **{
                name: dataclasses.asdict(method)
                for name, method in self.methods.items()
                if dataclasses.fields(method)
            },
        }


@dataclass
class AlignConfig(Section):
    """Sim3 metric recovery (docs/method.md#metric-recovery-and-georeferencing)."""

    estimator: str = step("sim3", "robust")
    """Sim3 estimator: "robust" (default: down-weight and reject outlier frames) or
    "umeyama" (paper: plain least squares over every frame)."""
    crs: str = ""
    """CRS of the georeferenced cloud and of every output made from it: any projected CRS in
    metres (e.g. "EPSG:25832" for ETRS89 / UTM 32N, "EPSG:2056" for the Swiss grid); empty:
    the WGS84 UTM zone of the scene, or for a cloud run the cloud's own CRS where it is in
    metres (one in feet or degrees is reprojected to the UTM zone of its centre)."""


@dataclass
class RasterConfig(Section):
    """Rasterisation, terrain and canopy definition (docs/method.md#canopy-rasters)."""

    cell_size_m: float | str = field(default="auto", metadata={"number_or": "auto"})
    """Raster cell size in metres, or "auto": the finest multiple of 0.25 m within 0.25-1.0 m
    no finer than the mean spacing of the cloud's first returns (sqrt(1 / density), density
    from the header's point count and extent), so that a cell holds a point on average
    (canopy.chm.auto_cell_size_m). Dense photogrammetric clouds get 0.25 m, airborne LiDAR of
    4 to 16 points/m2 0.5 m. A finer number is taken: each point then stands for the cells
    within its spacing (canopy.rasterize.spread_sparse_points)."""
    height_normalized: bool = False
    """The cloud's z is already height above ground (airborne LiDAR tiles): DTM = 0."""
    cell_top: str = choice(
        ("auto", "Automatic: quarter mean for an image reconstruction, else highest"),
        ("highest", "Highest point of the cell"),
        ("quarter_mean", "Mean of the highest point of each quarter of the cell"),
    )
    """The height of a cell's top surface (DSM, CHM): "highest": its highest point (LiDAR's
    first returns); "quarter_mean": the mean of the highest points of its four quarters
    (a cloud matched from images holds some ten noisy estimates of one surface per cell;
    their highest rides on the noise's upper tail and on stray points, bumps on broad crowns
    that split them: four synthetic GES scenes reconstructed by MVS, detection F1 0.79-0.95
    against 0.68-0.89); "auto": "quarter_mean" for the cloud a run reconstructs from a GES
    track (`run --track`, `demo`), "highest" for a given cloud."""
    leveling: str = choice(
        ("none", "None: trust the georeferenced up axis"),
        ("pca", "Plane of the least principal axis (paper)"),
    )
    """"pca" subtracts the plane normal to the cloud's least principal axis from z (paper);
    "none" trusts the georeferenced up axis."""
    terrain: str = step("terrain", "ground_filter")
    """Terrain model: "ground_filter": progressive morphological filter on the lowest points,
    interpolated under the canopy (default); "ground_class": the points a LAS/LAZ file
    classifies as ground (class 2), interpolated between them; "lowest": a flat ground at
    the lowest surface cell (paper). Not used for height-normalised clouds."""
    canopy_threshold: str = step("canopy", "absolute")
    """Canopy rule: "absolute": canopy where CHM >= min_height_m; "relative": normalised
    height above a share of its range (paper)."""
    min_height_m: float = 2.0
    """The lowest canopy height (the absolute rule; the forestry convention of lidR and
    ForestTools); holes that reach lower cells fill no higher than their rim."""
    min_relative_density: float = 0.2
    """Cells whose surroundings (5 m radius) hold fewer points than this share of the
    cloud's median are left without data: the sparse rim of an image reconstruction, seen
    only at grazing angles, holds noise rather than canopy (0 keeps every cell)."""
    fill_holes: bool = True
    """Fill empty CHM cells before segmentation (unfilled holes fragment tree cores); a hole
    that reaches a cell below min_height_m fills no higher than its lowest rim cell, so that
    ground hidden beside a crown stays ground (rasters.fill_holes)."""
    fill_max_distance_m: float = 2.0
    """Cells farther than this from any point stay no-data (outside the survey)."""
    drop_noise: bool = True
    """Leave out the points a LAS/LAZ file classifies as noise (ASPRS classes 7, low noise,
    and 18, high noise) or flags as withheld, as a survey's own surface models do: a bird or a
    multipath return would otherwise stand in the DSM as a tree, a low point under the ground
    pull the DTM down (how many: summary.json rasters.noise_points_dropped)."""


@dataclass
class SegmentationConfig(Section):
    """Tree crowns (docs/method.md#treetops-and-crowns): treetops, then crowns grown from them."""

    treetops: str = step("treetops", "prominence")
    """Treetop detector: "prominence" (default: the variable-window treetops, less those whose
    saddle to a taller top is shallow or whose crown would be a fragment, relative to the
    tree's height), "variable_window" (those treetops as they are) or "tree_cores" (paper,
    after Chen et al. 2006: the centres of the tallest canopy)."""
    crowns: str = step("crowns", "watershed")
    """Crown grower: "watershed" (the crowns flood down from the treetops; with "prominence"
    treetops, the detector's basins joined as their tops were, the same flood)."""
    min_tree_height_m: float = 2.0
    """Treetops (and crowns) lower than this are not trees; 0 keeps every crown (paper)."""
    smoothing_sigma_m: float = 0.1
    """Gaussian smoothing of the CHM before the treetop search and the watershed; 0 is none."""
    treetop_at: str = choice(
        ("elevation", "Highest point of the crown (terrain known)"),
        ("height", "Highest CHM cell of the crown"),
    )
    """Where a crown's treetop is: "elevation": its highest point above the datum (CHM +
    DTM) when the run knows the terrain (a cloud that is not height-normalised), as a tree's
    apex is; on a slope a flat crown's highest CHM cell slides to its downhill edge
    (synthetic broadleaf stand: F1 0.81 against 0.71; open stand 0.960 against 0.964, closed
    0.900 both). "height": its highest CHM cell, or the detector's cell (paper)."""


@dataclass
class FuelConfig(Section):
    """Species, LAI and fuel load (docs/method.md#species-lai-and-fuel-load)."""

    species_rule: str = step("species", "crown_shape")
    """Species rule: "crown_shape" (default: a sharp apex is a conifer) or "height_stats"
    (paper: the crown's height statistics)."""
    lai_broadleaf: float = 5.5
    """Leaf area index of broadleaf crowns (paper, Table 1)."""
    lai_conifer: float = 3.0
    """Leaf area index of conifer crowns (paper, Table 1)."""
    rho_broadleaf: float = 3.8
    """Fuel per unit leaf area (kg m-2), broadleaf."""
    rho_conifer: float = 2.5
    """Fuel per unit leaf area (kg m-2), conifer."""
    alpha_geo_boreal: float = 0.85
    """|latitude| >= boreal_latitude_deg."""
    alpha_geo_tropical: float = 1.15
    """|latitude| < tropical_latitude_deg."""
    alpha_geo_temperate: float = 1.0
    """Between the tropical and boreal latitudes."""
    boreal_latitude_deg: float = 50.0
    """Where the boreal zone begins (absolute latitude)."""
    tropical_latitude_deg: float = 23.5
    """Where the tropical zone ends (absolute latitude)."""


@dataclass
class ReconstructionConfig(Section):
    """Which backend makes the cloud; each backend's settings are in its table."""

    backend: str = step("backend", "auto")
    """"auto" (pilong when Pi3 weights are found, else mvs), "mvs" (known-pose multi-view
    stereo) or "pilong" (Pi3 in chunks, the paper's)."""


@dataclass
class PlanConfig(Section):
    """GES flight planning (`forestfuel plan`; its options override these). The camera looks
    at the target, so radius, altitude and tilt are tied: tan(tilt) = radius / altitude."""

    pattern: str = choice(
        ("orbit", "Orbit: one circle"), ("spiral", "Spiral: tightening toward the centre")
    )
    """"orbit" (one circle around the target) or "spiral" (tightening toward the centre at
    constant altitude)."""
    direction: str = choice(("cw", "Clockwise"), ("ccw", "Counter-clockwise"))
    """Direction of flight seen from above: "cw" clockwise, "ccw" counter-clockwise."""
    radius_m: float = 0.0
    """Horizontal distance of the cameras from the target (a spiral's outer radius); 0: from
    the altitude and tilt, or where every frame sees the whole area."""
    altitude_m: float = 0.0
    """Camera height above the target's ground; 0: from the radius and tilt, or where every
    frame sees the whole area."""
    tilt_deg: float = 0.0
    """Camera tilt at the radius, 0 < tilt < 89 (straight down is 0, the horizon 90); 0: 45
    degrees unless radius and altitude imply it. Give at most two of radius, altitude, tilt."""
    frames: int = 180
    """Number of images (at least 2)."""
    frame_rate: float = 30.0
    """Frames per second of the GES project."""
    width: int = 1920
    """Image width in pixels."""
    height: int = 1080
    """Image height in pixels."""
    fov_deg: float = 30.0
    """Vertical field of view (GES allows 1 to 179 degrees)."""
    turns: float = 2.0
    """Spiral: revolutions from the outer to the inner radius."""
    inner_radius_m: float = 0.0
    """Spiral: the radius it ends at; 0: a quarter of the radius."""
    start_bearing_deg: float = 180.0
    """Where the first camera is, seen from the target, clockwise from north (180: south)."""
    area_radius_m: float = 100.0
    """Radius of the area around a point target (an area of interest brings its own)."""
    min_overlap: float = 0.6
    """Refuse the plan when consecutive frames share less than this fraction of their ground
    footprint (matching breaks up below about 0.6 to 0.7)."""
    min_coverage: float = 0.8
    """Refuse the plan when less than this share of the area is seen by min_views frames."""
    min_views: int = 3
    """Frames that must see a point of the area (three lets one bad view be outvoted)."""
    max_view_step_deg: float = 15.0
    """Refuse the plan when neighbouring views, seen from the target, are more than this
    apart (circular-flight guidance: one image every 5 to 10 degrees)."""


@dataclass
class Config:
    """Every parameter, by section, and the preset they started from."""

    preset: str = choice(
        ("default", "ForestFuel default (measured improvements)"),
        ("paper", "The paper's method exactly"),
    )
    align: AlignConfig = field(default_factory=AlignConfig)
    raster: RasterConfig = field(default_factory=RasterConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    fuel: FuelConfig = field(default_factory=FuelConfig)
    reconstruction: ReconstructionConfig = field(default_factory=ReconstructionConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)

    def sections(self) -> dict[str, Section]:
        """{section name: section}, in order."""
        return {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "preset"
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "preset": self.preset,
            **{name: section.to_dict() for name, section in self.sections().items()},
        }


def preset(name: str) -> Config:
    """The configuration of a named preset ("default" or "paper")."""
    if name == "default":
        return Config()
    if name == "paper":
        config = Config(
            preset="paper",
            align=AlignConfig(estimator="umeyama"),
            raster=RasterConfig(
                cell_size_m=0.25,
                cell_top="highest",
                leveling="pca",
                terrain="lowest",
                canopy_threshold="relative",
                min_relative_density=0.0,
                fill_holes=False,
            ),
            segmentation=SegmentationConfig(
                treetops="tree_cores",
                min_tree_height_m=0.0,
                smoothing_sigma_m=0.0,
                treetop_at="height",
            ),
            fuel=FuelConfig(species_rule="height_stats"),
        )
        config.segmentation.tune("watershed", halo_m=0.0)
        config.reconstruction.tune("pilong", mode="chain", outlier_refit=False)
        return config
    raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}", field="preset")


def load_config(path: str | Path | None = None, preset_name: str | None = None) -> Config:
    """The preset (from `preset_name`, else the file's `preset` key, else "default") with the
    file's keys applied on top: a section's own keys, and a table per method."""
    overrides: dict[str, Any] = {}
    if path is not None:
        try:
            overrides = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read config: {exc.strerror}", path) from exc
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"not valid TOML: {exc}", path) from exc
    name = preset_name or overrides.get("preset", "default")
    try:
        config = preset(name)
    except InputError as exc:
        raise InputError(exc.message, None if preset_name else path, "preset") from None
    sections = config.sections()
    for section_name, values in overrides.items():
        if section_name == "preset":
            continue
        if section_name not in sections or not isinstance(values, dict):
            raise InputError("unknown config section", path, section_name)
        _apply(sections[section_name], section_name, values, path)
    check_config_values(overrides, path)
    return config


def _apply(
    section: Section, section_name: str, values: dict[str, Any], path: str | Path | None
) -> None:
    """Set the keys and method tables of one TOML section on `section`."""
    for key, value in values.items():
        dotted = f"{section_name}.{key}"
        if key in section.methods:
            if not isinstance(value, dict):
                raise InputError(
                    f"expected a table of the {key} method's parameters, got {value!r}",
                    path,
                    dotted,
                )
            section.methods = {
                **section.methods,
                key: _replaced(section.methods[key], value, path, dotted),
            }
        elif key in section.own_keys():
            number_or = _metadata(section, key).get("number_or")
            if number_or is not None:
                setattr(section, key, number_or_word(value, number_or, path, dotted))
                continue
            setattr(section, key, _typed(value, type(getattr(section, key)), path, dotted))
            check_choice(section, key, path)
        elif dotted in MOVED:
            raise InputError(
                f"this key is now {MOVED[dotted]} (see `forestfuel config --dump`)", path, dotted
            )
        else:
            raise InputError("unknown config key", path, dotted)


def _replaced(method: Any, values: dict[str, Any], path: str | Path | None, table: str) -> Any:
    """`method` with the parameters of its TOML table set, each checked."""
    known = {f.name for f in dataclasses.fields(method)}
    changes = {}
    for key, value in values.items():
        if key not in known:
            raise InputError("unknown parameter of this method", path, f"{table}.{key}")
        changes[key] = _typed(value, type(getattr(method, key)), path, f"{table}.{key}")
        _check_value(changes[key], choices_of(method, key), path, f"{table}.{key}")
    try:
        return dataclasses.replace(method, **changes)
    except InputError as exc:  # a method's own check of its parameters
        raise InputError(exc.message, path, exc.field) from exc


def _metadata(section: Any, key: str) -> Any:
    """The dataclass field metadata of `section.key` (choices, labels, step, number_or)."""
    return {f.name: f for f in dataclasses.fields(section)}[key].metadata


def _typed(value: Any, expected: type, path: str | Path | None, dotted: str) -> Any:
    """`value` as a parameter of type `expected` (an int is a float), else an InputError."""
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, expected):
        raise InputError(f"expected {expected.__name__}, got {value!r}", path, dotted)
    return value


def number_or_word(
    value: Any, word: str, path: str | Path | None = None, name: str = ""
) -> float | str:
    """A positive number (also written as text, as the QGIS plugin passes it) or `word`."""
    if value == word:
        return word
    try:
        number = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        number = math.nan
    if not number > 0 or math.isinf(number):
        raise InputError(f"expected a positive number or {word!r}, got {value!r}", path, name)
    return number


def choices_of(section: Any, key: str) -> tuple[str, ...] | None:
    """The values a text parameter takes (`choice` fields, and the method names of a `step`
    field), None for the others."""
    metadata = _metadata(section, key)
    if "step" in metadata:
        return method_names(metadata["step"])
    return metadata.get("choices")


def labels_of(section: Any, key: str) -> dict[str, str] | None:
    """{choice: label} of a text parameter (what a dialog lists for each choice), None for
    the others."""
    metadata = _metadata(section, key)
    if "step" in metadata:
        return method_labels(metadata["step"])
    return metadata.get("labels")


def check_choice(
    section: Any, key: str, path: str | Path | None = None, table: str | None = None
) -> str:
    """`section.key`, or an InputError naming the key and its choices when it is not one.
    `section` is a config section, or a method object whose `table` is given (such as
    "reconstruction.mvs")."""
    value = getattr(section, key)
    _check_value(value, choices_of(section, key), path, f"{table or _section_name(section)}.{key}")
    return value


def _check_value(
    value: Any, choices: tuple[str, ...] | None, path: str | Path | None, dotted: str
) -> None:
    if choices is not None and value not in choices:
        raise InputError(f"{value!r} is not one of {', '.join(choices)}", path, dotted)


def _section_name(section: Any) -> str:
    """ "raster" for a RasterConfig, and so on."""
    return next(f.name for f in dataclasses.fields(Config) if f.default_factory is type(section))


def describe_config(config: Config) -> dict[str, dict[str, dict[str, Any]]]:
    """Every parameter of `config`: {section: {key: {"value", "choices", "labels", "doc",
    "step", "method"}}}, with the choices of the text parameters that take one of a few (else
    None), a label for each choice ({choice: label}, what a dialog lists; else None) and the
    documentation written under each field. A section's own keys come first; then
    each method's parameters as "method.key". "step" is the section key that chooses a
    method: on a method's parameter, the key that chooses its method ("method" is that
    method's name); on the choosing key itself, its own name; None (and "method" None) on
    the other keys. So a program shows a method's parameters only where
    `section[entry["step"]]["value"] == entry["method"]`. What `forestfuel config
    --describe` prints and the QGIS plugin builds its parameters from."""
    described: dict[str, dict[str, dict[str, Any]]] = {}
    for section_name, section in config.sections().items():
        steps = section.steps()
        table = {
            key: _described(section, key, key if key in steps else None, None)
            for key in section.own_keys()
        }
        for key, step_name in steps.items():
            for method in method_names(step_name):
                parameters = section.methods[method]
                table.update(
                    {
                        f"{method}.{f.name}": _described(parameters, f.name, key, method)
                        for f in dataclasses.fields(parameters)
                    }
                )
        described[section_name] = table
    return described


def _described(owner: Any, key: str, step_key: str | None, method: str | None) -> dict[str, Any]:
    return {
        "value": getattr(owner, key),
        "choices": choices_of(owner, key),
        "labels": labels_of(owner, key),
        "doc": field_docs(type(owner)).get(key, ""),
        "step": step_key,
        "method": method,
    }


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """{field: the string literal that follows it} in the class's source (the attribute
    docstrings that tools such as Sphinx read), with whitespace runs made single spaces."""
    node = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    docs = {}
    for statement, following in zip(node.body, node.body[1:], strict=False):
        if (
            isinstance(statement, ast.AnnAssign)
            and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def dump_config(config: Config) -> str:
    """The configuration as TOML text (what `forestfuel config --dump` prints)."""
    return tomli_w.dumps(config.to_dict())
