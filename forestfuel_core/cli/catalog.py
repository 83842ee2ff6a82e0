"""`forestfuel catalog`: the tiles of a large area, as a layer, before any processing.

  forestfuel catalog TILES_DIR --out catalog.gpkg
  forestfuel catalog 'tiles/*.laz' more/tile_12.las --out catalog.gpkg

Reads each tile's header (bounds, point count, CRS; a PLY needs one pass for its bounds) and
writes layer `tiles` (one rectangle per tile with its problems: unreadable header, no or
another CRS, overlaps) and layer `gaps` (holes between the tiles).
"""

from __future__ import annotations

import argparse
import logging

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "catalog",
        help="tiles of a large area -> GeoPackage of bounds, counts and problems",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUTS",
        help="LAS/LAZ/PLY files, folders holding them, or glob patterns",
    )
    parser.add_argument("--out", required=True, metavar="CATALOG.gpkg", help="output layer")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    from forestfuel_core.tiling.catalog import read_catalog, write_catalog

    on_progress = progress.start("catalog", "reading tile headers")
    catalog = read_catalog(args.inputs)
    write_catalog(catalog, args.out)
    on_progress(1.0, f"{len(catalog.tiles)} tiles")
    log.info(f"{len(catalog.tiles)} tiles, {catalog.point_count:,} points -> {args.out}")
    for problem in catalog.problems:
        log.warning(problem)
    return 0
