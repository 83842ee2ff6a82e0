"""Every parameter of the method, its two presets, and TOML reading and writing.

The *paper* preset is the method exactly as published (method.md); the *default* preset is
what ForestFuel recommends, each difference measured. A TOML file overrides any key of a
preset; unknown keys are errors, so a typo never silently does nothing.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from forestfuel_core.errors import InputError
from forestfuel_core.plausibility import check_config_values

PRESETS = ("default", "paper")


def choice(default: str, *others: str) -> Any:
    """A text parameter that takes one of a few values: `default`, then the others."""
    return field(default=default, metadata={"choices": (default, *others)})


@dataclass
class AlignConfig:
    """Sim3 metric recovery (method.md section 3)."""

    robust: bool = True
    """Down-weight and reject outlier frames (default); False is plain Umeyama (paper)."""
    outlier_threshold_m: float = 0.0
    """Residual above which a frame is rejected; 0 picks it from the residuals (MAD rule)."""
    outlier_sigmas: float = 4.0
    """MAD rule: reject beyond this many robust sigmas (sigma = median residual / 1.538);
    4 keeps 99.9 % of frames whose error is Gaussian."""
    min_outlier_threshold_m: float = 0.01
    """MAD rule: never reject a frame closer than this, however small the median residual."""
    crs: str = ""
    """CRS of the georeferenced cloud and of every output made from it: any projected CRS in
    metres (e.g. "EPSG:25832" for ETRS89 / UTM 32N, "EPSG:2056" for the Swiss grid); empty:
    the WGS84 UTM zone of the scene."""


@dataclass
class RasterConfig:
    """Rasterisation, terrain and canopy definition (method.md section 4)."""

    cell_size_m: float = 0.25
    """Raster cell size; 0.25 m suits photogrammetric clouds, 0.5 m airborne LiDAR."""
    height_normalized: bool = False
    """The cloud's z is already height above ground (airborne LiDAR tiles): DTM = 0."""
    leveling: str = choice("none", "pca")
    """"pca" subtracts the plane normal to the cloud's least principal axis from z (paper);
    "none" trusts the georeferenced up axis."""
    terrain: str = choice("ground_filter", "ground_class", "lowest")
    """"ground_filter": progressive morphological filter on the lowest points, interpolated
    under the canopy (default); "ground_class": the points a LAS/LAZ file classifies as
    ground (class 2), interpolated between them; "lowest": a flat ground at the lowest
    surface cell (paper)."""
    ground_cell_size_m: float = 1.0
    """Cell size of the grid of lowest points the ground filter works on."""
    ground_max_window_m: float = 33.0
    """Largest opening window: wider than the widest patch of canopy with no ground seen."""
    ground_slope: float = 0.3
    """Terrain slope (rise over run) the ground filter tolerates between window sizes."""
    ground_initial_distance_m: float = 0.3
    """Height above the opened surface at which a cell stops being ground, smallest window."""
    ground_max_distance_m: float = 2.5
    """Cap on that height for large windows (objects lower than this may stay ground)."""
    ground_low_outlier_m: float = 1.0
    """A cell whose lowest point is this far below the lowest point of each neighbouring
    cell holds a stray point, not terrain (0 keeps every cell)."""
    canopy_threshold: str = choice("absolute", "relative")
    """"absolute": canopy where CHM >= min_height_m; "relative": normalised height >
    relative_threshold (paper)."""
    min_height_m: float = 2.0
    """Absolute rule: the lowest canopy height (the forestry convention of lidR and
    ForestTools)."""
    relative_threshold: float = 0.15
    """Relative rule: the share of the normalised height range above which a cell is canopy
    (paper: "typically 0.15")."""
    min_relative_density: float = 0.2
    """Cells whose surroundings (1 m radius) hold fewer points than this share of the
    cloud's median are left without data: the sparse rim of an image reconstruction, seen
    only at grazing angles, holds noise rather than canopy (0 keeps every cell)."""
    fill_holes: bool = True
    """Fill empty CHM cells before segmentation (unfilled holes fragment tree cores); a hole
    that reaches a cell below min_height_m fills no higher than its lowest rim cell, so that
    ground hidden beside a crown stays ground (rasters.fill_holes)."""
    fill_max_distance_m: float = 2.0
    """Cells farther than this from any point stay no-data (outside the survey)."""


