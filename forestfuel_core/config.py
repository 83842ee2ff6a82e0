"""Every parameter of the method, its two presets, and TOML reading and writing.

The *paper* preset is the method exactly as published (method.md); the *default* preset is
what ForestFuel recommends, each difference measured. A TOML file overrides any key of a
preset; unknown keys are errors, so a typo never silently does nothing.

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
import textwrap
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from forestfuel_core.errors import InputError
from forestfuel_core.methods import method_class, method_names

PRESETS = ("default", "paper")

MOVED = {
    "segmentation.method": 'segmentation.treetops ("variable_window", or "tree_cores" for '
                           'the former "core_watershed")',
    "segmentation.core_alpha": "segmentation.tree_cores.alpha",
    "segmentation.window_slope": "segmentation.variable_window.slope",
    "segmentation.window_intercept_m": "segmentation.variable_window.intercept_m",
    "segmentation.window_max_radius_m": "segmentation.variable_window.max_radius_m",
    "segmentation.watershed_halo_m": "segmentation.watershed.halo_m",
    "align.robust": 'align.estimator ("robust", or "umeyama" for robust = false)',
    "align.outlier_threshold_m": "align.robust.outlier_threshold_m",
    "align.outlier_sigmas": "align.robust.outlier_sigmas",
    "align.min_outlier_threshold_m": "align.robust.min_outlier_threshold_m",
    "raster.ground_cell_size_m": "raster.ground_filter.cell_size_m (and "
                                 "raster.ground_class.cell_size_m)",
    "raster.ground_max_window_m": "raster.ground_filter.max_window_m",
    "raster.ground_slope": "raster.ground_filter.slope",
    "raster.ground_initial_distance_m": "raster.ground_filter.initial_distance_m",
    "raster.ground_max_distance_m": "raster.ground_filter.max_distance_m",
    "raster.ground_low_outlier_m": "raster.ground_filter.low_outlier_m",
    "fuel.conifer_apex_slope_min": "fuel.crown_shape.min_apex_slope",
    "fuel.conifer_mean_ratio": "fuel.height_stats.mean_ratio",
    "fuel.conifer_std_max_m": "fuel.height_stats.max_std_m",
}
"""Keys of earlier versions -> where they are now (a TOML file that sets one gets an error
that says so)."""


def choice(default: str, *others: str) -> Any:
    """A text parameter that takes one of a few values: `default`, then the others."""
    return field(default=default, metadata={"choices": (default, *others)})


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
        return {f.name: f.metadata["step"] for f in dataclasses.fields(cls)
                if "step" in f.metadata}

    @classmethod
    def own_keys(cls) -> tuple[str, ...]:
        """The section's own keys, in order (the method tables aside)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "methods")

    def chosen(self, key: str) -> Any:
        """The method object that `key` (a `step` field) names, with its parameters."""
        return self.methods[check_choice(self, key)]

    def tune(self, method: str, **parameters: Any) -> None:
        """Set parameters of `method` (as a preset does)."""
        self.methods[method] = dataclasses.replace(self.methods[method], **parameters)

    def to_dict(self) -> dict[str, Any]:
        """The section's keys, then one table per method (what TOML and summary.json hold)."""
        return {**{key: getattr(self, key) for key in self.own_keys()},
                **{name: dataclasses.asdict(method) for name, method in self.methods.items()}}


@dataclass
class AlignConfig(Section):
    """Sim3 metric recovery (method.md section 3)."""

    estimator: str = step("sim3", "robust")
    """Sim3 estimator: "robust" (default: down-weight and reject outlier frames) or
    "umeyama" (paper: plain least squares over every frame)."""
    crs: str = ""
    """CRS of the georeferenced cloud and of every output made from it: any projected CRS in
    metres (e.g. "EPSG:25832" for ETRS89 / UTM 32N, "EPSG:2056" for the Swiss grid); empty:
    the WGS84 UTM zone of the scene."""


@dataclass
class RasterConfig(Section):
    """Rasterisation, terrain and canopy definition (method.md section 4)."""

    cell_size_m: float = 0.25
    """Raster cell size; 0.25 m suits photogrammetric clouds, 0.5 m airborne LiDAR."""
    height_normalized: bool = False
    """The cloud's z is already height above ground (airborne LiDAR tiles): DTM = 0."""
    leveling: str = choice("none", "pca")
    """"pca" subtracts the plane normal to the cloud's least principal axis from z (paper);
    "none" trusts the georeferenced up axis."""
    terrain: str = step("terrain", "ground_filter")
    """Terrain model: "ground_filter": progressive morphological filter on the lowest points,
    interpolated under the canopy (default); "ground_class": the points a LAS/LAZ file
    classifies as ground (class 2), interpolated between them; "lowest": a flat ground at
    the lowest surface cell (paper). Not used for height-normalised clouds."""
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
class SegmentationConfig(Section):
    """Tree crowns (method.md section 5): treetops, then crowns grown from them."""

    treetops: str = step("treetops", "variable_window")
    """Treetop detector: "variable_window" (default: the highest cell within a radius that
    grows with height) or "tree_cores" (paper, after Chen et al. 2006: the centres of the
    tallest canopy)."""
    crowns: str = step("crowns", "watershed")
    """Crown grower: "watershed" (the crowns flood down from the treetops)."""
    min_tree_height_m: float = 2.0
    """Treetops (and crowns) lower than this are not trees; 0 keeps every crown (paper)."""
    smoothing_sigma_m: float = 0.1
    """Gaussian smoothing of the CHM before the treetop search and the watershed; 0 is none."""


