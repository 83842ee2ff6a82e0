"""`forestfuel plan`: write a GES project (.esp) for an orbit or spiral over a forest, and a
flight preview GeoPackage beside it.

The camera always looks at the target (the centre of the area on the ground), so radius,
altitude and tilt are tied by tan(tilt) = radius / altitude: give at most two of them. With
none, the tilt is 45 degrees and the camera stands where every frame sees the whole area.
The plan is refused (exit 2, nothing written) when consecutive frames overlap too little, too
little of the area is seen by enough frames, or neighbouring views are too far apart.
"""

from __future__ import annotations

import argparse
import logging
from functools import partial
from pathlib import Path

import numpy as np

from forestfuel_core.acquisition import plan as planning
from forestfuel_core.acquisition.esp import write_esp
from forestfuel_core.atomic import atomic_file, check_output
from forestfuel_core.config import Config, PlanConfig, choices_of, load_config
from forestfuel_core.errors import InputError

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plan",
        help="write a GES orbit/spiral project (.esp) and its flight preview",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="SCENE.esp",
        type=Path,
        help="the GES project file to write (File > Import in Earth Studio)",
    )
    parser.add_argument(
        "--preview",
        metavar="PREVIEW.gpkg",
        type=Path,
        help="the flight preview GeoPackage (layers cameras, footprints, path, "
        "aoi, target; UTM); default: SCENE_preview.gpkg beside --out",
    )
    parser.add_argument("--name", help="project name shown in GES (default: the --out stem)")

    parser.add_argument(
        "--config",
        metavar="FILE.toml",
        help="its [plan] table sets the defaults of the options below (see `config --dump`)",
    )
    defaults = Config().plan  # each option's default; None below: take the --config file's

    target = parser.add_argument_group("target (a point or an area)")
    target.add_argument("--lat", type=float, metavar="DEG", help="target latitude (WGS84)")
    target.add_argument("--lon", type=float, metavar="DEG", help="target longitude (WGS84)")
    target.add_argument(
        "--area-radius-m",
        type=float,
        metavar="M",
        help=f"radius of the area around a --lat/--lon target (default {defaults.area_radius_m:g})",
    )
    target.add_argument(
        "--aoi",
        type=Path,
        metavar="POLYGONS",
        help="area of interest: polygons in any vector format and CRS "
        "(GeoPackage, GeoJSON, shapefile); the target is its centroid",
    )
    target.add_argument("--aoi-layer", metavar="NAME", help="layer of --aoi (default: first)")

    ground = parser.add_argument_group("ground elevation at the target (one of)")
    ground.add_argument("--ground-m", type=float, metavar="M", help="metres above sea level")
    ground.add_argument(
        "--dem",
        type=Path,
        metavar="DEM.tif",
        help="a DEM in metres above sea level (any CRS), sampled at the target; "
        "also checks the cameras clear the terrain",
    )

    flight = parser.add_argument_group("flight")
    flight.add_argument(
        "--pattern",
        choices=choices_of(defaults, "pattern"),
        help="orbit: one circle; spiral: tightening toward the centre at "
        f"constant altitude (default {defaults.pattern})",
    )
    flight.add_argument(
        "--radius-m",
        type=float,
        metavar="M",
        help="horizontal distance from the target (a spiral's outer radius)",
    )
    flight.add_argument(
        "--altitude-m", type=float, metavar="M", help="camera height above the target's ground"
    )
    flight.add_argument(
        "--tilt-deg",
        type=float,
        metavar="DEG",
        help="camera tilt at --radius-m: 0 straight down, 90 the horizon "
        f"(default {planning.DEFAULT_TILT_DEG:g} when it is not implied)",
    )
    flight.add_argument(
        "--frames", type=int, metavar="N", help=f"number of images (default {defaults.frames})"
    )
    flight.add_argument(
        "--frame-rate", type=float, metavar="FPS", help=f"default {defaults.frame_rate:g}"
    )
    flight.add_argument(
        "--width", type=int, metavar="PX", help=f"image width (default {defaults.width})"
    )
    flight.add_argument(
        "--height", type=int, metavar="PX", help=f"image height (default {defaults.height})"
    )
    flight.add_argument(
        "--fov-deg",
        type=float,
        metavar="DEG",
        help=f"vertical field of view (default {defaults.fov_deg:g})",
    )
    flight.add_argument(
        "--turns", type=float, metavar="N", help=f"spiral: revolutions (default {defaults.turns:g})"
    )
    flight.add_argument(
        "--inner-radius-m",
        type=float,
        metavar="M",
        help="spiral: final radius (default a quarter of the radius)",
    )
    flight.add_argument(
        "--start-bearing-deg",
        type=float,
        metavar="DEG",
        help="where the first camera is, seen from the target, clockwise from "
        f"north (default {defaults.start_bearing_deg:g}: south)",
    )
    flight.add_argument(
        "--direction",
        choices=choices_of(defaults, "direction"),
        help=f"direction of flight seen from above (default {defaults.direction})",
    )

    checks = parser.add_argument_group("reconstruction checks (refuse below / above)")
    limits = planning.Thresholds()
    checks.add_argument(
        "--min-overlap",
        type=float,
        metavar="FRACTION",
        help="ground overlap of consecutive frames (default "
        f"{defaults.min_overlap:g}; warns below {limits.warn_overlap:g})",
    )
    checks.add_argument(
        "--min-coverage",
        type=float,
        metavar="FRACTION",
        help="share of the area seen by --min-views frames (default "
        f"{defaults.min_coverage:g}; warns below {limits.warn_coverage:g})",
    )
    checks.add_argument(
        "--min-views",
        type=int,
        metavar="N",
        help=f"frames that must see a point of the area (default {defaults.min_views})",
    )
    checks.add_argument(
        "--max-view-step-deg",
        type=float,
        metavar="DEG",
        help="angle between neighbouring views seen from the target (default "
        f"{defaults.max_view_step_deg:g}; warns above "
        f"{limits.warn_view_step_deg:g})",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    out = args.out
    preview = args.preview or out.with_name(f"{out.stem}_preview.gpkg")
    if preview.suffix.lower() != ".gpkg":
        raise InputError("the preview must be a GeoPackage (.gpkg)", preview)
    if preview.resolve() == out.resolve():
        raise InputError("the preview and the project must be different files", preview)
    check_output(out, "file", inputs=(args.aoi, args.dem))
    check_output(preview, "file", inputs=(args.aoi, args.dem), field="--preview")
    settings = plan_settings(args)
    report = progress.start("plan", "reading the target")
    aoi = _area_of_interest(args, settings.area_radius_m)
    if (args.ground_m is None) == (args.dem is None):
        raise InputError(
            "give the ground elevation as --ground-m or --dem (one of "
            "them): GES altitudes are above sea level",
            field="--ground-m",
        )
    if args.dem is not None:
        ground_m = planning.ground_from_dem(args.dem, aoi.latitude_deg, aoi.longitude_deg)
        ground_source, terrain = f"DEM {args.dem}", partial(planning.sample_dem, args.dem)
    else:
        ground_m, ground_source, terrain = args.ground_m, "given", None
    s = settings
    params = planning.FlightParams(
        pattern=s.pattern,
        radius_m=s.radius_m or None,
        altitude_m=s.altitude_m or None,
        tilt_deg=s.tilt_deg or None,
        frames=s.frames,
        frame_rate=s.frame_rate,
        width=s.width,
        height=s.height,
        fov_deg=s.fov_deg,
        turns=s.turns,
        inner_radius_m=s.inner_radius_m or None,
        start_bearing_deg=s.start_bearing_deg,
        clockwise=s.direction == "cw",
    )
    limits = planning.Thresholds()
    thresholds = planning.Thresholds(
        min_overlap=s.min_overlap,
        warn_overlap=max(limits.warn_overlap, s.min_overlap),
        min_coverage=s.min_coverage,
        warn_coverage=max(limits.warn_coverage, s.min_coverage),
        min_views=s.min_views,
        max_view_step_deg=s.max_view_step_deg,
        warn_view_step_deg=min(limits.warn_view_step_deg, s.max_view_step_deg),
    )
    report(0.2, "planning the flight")
    flight = planning.plan_flight(
        aoi, ground_m, params, thresholds, ground_source=ground_source, terrain=terrain
    )

    report(0.8, "writing")
    with atomic_file(out) as esp_tmp, atomic_file(preview) as preview_tmp:
        write_esp(esp_tmp, flight.esp_project(args.name or out.stem))
        planning.write_preview(preview_tmp, flight)
    report(1.0, "done")

    p = flight.params
    log.info(
        f"{p.pattern}: {len(flight)} frames, radius {p.radius_m:.0f} m"
        + (f" to {p.inner_radius_m:.0f} m" if p.pattern == "spiral" else "")
        + f", {p.altitude_m:.0f} m above ground ({flight.ground_m:.1f} m, {ground_source}), "
        f"tilt {p.tilt_deg:.1f} deg; GSD at the target {_span(flight.gsd_m, '.2f')} m; "
        f"consecutive overlap >= {np.nanmin(flight.overlap_next):.0%}"
        f"; {flight.coverage:.0%} of the area seen by >= {thresholds.min_views} frames"
    )
    for warning in flight.warnings:
        log.warning(f"{warning}")
    log.info(f"wrote {out} and {preview}")
    return 0


def plan_settings(args: argparse.Namespace) -> PlanConfig:
    """The [plan] table of --config (else the defaults) with the options given on top."""
    settings = load_config(args.config).plan
    for name in settings.own_keys():
        if getattr(args, name) is not None:
            setattr(settings, name, getattr(args, name))
    return settings


def _area_of_interest(args: argparse.Namespace, area_radius_m: float) -> planning.AreaOfInterest:
    point = args.lat is not None or args.lon is not None
    if point == (args.aoi is not None):
        raise InputError(
            "give the target as --lat and --lon, or as --aoi (one of them)", field="--aoi"
        )
    if args.aoi is not None:
        return planning.read_aoi(args.aoi, args.aoi_layer)
    if args.lat is None or args.lon is None:
        raise InputError("a point target needs both --lat and --lon", field="--lat")
    return planning.aoi_from_point(args.lat, args.lon, area_radius_m)


def _span(values: np.ndarray, spec: str) -> str:
    """ "a" or "a-b" for the range of `values`."""
    lo, hi = format(float(np.min(values)), spec), format(float(np.max(values)), spec)
    return lo if lo == hi else f"{lo}-{hi}"