@dataclass
class SegmentationConfig:
    """Tree crowns (method.md section 5)."""

    method: str = choice("variable_window", "core_watershed")
    """"variable_window" (default) or "core_watershed" (paper, after Chen et al. 2006)."""
    min_tree_height_m: float = 2.0
    """Treetops (and crowns) lower than this are not trees; 0 keeps every crown (paper)."""
    core_alpha: float = 0.5
    """Paper: tree cores are h > mu_h + core_alpha * sigma_h over the canopy cells."""
    window_slope: float = 0.07
    """Default: treetop search radius = window_slope * h + window_intercept_m (ForestTools'
    window for its Kootenay example; measured better than 0.06 h + 0.5 m on MixedConifer,
    Kootenay and the synthetic stands)."""
    window_intercept_m: float = 0.8
    """Default: the intercept of that treetop search radius."""
    window_max_radius_m: float = 8.0
    """Default: the treetop search radius is capped at this (bounds the work on very tall
    trees)."""
    smoothing_sigma_m: float = 0.1
    """Gaussian smoothing of the CHM before the treetop search and the watershed; 0 is none."""
    watershed_halo_m: float = 20.0
    """The watershed floods 512-cell tiles with this much overlap (fast, and equal to one
    flood of the whole raster for crowns up to about this radius); 0 floods it at once
    (paper: its flood crosses flat ground between the cores, so it is not local)."""