@dataclass
class FuelConfig(Section):
    """Species, LAI and fuel load (method.md section 6)."""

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

    def sections(self) -> dict[str, Section]:
        """{section name: section}, in order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name != "preset"}

    def to_dict(self) -> dict[str, Any]:
        return {"preset": self.preset,
                **{name: section.to_dict() for name, section in self.sections().items()}}


def preset(name: str) -> Config:
    """The configuration of a named preset ("default" or "paper")."""
    if name == "default":
        return Config()
    if name == "paper":
        config = Config(
            preset="paper",
            align=AlignConfig(estimator="umeyama"),
            raster=RasterConfig(leveling="pca", terrain="lowest", canopy_threshold="relative",
                                min_relative_density=0.0, fill_holes=False),
            segmentation=SegmentationConfig(treetops="tree_cores", min_tree_height_m=0.0,
                                            smoothing_sigma_m=0.0),
            fuel=FuelConfig(species_rule="height_stats"),
            reconstruction=ReconstructionConfig(pilong_mode="chain", pilong_outlier_refit=False),
        )
        config.segmentation.tune("watershed", halo_m=0.0)
        return config
    raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}",
                     field="preset")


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
    config = preset(name)
    sections = config.sections()
    for section_name, values in overrides.items():
        if section_name == "preset":
            continue
        if section_name not in sections or not isinstance(values, dict):
            raise InputError("unknown config section", path, section_name)
        _apply(sections[section_name], section_name, values, path)
    return config


def _apply(section: Section, section_name: str, values: dict[str, Any],
           path: str | Path | None) -> None:
    """Set the keys and method tables of one TOML section on `section`."""
    for key, value in values.items():
        dotted = f"{section_name}.{key}"
        if key in section.methods:
            if not isinstance(value, dict):
                raise InputError(f"expected a table of the {key} method's parameters, got "
                                 f"{value!r}", path, dotted)
            section.methods[key] = _replaced(section.methods[key], value, path, dotted)
        elif key in section.own_keys():
            setattr(section, key, _typed(value, type(getattr(section, key)), path, dotted))
            check_choice(section, key, path)
        elif dotted in MOVED:
            raise InputError(f"this key is now {MOVED[dotted]} (see `forestfuel config "
                             "--dump`)", path, dotted)
        else:
            raise InputError("unknown config key", path, dotted)


def _replaced(method: Any, values: dict[str, Any], path: str | Path | None,
              table: str) -> Any:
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


def _typed(value: Any, expected: type, path: str | Path | None, dotted: str) -> Any:
    """`value` as a parameter of type `expected` (an int is a float), else an InputError."""
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, expected):
        raise InputError(f"expected {expected.__name__}, got {value!r}", path, dotted)
    return value


def choices_of(section: Any, key: str) -> tuple[str, ...] | None:
    """The values a text parameter takes (`choice` fields, and the method names of a `step`
    field), None for the others."""
    known = {f.name: f for f in dataclasses.fields(section)}
    metadata = known[key].metadata
    if "step" in metadata:
        return method_names(metadata["step"])
    return metadata.get("choices")


def check_choice(section: Any, key: str, path: str | Path | None = None) -> str:
    """`section.key`, or an InputError naming the key and its choices when it is not one."""
    value = getattr(section, key)
    _check_value(value, choices_of(section, key), path, f"{_section_name(section)}.{key}")
    return value


def _check_value(value: Any, choices: tuple[str, ...] | None, path: str | Path | None,
                 dotted: str) -> None:
    if choices is not None and value not in choices:
        raise InputError(f"{value!r} is not one of {', '.join(choices)}", path, dotted)


def _section_name(section: Any) -> str:
    """"raster" for a RasterConfig, and so on."""
    return next(f.name for f in dataclasses.fields(Config) if f.default_factory is type(section))


def describe_config(config: Config) -> dict[str, dict[str, dict[str, Any]]]:
    """Every parameter of `config`: {section: {key: {"value", "choices", "doc", "step",
    "method"}}}, with the choices of the text parameters that take one of a few (else None)
    and the documentation written under each field. A section's own keys come first
    ("step": the step a key chooses the method of, else None; "method": None), then each
    method's parameters as "method.key" with "step" (the section key that chooses it) and
    "method" (its name), so that a program can show only the chosen method's parameters.
    What `forestfuel config --describe` prints and the QGIS plugin builds its parameters
    from."""
    described: dict[str, dict[str, dict[str, Any]]] = {}
    for section_name, section in config.sections().items():
        steps = section.steps()
        table = {key: _described(section, key, steps.get(key), None) for key in section.own_keys()}
        for key, step_name in steps.items():
            for method in method_names(step_name):
                parameters = section.methods[method]
                table.update({f"{method}.{f.name}": _described(parameters, f.name, key, method)
                              for f in dataclasses.fields(parameters)})
        described[section_name] = table
    return described


def _described(owner: Any, key: str, step_key: str | None, method: str | None
               ) -> dict[str, Any]:
    return {"value": getattr(owner, key), "choices": choices_of(owner, key),
            "doc": field_docs(type(owner)).get(key, ""), "step": step_key, "method": method}


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """{field: the string literal that follows it} in the class's source (the attribute
    docstrings that tools such as Sphinx read), with whitespace runs made single spaces."""
    node = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    docs = {}
    for statement, following in zip(node.body, node.body[1:], strict=False):
        if (isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)):
            docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def dump_config(config: Config) -> str:
    """The configuration as TOML text (what `forestfuel config --dump` prints)."""
    return tomli_w.dumps(config.to_dict())
