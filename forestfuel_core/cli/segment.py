"""`forestfuel segment --chm CHM.tif --out DIR`: tree crowns, species and fuel from a CHM.

Writes DIR/trees.gpkg (layers tree_crowns and tree_tops) and DIR/labels.tif (crown ids).
The CHM may come from `forestfuel canopy` or another tool (lidR, ODM, a LiDAR provider):
heights in metres on a projected CRS in metres. Its holes are filled as `forestfuel run
--chm` fills them (raster.fill_holes, raster.fill_max_distance_m).
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.atomic import atomic_output_dir, check_output
from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.fuel.inventory import delineate_trees, write_tree_outputs
from forestfuel_core.offload import Offload
from forestfuel_core.pipeline import load_chm
from forestfuel_core.trees.metrics import tracing_processes

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "segment",
        help="tree crowns, species and fuel from a CHM",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--chm",
        required=True,
        metavar="CHM.tif",
        help="canopy height model (GeoTIFF, metres above ground)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--latitude",
        type=float,
        metavar="DEG",
        help="latitude for the fuel factor alpha_geo (default: the CHM's centre)",
    )
    add_config_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", inputs=(args.chm, args.config))
    config = config_from_args(args)
    chm, grid, _ = load_chm(args.chm, config.raster)
    with Offload(tracing_processes(chm.size), preload=["forestfuel_core.io.outlines"]) as helper:
        inventory = delineate_trees(
            chm,
            grid,
            latitude_deg=args.latitude,
            config=config,
            on_progress=progress.start("segment"),
            offload=helper,
        )
    with atomic_output_dir(args.out) as stage:
        write_tree_outputs(inventory, stage)
    totals = inventory.totals
    log.info(
        f"{totals['tree_count']} trees, forest area {totals['forest_area_m2']:.1f} m2, "
        f"fuel load {totals['fuel_load_t']:.2f} t ({config.preset} preset) -> {args.out}"
    )
    return 0