@dataclass
class FuelConfig:
    """Species, LAI and fuel load (method.md section 6)."""

    species_rule: str = choice("crown_shape", "height_stats")
    """"crown_shape" (default: sharp apex = conifer) or "height_stats" (paper)."""
    conifer_apex_slope_min: float = 1.0
    """crown_shape: conifer when the crown falls off from its top by at least this many
    metres per metre (45 degrees) over the inner half of its radius (trees.crown_apex_slope)."""
    conifer_mean_ratio: float = 0.6
    """height_stats: conifer when mean crown height > conifer_mean_ratio * max height and
    the height standard deviation < conifer_std_max_m."""
    conifer_std_max_m: float = 2.0
    """height_stats: the largest height standard deviation of a conifer crown (delta)."""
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
class ReconstructionConfig:
    """Which backend makes the cloud, and its settings."""

    backend: str = choice("auto", "mvs", "pilong")
    """"auto" (pilong when weights are configured, else mvs), "mvs" or "pilong"."""
    weights: str = ""
    """Path to Pi3 model.safetensors; empty means the user cache."""
    chunk_size: int = 60
    """Pi-Long: frames per Pi3 run."""
    chunk_overlap: int = 30
    """Pi-Long: frames shared by neighbouring chunks (they tie the chunks together)."""
    pilong_mode: str = choice("anchored", "chain")
    """"anchored" (each chunk Sim3-aligned to the GES camera centres, no drift) or "chain"
    (paper: chunk-to-chunk alignment + loop closure; metric scale comes from `align`)."""
    pilong_image_width: int = 504
    """Frames are resized to this width (height to the aspect ratio, multiples of 14)."""
    pilong_loop_closure: bool = True
    """Chain mode: loop chunks between revisits found from the GES camera geometry."""
    pilong_loop_chunk_size: int = 20
    """Frames taken around each end of a loop pair (a loop chunk has twice as many)."""
    pilong_outlier_refit: bool = True
    """Finish each chunk alignment by refitting without outlier pixels (paper: Huber IRLS
    only, whose scale is ~2.5 % off with 20 % wrong pixels; the refit brings it to 0.01 %)."""
    pilong_conf_threshold_coef: float = 0.75
    """Keep points with confidence >= coef x the chunk's mean confidence."""
    pilong_sample_ratio: float = 0.015
    """Fraction of the confident points kept (random, seeded); 1.0 keeps all."""
    pilong_precision: str = choice("bfloat16", "float32")
    """Pi3 trunk precision: "bfloat16" (autocast) or "float32"; output heads are float32."""
    pilong_device: str = "auto"
    """"auto" (CUDA when available, else CPU), or a torch device such as "cuda:1"."""
    # Known-pose multi-view stereo (backend "mvs", reconstruction/mvs.py)
    mvs_max_width_px: int = 960
    """Frames wider than this are downscaled first (cost grows with the pixel count)."""
    mvs_max_frames: int = 60
    """At most this many frames, evenly spread over the flight, get a depth map (0: all);
    time and memory grow with it."""
    mvs_neighbours: int = 4
    """Source frames matched against each reference frame."""
    mvs_triangulation_deg: float = 10.0
    """Preferred angle between the viewing rays of a reference and a neighbour."""
    mvs_min_triangulation_deg: float = 3.0
    """Neighbours whose rays meet at less than this are not used (depth too uncertain)."""
    mvs_max_triangulation_deg: float = 45.0
    """Neighbours whose rays meet at more than this are not used (the views differ too much
    to match)."""
    mvs_window_px: int = 5
    """Side of the NCC window (odd)."""
    mvs_support_gamma: float = 0.03
    """Colour difference (mean over RGB, 0..1) at which a window pixel's weight falls to 1/e
    (adaptive support weights: smaller keeps depth edges sharper, noisier elsewhere)."""
    mvs_search_range_m: float = 200.0
    """Heights where the scene may be, centred on the point the cameras look at; a coarse
    sweep over it finds the heights the scene actually occupies."""
    mvs_range_downscale: int = 8
    """The coarse sweep that finds the scene's heights runs at 1 / this resolution (frames
    stay at least 80 px wide)."""
    mvs_range_planes: int = 80
    """Planes of that coarse sweep."""
    mvs_range_min_ncc: float = 0.6
    """The coarse sweep keeps estimates scoring at least this NCC."""
    mvs_range_margin_m: float = 8.0
    """The 0.5 and 99.5 percentiles of the coarse estimates, widened by this, bound the
    full-resolution sweep."""
    mvs_sweep_step_px: float = 1.0
    """Plane spacing of the full-resolution sweep, as the parallax it causes (pixels)."""
    mvs_min_ncc: float = 0.3
    """Pixels whose best matching score (NCC, -1..1) is lower are dropped."""
    mvs_consistency_frames: int = 8
    """Frames whose depth maps check each point: the stereo neighbours, then the frames
    nearest to the reference."""
    mvs_consistent_views: int = 3
    """A point is kept when this many of those depth maps agree with it."""
    mvs_reprojection_px: float = 0.5
    """Largest distance (pixels) between a pixel and its point's round trip through another
    frame's depth map, for the two to agree. Mixed pixels on crown silhouettes fail a tight
    round trip: measured on the demo scene, 1.0 px overstates the canopy area by 4.6 %,
    0.5 px by 1.9 %, at 98 % canopy completeness."""
    mvs_depth_tolerance: float = 0.005
    """Relative depth difference allowed in the consistency check."""
    mvs_visibility_frames: int = 12
    """Frames, spread over the flight, that check each point for free-space violations."""
    mvs_visibility_violations: int = 3
    """A point is dropped when this many of those frames see surface behind it."""
    mvs_visibility_tolerance: float = 0.01
    """Relative depth by which that surface must lie behind the point."""
    mvs_roi_radius_m: float = 0.0
    """Keep points within this horizontal distance of the look-at point; 0: the cameras'
    largest horizontal distance from it (the orbit radius); negative: keep all."""
    mvs_voxel_m: float = 0.05
    """Fused points are averaged on a voxel grid of this size (0: no thinning)."""
    mvs_device: str = choice("auto", "cpu", "cuda")
    """"auto" (CUDA when available, else CPU), "cpu" or "cuda"."""


