"""`forestfuel canopy --cloud CLOUD.laz --out DIR`: canopy rasters of a georeferenced cloud.

Writes DIR/dsm.tif (highest point per cell), dtm.tif (ground-filtered terrain), chm.tif
(height above terrain, holes filled) and density.tif (points per m2): Cloud-Optimised
GeoTIFFs in the cloud's CRS (from the LAS header, a PLY `comment crs` line, or --crs).
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.atomic import check_output
from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.pipeline import make_canopy
from forestfuel_core.plausibility import check_cell_size

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "canopy",
        help="DSM, DTM, CHM and density rasters of a georeferenced cloud",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--cloud",
        required=True,
        metavar="CLOUD",
        help="LAS, LAZ or PLY cloud in a projected CRS (metres)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_raster_options(parser)
    add_config_options(parser)
    parser.set_defaults(func=run)


def add_raster_options(parser: argparse.ArgumentParser) -> None:
    """--crs, --height-normalized and --cell-size (shared with `forestfuel run`)."""
    parser.add_argument(
        "--crs",
        metavar="CRS",
        help="CRS of the cloud (EPSG:32633, WKT, PROJ string); overrides the file's",
    )
    parser.add_argument(
        "--height-normalized",
        action="store_true",
        default=None,
        help="z is already height above ground (e.g. airborne LiDAR tiles)",
    )
    parser.add_argument(
        "--cell-size",
        type=float,
        metavar="M",
        help='raster cell size in metres (default from the config: "auto", the finest '
        "multiple of 0.25 m holding a point per cell on average)",
    )


def raster_config_from_args(args: argparse.Namespace):
    """The configuration with the raster options of the command line applied."""
    config = config_from_args(args)
    if args.height_normalized:
        config.raster.height_normalized = True
    if args.cell_size is not None:
        config.raster.cell_size_m = check_cell_size(args.cell_size, field="--cell-size")
    return config


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", inputs=(args.cloud, args.config))
    rasters = make_canopy(
        args.cloud, args.out, raster_config_from_args(args), crs=args.crs, progress=progress
    )
    grid = rasters.grid
    log.info(
        f"{grid.width} x {grid.height} cells of {grid.cell_size_m} m, "
        f"{rasters.info['point_count']:,} points, "
        f"{rasters.info['filled_cells']:,} cells filled -> {args.out}"
    )
    return 0