@dataclass
class Config:
    """Every parameter, by section, and the preset they started from."""

    preset: str = choice("default", "paper")
    align: AlignConfig = field(default_factory=AlignConfig)
    raster: RasterConfig = field(default_factory=RasterConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    fuel: FuelConfig = field(default_factory=FuelConfig)
    reconstruction: ReconstructionConfig = field(default_factory=ReconstructionConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def preset(name: str) -> Config:
    """The configuration of a named preset ("default" or "paper")."""
    if name == "default":
        return Config()
    if name == "paper":
        return Config(
            preset="paper",
            align=AlignConfig(robust=False),
            raster=RasterConfig(leveling="pca", terrain="lowest", canopy_threshold="relative",
                                min_relative_density=0.0, fill_holes=False),
            segmentation=SegmentationConfig(method="core_watershed", min_tree_height_m=0.0,
                                            smoothing_sigma_m=0.0, watershed_halo_m=0.0),
            fuel=FuelConfig(species_rule="height_stats"),
            reconstruction=ReconstructionConfig(pilong_mode="chain", pilong_outlier_refit=False),
        )
    raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}",
                     field="preset")


def load_config(path: str | Path | None = None, preset_name: str | None = None) -> Config:
    """The preset (from `preset_name`, else the file's `preset` key, else "default") with the
    file's keys applied on top."""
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
    for section, values in overrides.items():
        if section == "preset":
            continue
        target = getattr(config, section, None)
        if not dataclasses.is_dataclass(target) or not isinstance(values, dict):
            raise InputError("unknown config section", path, section)
        known = {f.name: f for f in dataclasses.fields(target)}
        for key, value in values.items():
            if key not in known:
                raise InputError("unknown config key", path, f"{section}.{key}")
            expected = type(getattr(target, key))
            if expected is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, expected):
                raise InputError(f"expected {expected.__name__}, got {value!r}", path,
                                 f"{section}.{key}")
            setattr(target, key, value)
            check_choice(target, key, path)
    check_config_values(overrides, path)
    return config


def choices_of(section: Any, key: str) -> tuple[str, ...] | None:
    """The values a text parameter takes (`choice` fields), None for the others."""
    known = {f.name: f for f in dataclasses.fields(section)}
    return known[key].metadata.get("choices")


def check_choice(section: Any, key: str, path: str | Path | None = None) -> str:
    """`section.key`, or an InputError naming the key and its choices when it is not one."""
    value = getattr(section, key)
    choices = choices_of(section, key)
    if choices is not None and value not in choices:
        raise InputError(f"{value!r} is not one of {', '.join(choices)}", path,
                         f"{_section_name(section)}.{key}")
    return value


def _section_name(section: Any) -> str:
    """"raster" for a RasterConfig, and so on."""
    return next(f.name for f in dataclasses.fields(Config) if f.default_factory is type(section))


def describe_config(config: Config) -> dict[str, dict[str, dict[str, Any]]]:
    """Every parameter of `config`: {section: {key: {"value", "choices", "doc"}}}, with the
    choices of the text parameters that take one of a few (else None) and the documentation
    written under each field in this module. What `forestfuel config --describe` prints and
    the QGIS plugin builds its parameters from."""
    docs = _field_docs()
    described: dict[str, dict[str, dict[str, Any]]] = {}
    for section_field in dataclasses.fields(config):
        section = getattr(config, section_field.name)
        if not dataclasses.is_dataclass(section):
            continue
        described[section_field.name] = {
            f.name: {"value": getattr(section, f.name), "choices": choices_of(section, f.name),
                     "doc": docs.get((type(section).__name__, f.name), "")}
            for f in dataclasses.fields(section)}
    return described


@functools.cache
def _field_docs() -> dict[tuple[str, str], str]:
    """{(class name, field): the string literal that follows the field} in this module (the
    attribute docstrings that tools such as Sphinx read)."""
    tree = ast.parse(Path(__file__).read_text(encoding="utf-8"))
    docs = {}
    for node in tree.body:
        if not isinstance(node, ast.ClassDef):
            continue
        for statement, following in zip(node.body, node.body[1:], strict=False):
            if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                    and isinstance(following, ast.Expr)
                    and isinstance(following.value, ast.Constant)
                    and isinstance(following.value.value, str)):
                docs[(node.name, statement.target.id)] = " ".join(following.value.value.split())
    return docs


def dump_config(config: Config) -> str:
    """The configuration as TOML text (what `forestfuel config --dump` prints)."""
    return tomli_w.dumps(config.to_dict())
